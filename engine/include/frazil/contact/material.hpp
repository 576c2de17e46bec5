#pragma once
// Materials and the effective quantities of a contact pair (physics.md section 1).
#include <cmath>

namespace frazil {

struct Material {
  double density = 917.0;          // kg/m^3
  double youngs_modulus = 8.98e9;  // Pa
  double poisson_ratio = 0.31;     // 1
  double friction = 0.3;           // 1, Coulomb mu
  double rolling_friction = 0.0;   // 1, mu_r

  double shear_modulus() const { return youngs_modulus / (2.0 * (1.0 + poisson_ratio)); }
};

// Material constants of a pair of bodies that do not depend on size.
struct PairMaterial {
  double e_star = 0;    // 1/E* = (1-nu_i^2)/E_i + (1-nu_j^2)/E_j
  double g_star = 0;    // 1/G* = 2(2-nu_i)(1+nu_i)/E_i + 2(2-nu_j)(1+nu_j)/E_j
  double friction = 0;  // the smaller mu of the two
  double rolling_friction = 0;
};

inline PairMaterial mix(const Material& a, const Material& b) {
  PairMaterial p;
  p.e_star = 1.0 / ((1 - a.poisson_ratio * a.poisson_ratio) / a.youngs_modulus +
                    (1 - b.poisson_ratio * b.poisson_ratio) / b.youngs_modulus);
  p.g_star = 1.0 / (2 * (2 - a.poisson_ratio) * (1 + a.poisson_ratio) / a.youngs_modulus +
                    2 * (2 - b.poisson_ratio) * (1 + b.poisson_ratio) / b.youngs_modulus);
  p.friction = std::fmin(a.friction, b.friction);
  p.rolling_friction = std::fmin(a.rolling_friction, b.rolling_friction);
  return p;
}

// Hertz stiffness K = 4/3 E* sqrt(R*), so that F = K d^{3/2}.
inline double hertz_stiffness(double e_star, double r_star) { return 4.0 / 3.0 * e_star * std::sqrt(r_star); }

}  // namespace frazil
