// The registry of restitution models and what every model shares: the floors, the field
// check, the sampled profile (restitution.hpp). The models are in restitution/*.cpp.
#include "frazil/contact/restitution.hpp"

#include <algorithm>
#include <cmath>
#include <map>

#include "frazil/job.hpp"

namespace frazil {

namespace {

// Function-local, so a model's static registration never runs before the map exists.
std::map<std::string, RestitutionKind>& kinds() {
  static std::map<std::string, RestitutionKind> table;
  return table;
}

std::string joined(const std::vector<std::string>& names) {
  std::string out;
  for (const auto& n : names) out += (out.empty() ? "" : ", ") + n;
  return out;
}

}  // namespace

bool register_restitution_kind(RestitutionKind kind) {
  const std::string name = kind.name;
  return kinds().emplace(name, std::move(kind)).second;
}

std::vector<std::string> restitution_model_names() {
  std::vector<std::string> out;
  for (const auto& [name, kind] : kinds()) out.push_back(name);
  return out;
}

RestitutionModel::RestitutionModel() : RestitutionModel(parse({{"model", "constant"}, {"e", 0.5}})) {}

RestitutionModel RestitutionModel::parse(const nlohmann::json& j, const std::string& where) {
  if (!j.is_object()) throw JobError(where, "a restitution model must be a JSON object");
  if (!j.contains("model") || !j["model"].is_string())
    throw JobError(where + ".model", "required: one of " + joined(restitution_model_names()));
  const std::string name = j["model"];
  const auto it = kinds().find(name);
  if (it == kinds().end())
    throw JobError(where + ".model", "unknown model '" + name + "'; known models: " + joined(restitution_model_names()));
  const RestitutionKind& kind = it->second;
  // A field of another model is refused, never ignored (issue 30).
  for (const auto& [key, value] : j.items()) {
    if (key == "model" || key == "e_min" || key == "v_min") continue;
    if (std::find(kind.fields.begin(), kind.fields.end(), key) == kind.fields.end())
      throw JobError(where + "." + key, "not a field of model '" + name + "' (its fields: " +
                                            joined(kind.fields) + ", e_min, v_min)");
  }
  RestitutionModel m{Empty{}};
  m.model_ = name;
  m.e_min = j.value("e_min", 0.01);
  m.v_min = j.value("v_min", 1e-4);
  m.law_ = kind.parse(j, where);
  return m;
}

// The default constructor goes through parse(), which fills this empty one (never seen
// outside parse()).
RestitutionModel::RestitutionModel(Empty) {}

nlohmann::json RestitutionModel::profile() const {
  const auto [lo, hi] = law_->speed_span();
  const int first = static_cast<int>(std::floor(std::log10(std::min(lo, 0.01)) + 1e-9));
  const int last = static_cast<int>(std::ceil(std::log10(std::max(hi, 10.0)) - 1e-9));
  constexpr int kPerDecade = 40;
  nlohmann::json speeds = nlohmann::json::array(), e = nlohmann::json::array();
  for (int k = 0; k <= (last - first) * kPerDecade; ++k) {
    const double v = std::pow(10.0, first + static_cast<double>(k) / kPerDecade);
    speeds.push_back(v);
    e.push_back((*this)(v));
  }
  return {{"model", model_}, {"label", label()}, {"speeds", speeds}, {"e", e}};
}

nlohmann::json restitution_profiles(const RestitutionModel& pair, const RestitutionModel& wall,
                                    const nlohmann::json& pair_json, const nlohmann::json& wall_json) {
  nlohmann::json out = {{"pair", pair.profile()}};
  if (wall_json != pair_json) out["wall"] = wall.profile();
  return out;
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

}  // namespace frazil
