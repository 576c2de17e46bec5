#pragma once
// Measured figures of the physics checks, printed by the tests so that the numbers quoted
// in docs/physics-checks.md can be re-read from any `ctest -V` run.
#include <algorithm>
#include <cmath>
#include <cstdio>

namespace frazil::test {

// The largest |value| seen, printed as "figure NAME = VALUE" when it goes out of scope.
class WorstOf {
 public:
  explicit WorstOf(const char* name) : name_(name) {}
  WorstOf(const WorstOf&) = delete;
  WorstOf& operator=(const WorstOf&) = delete;
  ~WorstOf() { std::printf("figure %s = %.3g\n", name_, worst_); }
  void add(double value) { worst_ = std::max(worst_, std::fabs(value)); }

 private:
  const char* name_;
  double worst_ = 0;
};

inline void figure(const char* name, double value) { std::printf("figure %s = %.6g\n", name, value); }

}  // namespace frazil::test
