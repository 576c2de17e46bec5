// restitution.model "higa": Higa, Arakawa & Maeno (1998), ice spheres on ice: e = e_max for
// v0 <= v_c, else e_max (v0/v_c)^(-log10(v0/v_c)), so log10 e falls with the square of
// log10(v0/v_c) (physics.md section 3; the seed uses e_max = 0.89, v_c = 0.5 m/s).
#include <cmath>
#include <sstream>

#include "frazil/contact/restitution.hpp"
#include "frazil/job.hpp"

namespace frazil {
namespace {

class Higa final : public RestitutionLaw {
 public:
  Higa(double e_max, double v_c) : e_max_(e_max), v_c_(v_c) {}
  double e(double v) const override {
    if (v <= v_c_) return e_max_;
    const double l = std::log10(v / v_c_);
    return e_max_ * std::pow(10.0, -l * l);  // (v/v_c)^(-log10(v/v_c)) = 10^(-log10^2(v/v_c))
  }
  std::string label() const override {
    std::ostringstream s;
    s << "Higa e_max " << e_max_ << ", v_c " << v_c_ << " m/s";
    return s.str();
  }
  // Check 3 of physics.md section 8 covers [v_c/10, 20 v_c].
  std::pair<double, double> speed_span() const override { return {v_c_ / 10, 20 * v_c_}; }

 private:
  double e_max_, v_c_;
};

std::unique_ptr<RestitutionLaw> parse(const nlohmann::json& j, const std::string& where) {
  for (const char* f : {"e_max", "v_c"})
    if (!j.contains(f)) throw JobError(where, std::string("field '") + f + "' is required (model 'higa')");
  return std::make_unique<Higa>(j["e_max"].get<double>(), j["v_c"].get<double>());
}

[[maybe_unused]] const bool registered = register_restitution_kind({"higa", {"e_max", "v_c"}, parse});

}  // namespace
}  // namespace frazil
