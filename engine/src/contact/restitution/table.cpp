// restitution.model "table": measured (v, e) points, interpolated by a monotone cubic
// (PCHIP, Fritsch & Carlson 1980) in log v, clamped to the end values outside them.
#include <cmath>
#include <sstream>

#include "frazil/contact/restitution.hpp"
#include "frazil/job.hpp"

namespace frazil {
namespace {

class Table final : public RestitutionLaw {
 public:
  Table(std::vector<double> v, std::vector<double> e) : v_(std::move(v)), e_(std::move(e)) {
    for (double x : v_) log_v_.push_back(std::log(x));
    slope_ = pchip_slopes(log_v_, e_);
  }
  double e(double v) const override { return pchip_eval(log_v_, e_, slope_, std::log(v)); }
  std::string label() const override { return "table (" + std::to_string(v_.size()) + " points)"; }
  std::pair<double, double> speed_span() const override { return {v_.front() / 1.5, v_.back() * 1.5}; }

 private:
  std::vector<double> v_, e_, log_v_, slope_;
};

std::unique_ptr<RestitutionLaw> parse(const nlohmann::json& j, const std::string& where) {
  if (!j.contains("points")) throw JobError(where, "field 'points' is required (model 'table')");
  const auto& pts = j["points"];
  if (!pts.is_array() || pts.size() < 2) throw JobError(where + ".points", "needs at least 2 [v, e] points");
  std::vector<double> vs, es;
  for (std::size_t k = 0; k < pts.size(); ++k) {
    const double v = pts[k][0], e = pts[k][1];
    if (k > 0 && !(v > vs.back())) {
      std::ostringstream why;
      why << "speeds must increase strictly, but point " << k << " has v = " << v << " after v = " << vs.back();
      throw JobError(where + ".points[" + std::to_string(k) + "]", why.str());
    }
    vs.push_back(v);
    es.push_back(e);
  }
  return std::make_unique<Table>(std::move(vs), std::move(es));
}

[[maybe_unused]] const bool registered = register_restitution_kind({"table", {"points"}, parse});

}  // namespace
}  // namespace frazil
