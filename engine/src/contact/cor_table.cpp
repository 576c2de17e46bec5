#include "frazil/contact/cor_table.hpp"

#include <algorithm>
#include <cmath>
#include <map>
#include <memory>
#include <mutex>
#include <stdexcept>

#include "frazil/contact/restitution.hpp"

namespace frazil {

namespace {

struct Phase {
  double x, v;
};

// Unclamped dimensionless force x^{3/2} + c x^b x'; the cut rule is handled as an event.
inline double force(double x, double v, double c, double b) {
  if (x <= 0) return 0.0;
  return x * std::sqrt(x) + c * std::pow(x, b) * v;
}

inline Phase rk4(Phase s, double h, double c, double b) {
  auto acc = [&](double x, double v) { return -force(x, v, c, b); };
  const double k1x = s.v, k1v = acc(s.x, s.v);
  const double k2x = s.v + 0.5 * h * k1v, k2v = acc(s.x + 0.5 * h * k1x, s.v + 0.5 * h * k1v);
  const double k3x = s.v + 0.5 * h * k2v, k3v = acc(s.x + 0.5 * h * k2x, s.v + 0.5 * h * k2v);
  const double k4x = s.v + h * k3v, k4v = acc(s.x + h * k3x, s.v + h * k3v);
  return {s.x + h / 6 * (k1x + 2 * k2x + 2 * k3x + k4x), s.v + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)};
}

}  // namespace

double dimensionless_restitution(double c, double b, ForceRule rule) {
  // Start just after first touch: x = t, x' = 1 to within c t^{1+b}, negligible at t = 1e-10.
  Phase s{1e-10, 1.0};
  const double h_max = 2e-3;
  const double x_end = 1e-11;
  for (long n = 0; n < 50'000'000; ++n) {
    // Steps proportional to x near x = 0, where x^b and x^{3/2} are not smooth.
    const double h = std::min(h_max, 0.02 * s.x / std::max(std::fabs(s.v), 1e-6));
    Phase next = rk4(s, h, c, b);
    if (rule == ForceRule::cut && next.v < 0 && force(next.x, next.v, c, b) < 0) {
      // The force would pull within this step: locate the zero by bisection on the step
      // length; from there on the velocity is frozen until separation.
      double lo = 0, hi = h;
      for (int k = 0; k < 60; ++k) {
        const double mid = 0.5 * (lo + hi);
        const Phase p = rk4(s, mid, c, b);
        if (p.v < 0 && force(p.x, p.v, c, b) < 0) hi = mid; else lo = mid;
      }
      return -rk4(s, 0.5 * (lo + hi), c, b).v;
    }
    s = next;
    if (s.v < 0 && s.x < x_end) return -s.v;  // the rest of the path changes x' by < 1e-12
    if (s.x <= 0) return -s.v;
  }
  return 0.0;  // creeping, overdamped: no rebound
}

double tsuji_keep_closed_form(double e) {
  const double l = std::log(e);
  return std::sqrt(5.0) * (-l) / std::sqrt(l * l + M_PI * M_PI);
}

CorTable::CorTable(double b, ForceRule rule)
    : b_(b), rule_(rule), closed_form_(b == 0.25 && rule == ForceRule::keep) {
  if (closed_form_) return;
  // Nodes log-spaced in c, 80 per decade, from c = 1e-5 (e ~ 1) until e < 0.005.
  y_.push_back(0.0);
  c_.push_back(0.0);
  e_.push_back(1.0);
  for (int k = 0;; ++k) {
    const double c = std::pow(10.0, -5.0 + k / 80.0);
    const double e = dimensionless_restitution(c, b, rule);
    if (!(e < e_.back())) throw std::runtime_error("COR table: restitution is not monotone in c");
    y_.push_back(-std::log(e));
    c_.push_back(c);
    e_.push_back(e);
    if (e < 0.0009) break;
    if (c > 1e4) throw std::runtime_error("COR table: c grows without bound for this damping law");
  }
  slope_ = pchip_slopes(y_, c_);
}

double CorTable::c_for(double e) const {
  if (e >= 1.0) return 0.0;
  if (closed_form_) return tsuji_keep_closed_form(e);
  const double y = -std::log(e);
  if (y > y_.back()) throw std::out_of_range("COR table: e below the tabulated range");
  return pchip_eval(y_, c_, slope_, y);
}

const CorTable& CorTable::get(double b, ForceRule rule) {
  static std::mutex mutex;
  static std::map<std::pair<double, int>, std::unique_ptr<CorTable>> tables;
  std::lock_guard<std::mutex> lock(mutex);
  auto& slot = tables[{b, static_cast<int>(rule)}];
  if (!slot) slot = std::make_unique<CorTable>(b, rule);
  return *slot;
}

}  // namespace frazil
