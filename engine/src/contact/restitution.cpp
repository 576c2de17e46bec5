#include "frazil/contact/restitution.hpp"

#include <algorithm>
#include <cmath>

namespace frazil {

double higa_profile(double v, double e_max, double v_c) {
  if (v <= v_c) return e_max;
  const double l = std::log10(v / v_c);
  return e_max * std::pow(10.0, -l * l);  // (v/v_c)^(-log10(v/v_c)) = 10^(-log10^2(v/v_c))
}

std::vector<double> pchip_slopes(const std::vector<double>& x, const std::vector<double>& y) {
  const size_t n = x.size();
  std::vector<double> h(n - 1), delta(n - 1), m(n, 0.0);
  for (size_t k = 0; k + 1 < n; ++k) {
    h[k] = x[k + 1] - x[k];
    delta[k] = (y[k + 1] - y[k]) / h[k];
  }
  if (n == 2) {
    m[0] = m[1] = delta[0];
    return m;
  }
  for (size_t k = 1; k + 1 < n; ++k) {
    if (delta[k - 1] * delta[k] <= 0) {
      m[k] = 0;
    } else {  // weighted harmonic mean (Fritsch & Butland), keeps monotonicity
      const double w1 = 2 * h[k] + h[k - 1], w2 = h[k] + 2 * h[k - 1];
      m[k] = (w1 + w2) / (w1 / delta[k - 1] + w2 / delta[k]);
    }
  }
  // One-sided three-point ends, limited (as in Moler, Numerical Computing with MATLAB).
  auto end_slope = [](double h0, double h1, double d0, double d1) {
    double s = ((2 * h0 + h1) * d0 - h0 * d1) / (h0 + h1);
    if (s * d0 <= 0) s = 0;
    else if (d0 * d1 <= 0 && std::fabs(s) > std::fabs(3 * d0)) s = 3 * d0;
    return s;
  };
  m[0] = end_slope(h[0], h[1], delta[0], delta[1]);
  m[n - 1] = end_slope(h[n - 2], h[n - 3], delta[n - 2], delta[n - 3]);
  return m;
}

double pchip_eval(const std::vector<double>& x, const std::vector<double>& y,
                  const std::vector<double>& m, double t) {
  if (t <= x.front()) return y.front();
  if (t >= x.back()) return y.back();
  const size_t k = std::upper_bound(x.begin(), x.end(), t) - x.begin() - 1;
  const double h = x[k + 1] - x[k], s = (t - x[k]) / h;
  const double h00 = (1 + 2 * s) * (1 - s) * (1 - s), h10 = s * (1 - s) * (1 - s);
  const double h01 = s * s * (3 - 2 * s), h11 = s * s * (s - 1);
  return h00 * y[k] + h10 * h * m[k] + h01 * y[k + 1] + h11 * h * m[k + 1];
}

void RestitutionModel::finalize() {
  if (kind != Kind::table) return;
  log_v_.resize(table_v.size());
  for (size_t k = 0; k < table_v.size(); ++k) log_v_[k] = std::log(table_v[k]);
  slope_ = pchip_slopes(log_v_, table_e);
}

double RestitutionModel::operator()(double v0) const {
  const double v = std::max(v0, v_min);
  double value = e;
  switch (kind) {
    case Kind::constant: value = e; break;
    case Kind::higa: value = higa_profile(v, e_max, v_c); break;
    case Kind::table: value = pchip_eval(log_v_, table_e, slope_, std::log(v)); break;
  }
  return std::clamp(value, e_min, 1.0);
}

}  // namespace frazil
