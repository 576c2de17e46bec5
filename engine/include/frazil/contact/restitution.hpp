#pragma once
// Coefficient-of-restitution models (physics.md section 3). A contact's e is chosen once,
// at first touch, from its normal approach speed v0 (seed: e(t) = e(v0(t))).
//
// Each model is one source file in src/contact/restitution/ that reads its own parameters
// from the job's `restitution` object, evaluates e(v0) and describes itself, and registers
// itself here (issue 30; as a LAMMPS GRANULAR sub-model parses its own coefficients and is
// one row in a registry). This is the only implementation of e(v0): the service's and the
// viewer's profiles and labels are the ones profile() gives.
#include <algorithm>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

namespace frazil {

// One model's e(v), before the floors common to every model (v_min, e_min, e <= 1).
class RestitutionLaw {
 public:
  virtual ~RestitutionLaw() = default;
  virtual double e(double v) const = 0;  // v >= v_min, m/s
  // One line naming the model and its parameters (plot legends, study member labels).
  virtual std::string label() const = 0;
  // The speeds where the profile changes, m/s: the sampled profile covers them.
  virtual std::pair<double, double> speed_span() const { return {0.01, 10.0}; }
};

// A model as the contact law holds it: the law and the floors. Copied at start-up only;
// evaluated once per contact, at first touch (one virtual call there, none per step).
class RestitutionModel {
 public:
  RestitutionModel();  // constant e = 0.5 (the schema's default)
  // From a `restitution` object with its defaults filled in; errors name fields under `where`.
  static RestitutionModel parse(const nlohmann::json& j, const std::string& where = "restitution");

  double operator()(double v0) const {
    return std::clamp(law_->e(std::max(v0, v_min)), e_min, 1.0);
  }
  const std::string& model() const { return model_; }
  std::string label() const { return law_->label(); }
  // {"model", "label", "speeds": [m/s], "e": [1]}: e(v0) sampled log-uniformly, 40 points a
  // decade, over whole decades covering [0.01, 10] m/s and the model's speed_span().
  nlohmann::json profile() const;

  double e_min = 0.01;  // floor on e
  double v_min = 1e-4;  // floor on v0, m/s

 private:
  struct Empty {};
  explicit RestitutionModel(Empty);
  std::string model_;
  std::shared_ptr<const RestitutionLaw> law_;
};

// A model kind: its name (`restitution.model`), its own fields (besides model, e_min and
// v_min, which every model has), and its parser, which gets the whole object.
struct RestitutionKind {
  std::string name;
  std::vector<std::string> fields;
  std::unique_ptr<RestitutionLaw> (*parse)(const nlohmann::json& j, const std::string& where);
};

// Called once per model, from a static initialiser in the model's source file.
bool register_restitution_kind(RestitutionKind kind);
std::vector<std::string> restitution_model_names();  // sorted

// {"pair": profile, "wall": profile}; "wall" only where its model differs from the pairs'.
nlohmann::json restitution_profiles(const RestitutionModel& pair, const RestitutionModel& wall,
                                    const nlohmann::json& pair_json, const nlohmann::json& wall_json);

// Monotone piecewise-cubic Hermite slopes (Fritsch & Carlson 1980) for nodes (x, y).
std::vector<double> pchip_slopes(const std::vector<double>& x, const std::vector<double>& y);
double pchip_eval(const std::vector<double>& x, const std::vector<double>& y,
                  const std::vector<double>& slope, double t);

}  // namespace frazil
