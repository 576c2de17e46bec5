#include "frazil/progress_trace.hpp"

#include <cmath>
#include <fstream>
#include <iomanip>
#include <sstream>
#include <stdexcept>

namespace frazil {

namespace {
constexpr const char* kMagic = "frazil-progress-trace";
constexpr int kVersion = 1;
}  // namespace

void ProgressTrace::landing(std::int64_t step, double t, const LandingForecast& f) {
  Event e{true, step, t, {}};
  e.forecast.in_bed_share = f.in_bed_share;
  e.forecast.particles = f.particles;
  const std::size_t m = f.landing_in.size();
  if (m <= kMostLandings) {
    e.forecast.landing_in = f.landing_in;
  } else {
    const std::size_t k = (m + kMostLandings - 1) / kMostLandings;
    for (std::size_t i = k - 1; i < m; i += k) e.forecast.landing_in.push_back(f.landing_in[i]);
    e.forecast.particles = static_cast<std::size_t>(std::llround(static_cast<double>(f.particles) / k));
  }
  events.push_back(std::move(e));
}

void ProgressTrace::write(std::ostream& out) const {
  out << kMagic << ' ' << kVersion << ' ' << first_step << ' ' << total_steps << ' '
      << std::setprecision(17) << dt << '\n';
  for (const Event& e : events) {
    out << (e.landing ? 'l' : 'u') << ' ' << e.step << ' ' << std::setprecision(9) << e.t;
    if (e.landing) {
      out << ' ' << e.forecast.in_bed_share << ' ' << e.forecast.particles << ' ' << e.forecast.landing_in.size();
      for (double v : e.forecast.landing_in) out << ' ' << std::setprecision(6) << v;
    }
    out << '\n';
  }
}

ProgressTrace ProgressTrace::read(std::istream& in) {
  ProgressTrace tr;
  std::string line, magic;
  int version = 0;
  if (!std::getline(in, line)) throw std::runtime_error("progress trace: empty");
  std::istringstream head(line);
  if (!(head >> magic >> version >> tr.first_step >> tr.total_steps >> tr.dt) || magic != kMagic || version != kVersion)
    throw std::runtime_error("progress trace: line 1 is not a '" + std::string(kMagic) + " 1' header");
  for (int n = 2; std::getline(in, line); ++n) {
    if (line.empty()) continue;
    std::istringstream s(line);
    char kind = 0;
    Event e;
    bool ok = static_cast<bool>(s >> kind >> e.step >> e.t) && (kind == 'u' || kind == 'l');
    if (ok && kind == 'l') {
      std::size_t m = 0;
      e.landing = true;
      ok = static_cast<bool>(s >> e.forecast.in_bed_share >> e.forecast.particles >> m);
      e.forecast.landing_in.resize(ok ? m : 0);
      for (double& v : e.forecast.landing_in) ok = ok && static_cast<bool>(s >> v);
    }
    if (!ok) throw std::runtime_error("progress trace: line " + std::to_string(n) + " is neither 'u STEP T' nor 'l STEP T ...'");
    tr.events.push_back(std::move(e));
  }
  return tr;
}

void ProgressTrace::save(const std::string& path) const {
  std::ofstream out(path);
  write(out);
  if (!out) throw std::runtime_error("cannot write the progress trace " + path);
}

ProgressTrace ProgressTrace::load(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("cannot read the progress trace " + path);
  return read(in);
}

}  // namespace frazil
