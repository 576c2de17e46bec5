// restitution.model "power_law": e = min(1, (v0/v_c)^(-p)), the form Bridges, Hatzes &
// Lin (1984, Nature 309, 333) fitted to frost-covered ice spheres at 120-210 K, with
// v_c = 0.0077 cm/s and p = 0.234; the rings of Saturn are simulated with it (e.g. Salo
// 1991, Icarus 90, 254). Elastic below v_c, falling as a power of v0 above it.
#include <cmath>
#include <sstream>

#include "frazil/contact/restitution.hpp"
#include "frazil/job.hpp"

namespace frazil {
namespace {

class PowerLaw final : public RestitutionLaw {
 public:
  PowerLaw(double v_c, double p) : v_c_(v_c), p_(p) {}
  double e(double v) const override { return v <= v_c_ ? 1.0 : std::pow(v / v_c_, -p_); }
  std::string label() const override {
    std::ostringstream s;
    s << "power law (v0/v_c)^-" << p_ << ", v_c " << v_c_ << " m/s";
    return s.str();
  }
  std::pair<double, double> speed_span() const override { return {v_c_ / 10, 100 * v_c_}; }

 private:
  double v_c_, p_;
};

std::unique_ptr<RestitutionLaw> parse(const nlohmann::json& j, const std::string& where) {
  for (const char* f : {"v_c", "p"})
    if (!j.contains(f)) throw JobError(where, std::string("field '") + f + "' is required (model 'power_law')");
  return std::make_unique<PowerLaw>(j["v_c"].get<double>(), j["p"].get<double>());
}

[[maybe_unused]] const bool registered = register_restitution_kind({"power_law", {"v_c", "p"}, parse});

}  // namespace
}  // namespace frazil
