#pragma once
// The generalised damping family C = c m*^{b_m} K^{b_K} v0^{b_v} d^b (physics.md section 2,
// after the seed's dimensional analysis). With these exponents the dimensionless contact
// equation x'' + c x^b x' + x^{3/2} = 0 has no v0 left in it, so a fixed c gives a
// velocity-independent restitution coefficient for every b.
#include <cmath>
#include <string>

namespace frazil {

enum class ForceRule { cut, keep };  // cut: F_n < 0 is set to 0 (noncohesive); keep: as computed

struct DampingLaw {
  double b = 0.25;  // Tsuji by default
  double b_m() const { return (3.0 - 2.0 * b) / 5.0; }
  double b_k() const { return 2.0 * (1.0 + b) / 5.0; }
  double b_v() const { return (1.0 - 4.0 * b) / 5.0; }
  bool is_tsuji() const { return b == 0.25; }

  // Everything of C except c and d^b, fixed for a contact at first touch.
  double prefactor(double m_star, double k, double v0) const {
    if (is_tsuji()) return std::sqrt(m_star * k);  // b_m = b_K = 1/2, b_v = 0
    return std::pow(m_star, b_m()) * std::pow(k, b_k()) * std::pow(v0, b_v());
  }
};

// Name of a damping model -> b. Returns false for an unknown name.
inline bool damping_exponent(const std::string& model, double& b) {
  if (model == "tsuji") b = 0.25;
  else if (model == "kuwabara_kono") b = 0.5;
  else if (model == "dashpot") b = 0.0;
  else if (model == "hunt_crossley") b = 1.5;
  else return false;
  return true;
}

}  // namespace frazil
