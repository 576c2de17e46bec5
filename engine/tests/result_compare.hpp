#pragma once
// Comparing two runs' result files bit for bit (the resume, step-group and continuation
// tests: physics.md check 8).
#include <gtest/gtest.h>

#include <algorithm>
#include <cstring>
#include <filesystem>
#include <limits>
#include <string>
#include <vector>

#include "frazil/io/h5_file.hpp"

namespace frazil::testing {

namespace fs = std::filesystem;

inline bool same(const std::vector<double>& a, const std::vector<double>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * 8) == 0;
}

// Every series and every snapshot dataset of two result files, bit for bit; with
// `b_starts_later`, b's snapshots are those of a from b's first one on (a continuation's).
inline void expect_identical_results(const fs::path& a, const fs::path& b, bool b_starts_later = false) {
  h5::Handle fa = h5::open_file((a / "result.h5").string()), fb = h5::open_file((b / "result.h5").string());
  h5::Handle sa = h5::open_group(fa, "series"), sb = h5::open_group(fb, "series");
  const auto names = h5::list(sa);
  ASSERT_EQ(names, h5::list(sb));
  for (const auto& n : names) {
    if (n == "neighbor_rebuilds") continue;  // counts the extra rebuild a restore does not make
    EXPECT_TRUE(same(h5::read_doubles(sa, n), h5::read_doubles(sb, n))) << "series " << n;
  }
  // The impact statistics, window by window (integers: equal, not close).
  h5::Handle ia = h5::open_group(fa, "impacts"), ib = h5::open_group(fb, "impacts");
  EXPECT_TRUE(same(h5::read_doubles(ia, "time"), h5::read_doubles(ib, "time")));
  std::uint64_t counted = 0;
  for (const char* d : {"pair/speed", "pair/restitution", "wall/speed", "wall/restitution"}) {
    const std::vector<std::uint64_t> ca = h5::read_u64(ia, d), cb = h5::read_u64(ib, d);
    EXPECT_TRUE(ca == cb) << "impacts " << d;
    for (std::uint64_t c : ca) counted += c;
  }
  EXPECT_GT(counted, 0u);
  h5::Handle pa = h5::open_group(fa, "snapshots"), pb = h5::open_group(fb, "snapshots");
  auto steps = h5::list(pa);
  if (b_starts_later) {
    // A continuation's snapshots start where it took over from its parent.
    long first = std::numeric_limits<long>::max();
    for (const auto& k : h5::list(pb)) first = std::min(first, std::stol(k));
    std::erase_if(steps, [&](const std::string& k) { return std::stol(k) < first; });
  }
  ASSERT_EQ(steps, h5::list(pb));
  for (const auto& s : steps)
    for (const char* d : {"positions", "velocities", "angular_velocities"})
      EXPECT_TRUE(same(h5::read_doubles(pa, s + "/" + d), h5::read_doubles(pb, s + "/" + d))) << s << "/" << d;
}

}  // namespace frazil::testing
