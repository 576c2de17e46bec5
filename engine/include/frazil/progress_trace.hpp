#pragma once
// What a run's ProgressMeter was told, in order: each update (step, wall seconds since the
// run's start) and each landing forecast. `frazil-engine run --progress-trace FILE` writes
// it; the ETA tests replay recorded runs through the meter with the recorded clock, so the
// ETA is tuned and checked on real settles, the same figure on every machine (issue 29:
// a machine's speed moves by 30 % within a minute, which no end-to-end timing can separate
// from the meter's own error).
#include <cstdint>
#include <iosfwd>
#include <string>
#include <vector>

#include "frazil/landing_forecast.hpp"

namespace frazil {

struct ProgressTrace {
  struct Event {
    bool landing = false;  // a forecast (set_landing), else an update
    std::int64_t step = 0;
    double t = 0;  // wall seconds since the run started
    LandingForecast forecast;
  };
  std::int64_t first_step = 0, total_steps = 0;
  double dt = 0;
  std::vector<Event> events;

  // A forecast keeps at most this many landings (every k-th, each then standing for k
  // particles): the shares it gives move by less than 1/kMostLandings.
  static constexpr std::size_t kMostLandings = 256;

  void update(std::int64_t step, double t) { events.push_back({false, step, t, {}}); }
  void landing(std::int64_t step, double t, const LandingForecast& f);

  void write(std::ostream& out) const;
  static ProgressTrace read(std::istream& in);  // throws std::runtime_error naming the line
  void save(const std::string& path) const;
  static ProgressTrace load(const std::string& path);
};

}  // namespace frazil
