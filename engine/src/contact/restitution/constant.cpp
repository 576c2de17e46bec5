// restitution.model "constant": e fixed, whatever the impact speed (seed cases 0.9, 0.7,
// 0.5, 0.3; physics.md section 3).
#include <sstream>

#include "frazil/contact/restitution.hpp"
#include "frazil/job.hpp"

namespace frazil {
namespace {

class Constant final : public RestitutionLaw {
 public:
  explicit Constant(double e) : e_(e) {}
  double e(double) const override { return e_; }
  std::string label() const override {
    std::ostringstream s;
    s << "e = " << e_;
    return s.str();
  }

 private:
  double e_;
};

std::unique_ptr<RestitutionLaw> parse(const nlohmann::json& j, const std::string& where) {
  if (!j.contains("e")) throw JobError(where, "field 'e' is required (model 'constant')");
  const double e = j["e"], e_min = j.value("e_min", 0.01);
  if (e < e_min)
    throw JobError(where + ".e", "e = " + std::to_string(e) + " is below the floor e_min = " + std::to_string(e_min) +
                                     "; lower e_min");
  return std::make_unique<Constant>(e);
}

[[maybe_unused]] const bool registered = register_restitution_kind({"constant", {"e"}, parse});

}  // namespace
}  // namespace frazil
