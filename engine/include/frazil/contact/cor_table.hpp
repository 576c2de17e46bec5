#pragma once
// The mapping e -> c of the damping law, for any exponent b and force rule.
#include <vector>
#include "frazil/contact/damping.hpp"

namespace frazil {

// Restitution of one collision of the dimensionless equation x'' + c x^b x' + x^{3/2} = 0,
// x(0) = 0, x'(0) = 1, integrated accurately (RK4, steps shrinking near x = 0 where x^b
// is not smooth; the event where the force would pull is located by bisection).
double dimensionless_restitution(double c, double b, ForceRule rule);

// Closed form for Tsuji damping with the force kept (Antypov & Elliott 2011, EPL 94 50004):
// c = sqrt(5) (-ln e) / sqrt(ln^2 e + pi^2).
double tsuji_keep_closed_form(double e);

// Tabulated once at start-up over e in [0.001, 1) and interpolated with a monotone
// cubic in y = -ln e; the exact closed form is used where it exists.
class CorTable {
 public:
  CorTable(double b, ForceRule rule);
  double c_for(double e) const;  // e in (0, 1]
  double b() const { return b_; }
  ForceRule rule() const { return rule_; }

  // Shared table per (b, rule), built on first use.
  static const CorTable& get(double b, ForceRule rule);

 private:
  double b_;
  ForceRule rule_;
  bool closed_form_;
  std::vector<double> y_, c_, slope_, e_;
};

}  // namespace frazil
