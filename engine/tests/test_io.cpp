// Results, checkpoints and resume through the real binary (physics.md check 8, resume).
#include <gtest/gtest.h>

#include <cstring>
#include <filesystem>
#include <fstream>

#include <nlohmann/json.hpp>

#include "frazil/io/h5_file.hpp"
#include "result_compare.hpp"

namespace fs = std::filesystem;
using namespace frazil;
using frazil::testing::expect_identical_results;
using frazil::testing::same;

namespace {

const std::string kBin = FRAZIL_ENGINE_BIN;

fs::path scratch(const std::string& name) {
  const fs::path p = fs::temp_directory_path() / ("frazil-io-" + name);
  fs::remove_all(p);
  return p;
}

std::string write_job(const std::string& name) {
  const fs::path p = fs::temp_directory_path() / ("frazil-io-job-" + name + ".json");
  // Low enough to land within the run: contacts (their history and impact statistics)
  // cross the checkpoints and the stops.
  std::ofstream(p) << R"({"name": "io test", "insertion": {"grid": [8, 8, 5], "radius_max": 0.017, "base_height": 0.02},
    "time": {"duration": 0.06},
    "output": {"diagnostics_every": 100, "snapshot_interval": 0.01, "checkpoint_interval": 0.02}})";
  return p.string();
}

int run(const std::string& args) { return WEXITSTATUS(std::system((kBin + " " + args + " --quiet").c_str())); }

}  // namespace

TEST(Io, ResultFileHasTheDocumentedLayout) {
  const fs::path out = scratch("layout");
  ASSERT_EQ(run("run " + write_job("layout") + " --out " + out.string() + " --threads 2"), 0);
  h5::Handle f = h5::open_file((out / "result.h5").string());
  EXPECT_EQ(h5::attr_string(f, "format"), "frazil-result");
  EXPECT_FALSE(h5::attr_string(f, "engine_version").empty());
  EXPECT_NE(h5::attr_string(f, "build_info").find("git"), std::string::npos);
  const auto job = nlohmann::json::parse(h5::attr_string(f, "job"));
  EXPECT_EQ(job["material"]["density"], 917);
  h5::Handle s = h5::open_group(f, "series");
  for (const char* n : {"time", "kinetic_energy", "mean_speed", "packing_fraction", "coordination_number",
                        "energy_residual", "dissipated_normal_damping", "dissipated_friction_slip"})
    EXPECT_TRUE(h5::exists(s, n)) << n;
  const auto time = h5::read_doubles(s, "time");
  EXPECT_EQ(time.size(), 1 + 12000 / 100);
  EXPECT_DOUBLE_EQ(time.back(), 0.06);
  // /impacts (docs/engine.md, proto/impacts.json): a row per series row.
  h5::Handle im = h5::open_group(f, "impacts");
  EXPECT_TRUE(same(h5::read_doubles(im, "time"), time));
  for (const char* kind : {"pair", "wall"}) {
    std::vector<hsize_t> ds, dr;
    h5::read_u64(im, std::string(kind) + "/speed", &ds);
    h5::read_u64(im, std::string(kind) + "/restitution", &dr);
    EXPECT_EQ(ds, (std::vector<hsize_t>{time.size(), 52})) << kind;
    EXPECT_EQ(dr, (std::vector<hsize_t>{time.size(), 20})) << kind;
  }
  h5::Handle snaps = h5::open_group(f, "snapshots");
  EXPECT_EQ(h5::list(snaps).size(), 7u);  // t = 0, 0.01, ..., 0.06
  std::vector<hsize_t> dims;
  h5::read_doubles(snaps, "12000/positions", &dims);
  EXPECT_EQ(dims, (std::vector<hsize_t>{320, 3}));
  EXPECT_TRUE(fs::exists(out / "result.xdmf"));
  EXPECT_TRUE(fs::exists(out / "checkpoint.h5"));
  EXPECT_FALSE(fs::exists(out / "snapshots"));
  // A second run into the same directory is refused.
  EXPECT_EQ(run("run " + write_job("layout") + " --out " + out.string()), 2);
}

TEST(Io, StopThenResumeEqualsUninterruptedRunBitwise) {
  const std::string job = write_job("resume");
  const fs::path whole = scratch("whole"), parts = scratch("parts");
  ASSERT_EQ(run("run " + job + " --out " + whole.string() + " --threads 2"), 0);
  // Stopped between checkpoints (as on SIGTERM), resumed with another thread count.
  ASSERT_EQ(run("run " + job + " --out " + parts.string() + " --threads 2 --stop-at-step 5321"), 3);
  EXPECT_FALSE(fs::exists(parts / "result.h5"));
  ASSERT_EQ(run("resume " + parts.string() + " --threads 1"), 0);
  expect_identical_results(whole, parts);
}

// The run driver steps through Simulation::run, groups of steps ending at every step
// anything observes (diagnostics, snapshots, checkpoints, the stop): run in groups of up
// to 4 steps, stopped at an odd step, resumed one step per sweep on another thread count,
// the files are those of the default run.
TEST(Io, StepGroupsInTheDriverChangeNoResult) {
  const std::string job = write_job("groups");
  const fs::path whole = scratch("whole3"), grouped = scratch("grouped");
  ASSERT_EQ(run("run " + job + " --out " + whole.string() + " --threads 2 --steps-per-sweep 1"), 0);
  ASSERT_EQ(run("run " + job + " --out " + grouped.string() + " --threads 2 --steps-per-sweep 4 --stop-at-step 5323"), 3);
  ASSERT_EQ(run("resume " + grouped.string() + " --threads 1 --steps-per-sweep 3"), 0);
  expect_identical_results(whole, grouped);
}

TEST(Io, CrashLosesNoFinishedWork) {
  const std::string job = write_job("crash");
  const fs::path whole = scratch("whole2"), crashed = scratch("crashed");
  ASSERT_EQ(run("run " + job + " --out " + whole.string()), 0);
  // Dies without warning after the checkpoint at step 4000 and snapshots up to 6000.
  EXPECT_NE(run("run " + job + " --out " + crashed.string() + " --crash-at-step 7000"), 0);
  ASSERT_TRUE(fs::exists(crashed / "checkpoint.h5"));
  ASSERT_EQ(run("resume " + crashed.string()), 0);
  expect_identical_results(whole, crashed);
  EXPECT_EQ(run("resume " + crashed.string()), 0);  // already finished: nothing to do
}
