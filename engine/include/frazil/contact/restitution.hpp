#pragma once
// Coefficient-of-restitution models (physics.md section 3). A contact's e is chosen once,
// at first touch, from its normal approach speed v0 (seed: e(t) = e(v0(t))).
#include <vector>

namespace frazil {

struct RestitutionModel {
  enum class Kind { constant, higa, table };
  Kind kind = Kind::constant;
  double e = 0.5;      // constant
  double e_max = 0.89; // higa: quasi-elastic value
  double v_c = 0.5;    // higa: critical speed, m/s
  double e_min = 0.01; // floor on e
  double v_min = 1e-4; // floor on v0, m/s
  std::vector<double> table_v, table_e;  // table: measured points, v strictly increasing

  // e for a contact whose normal approach speed at first touch is v0 (m/s).
  double operator()(double v0) const;
  // Prepares derived data (the table's PCHIP slopes); call once after filling the fields.
  void finalize();

 private:
  std::vector<double> log_v_, slope_;
};

// Higa et al. (1998): e = e_max for v <= v_c, else e_max (v/v_c)^(-log10(v/v_c)).
double higa_profile(double v, double e_max, double v_c);

// Monotone piecewise-cubic Hermite slopes (Fritsch & Carlson 1980) for nodes (x, y).
std::vector<double> pchip_slopes(const std::vector<double>& x, const std::vector<double>& y);
double pchip_eval(const std::vector<double>& x, const std::vector<double>& y,
                  const std::vector<double>& slope, double t);

}  // namespace frazil
