// A settled bed as a starting point (docs/job-reference.md, "From a settled bed"):
// continuing a finished run (bitwise as one run, physics.md check 8), branching from its
// checkpoint (which contacts keep their history), and packings whose particles touch
// (the overlap bound, contacts counted at t = 0, the energy ledger, physics.md check 7).
#include <gtest/gtest.h>

#include <omp.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>

#include <nlohmann/json.hpp>

#include "frazil/contact_carry.hpp"
#include "frazil/insertion.hpp"
#include "frazil/io/checkpoint.hpp"
#include "frazil/io/h5_file.hpp"
#include "frazil/run_driver.hpp"
#include "result_compare.hpp"

namespace fs = std::filesystem;
using namespace frazil;
using frazil::testing::expect_identical_results;

namespace {

const std::string kBin = FRAZIL_ENGINE_BIN;

fs::path scratch(const std::string& name) {
  const fs::path p = fs::temp_directory_path() / ("frazil-branch-" + name);
  fs::remove_all(p);
  return p;
}

// A small frictional bed between walls (so that wall contacts carry too), settled by
// 0.3 s; a shorter run's end (0.15 s) is a diagnostics step.
nlohmann::json bed_job(double duration) {
  nlohmann::json doc = nlohmann::json::parse(R"({"name": "bed", "insertion": {"grid": [8, 8, 5], "radius_max": 0.017, "base_height": 0.02},
    "domain": {"sides": "walls"},
    "output": {"diagnostics_every": 500, "snapshot_interval": 0.05, "checkpoint_interval": 0.1}})");
  doc["time"]["duration"] = duration;
  return doc;
}

std::string write_json(const std::string& name, const nlohmann::json& doc) {
  const fs::path p = fs::temp_directory_path() / ("frazil-branch-" + name + "-" + std::to_string(getpid()) + ".json");
  std::ofstream(p) << doc.dump();
  return p.string();
}

int run(const std::string& args) { return WEXITSTATUS(std::system((kBin + " " + args + " --quiet 2>/dev/null").c_str())); }

// The settled parent every branch test starts from: run once per test process (ctest
// runs each test in a process of its own, several at once: each its own folder).
const fs::path& parent_run() {
  static const fs::path dir = [] {
    const fs::path d = scratch("parent-" + std::to_string(getpid()));
    EXPECT_EQ(run("run " + write_json("parent", bed_job(0.3)) + " --out " + d.string() + " --threads 2"), 0);
    return d;
  }();
  return dir;
}

// The parent's filled document with insertion from its checkpoint and `patch` merged in.
JobConfig branch_job(const nlohmann::json& patch) {
  h5::Handle f = h5::open_file((parent_run() / "result.h5").string());
  nlohmann::json doc = nlohmann::json::parse(h5::attr_string(f, "job"));
  doc["insertion"] = {{"kind", "hdf5"}, {"path", (parent_run() / "checkpoint.h5").string()}};
  doc.merge_patch(patch);
  return parse_job(doc);
}

// A fresh Simulation of a job, as run_job makes it (contacts resolved at t = 0).
Simulation start(const JobConfig& job) {
  const ParticleInit init = insert_particles(job);
  check_particles(job, init);
  return Simulation(job.sim, init);
}

double last(const fs::path& dir, const std::string& series) {
  h5::Handle f = h5::open_file((dir / "result.h5").string());
  return h5::read_doubles(f, "series/" + series).back();
}

}  // namespace

// A finished 0.15 s run continued to 0.3 s is the 0.3 s run, bit for bit: every series
// row, every impact window and the snapshots from 0.15 s on, on 1 and 2 threads.
TEST(Continue, EqualsOneRunToTheNewEndBitwise) {
  const fs::path short_run = scratch("short");
  ASSERT_EQ(run("run " + write_json("short", bed_job(0.15)) + " --out " + short_run.string() + " --threads 2"), 0);
  for (const int threads : {1, 2}) {
    const fs::path cont = scratch("continued" + std::to_string(threads));
    ASSERT_EQ(run("continue " + short_run.string() + " --until 0.3 --out " + cont.string() + " --threads " +
                  std::to_string(threads)),
              0);
    expect_identical_results(parent_run(), cont, /*b_starts_later=*/true);
    const auto doc = nlohmann::json::parse(std::ifstream(cont / "job.json"));
    EXPECT_DOUBLE_EQ(doc["time"]["duration"].get<double>(), 0.3);
  }
  // Stopped halfway and resumed, a continuation is still the same run.
  const fs::path stopped = scratch("continued-stopped");
  ASSERT_EQ(run("continue " + short_run.string() + " --until 0.3 --out " + stopped.string() + " --stop-at-step 48765"), 3);
  ASSERT_EQ(run("resume " + stopped.string() + " --threads 1"), 0);
  expect_identical_results(parent_run(), stopped, true);
}

TEST(Continue, RefusesAnEarlierEndAnUnfinishedRunAndAnyOtherChange) {
  const fs::path short_run = scratch("short2");
  ASSERT_EQ(run("run " + write_json("short2", bed_job(0.15)) + " --out " + short_run.string()), 0);
  const auto before = fs::last_write_time(short_run / "checkpoint.h5");
  const auto size = fs::file_size(short_run / "checkpoint.h5");
  EXPECT_EQ(run("continue " + short_run.string() + " --until 0.1 --out " + scratch("early").string()), 2);
  EXPECT_EQ(run("continue " + short_run.string() + " --until 0.15 --out " + scratch("same").string()), 2);
  EXPECT_FALSE(fs::exists(scratch("early") / "checkpoint.h5"));
  // Nothing of the parent changed.
  EXPECT_EQ(fs::last_write_time(short_run / "checkpoint.h5"), before);
  EXPECT_EQ(fs::file_size(short_run / "checkpoint.h5"), size);
  EXPECT_TRUE(fs::exists(short_run / "result.h5"));

  const fs::path unfinished = scratch("unfinished");
  ASSERT_EQ(run("run " + write_json("unfinished", bed_job(0.15)) + " --out " + unfinished.string() + " --stop-at-step 1000"), 3);
  EXPECT_EQ(run("continue " + unfinished.string() + " --until 0.3 --out " + scratch("from-unfinished").string()), 2);

  // The check itself, field by field: a continuation is the same job, longer.
  const Checkpoint c = read_checkpoint((short_run / "checkpoint.h5").string());
  const nlohmann::json parent = nlohmann::json::parse(c.job_document);
  nlohmann::json doc = parent;
  doc["time"]["duration"] = 0.3;
  doc["name"] = "longer";
  EXPECT_NO_THROW(check_extension(parent, c.snapshot.step, parse_job(doc)));
  doc["material"]["friction"] = 0.1;
  try {
    check_extension(parent, c.snapshot.step, parse_job(doc));
    ADD_FAILURE() << "a changed friction passed as a continuation";
  } catch (const JobError& e) {
    EXPECT_EQ(e.field(), "material.friction");
    EXPECT_NE(e.why().find("branch"), std::string::npos) << e.why();
  }
  doc = parent;
  doc["time"]["duration"] = 0.1;
  try {
    check_extension(parent, c.snapshot.step, parse_job(doc));
    ADD_FAILURE() << "an earlier end passed as a continuation";
  } catch (const JobError& e) {
    EXPECT_EQ(e.field(), "time.duration");
  }
}

// Nothing the history depends on changed (only the duration and gravity): every contact
// in touch keeps its history, so none is a first touch of the branch's first window, and
// the branch starts with the parent's stored energy. (Only nearly: the branch's own first
// force pass moves each spring once more by the tangential motion over dt, as any
// force pass does: about 1 % of the stored energy here.)
TEST(Branch, AnUnchangedContactModelCarriesEveryContactsHistory) {
  const Simulation sim = start(branch_job({{"time", {{"duration", 0.01}}}, {"gravity", 9.0}}));
  const Diagnostics d = sim.diagnostics();
  EXPECT_GT(d.get("contacts"), 100);
  EXPECT_GT(d.get("wall_contacts"), 10);
  EXPECT_EQ(sim.impacts().total(ImpactKind::pair), 0u);
  EXPECT_EQ(sim.impacts().total(ImpactKind::wall), 0u);
  EXPECT_NEAR(d.get("elastic_energy_tangential"), last(parent_run(), "elastic_energy_tangential"),
              0.05 * last(parent_run(), "elastic_energy_tangential"));
  EXPECT_NEAR(d.get("elastic_energy_normal"), last(parent_run(), "elastic_energy_normal"),
              1e-6 * last(parent_run(), "elastic_energy_normal"));
}

// A new friction changes what the spring means: every contact starts fresh at t = 0 (e
// chosen from its normal speed, no spring) and the first window counts each one.
TEST(Branch, ANewFrictionStartsEveryContactFreshAndCountsIt) {
  const Simulation sim = start(branch_job({{"material", {{"friction", 0.1}}}}));
  const Diagnostics d = sim.diagnostics();
  EXPECT_EQ(double(sim.impacts().total(ImpactKind::pair)), d.get("contacts"));
  EXPECT_EQ(double(sim.impacts().total(ImpactKind::wall)), d.get("wall_contacts"));
  // Springs start at zero: what they hold is the first force pass's one step of motion.
  EXPECT_LT(d.get("elastic_energy_tangential"), 0.5 * last(parent_run(), "elastic_energy_tangential"));
}

// The restitution of pairs and that of walls are separate models: changing one restarts
// only its own contacts.
TEST(Branch, ANewRestitutionRestartsOnlyTheContactsItGoverns) {
  {
    const Simulation sim = start(branch_job({{"restitution", {{"model", "constant"}, {"e", 0.3}}}}));
    EXPECT_EQ(double(sim.impacts().total(ImpactKind::pair)), sim.diagnostics().get("contacts"));
    EXPECT_EQ(sim.impacts().total(ImpactKind::wall), 0u);
  }
  {
    const Simulation sim = start(branch_job({{"wall", {{"restitution", {{"model", "constant"}, {"e", 0.3}}}}}}));
    EXPECT_EQ(sim.impacts().total(ImpactKind::pair), 0u);
    EXPECT_EQ(double(sim.impacts().total(ImpactKind::wall)), sim.diagnostics().get("wall_contacts"));
  }
}

// The carry rule itself, section by section.
TEST(Branch, CarryRuleComparesTheSectionsEachKindOfContactDependsOn) {
  const nlohmann::json parent = branch_job(nlohmann::json::object()).document;
  auto rule = [&](const nlohmann::json& patch) {
    nlohmann::json child = parent;
    child.merge_patch(patch);
    return carry_rule(parent, child);
  };
  EXPECT_TRUE(rule({{"time", {{"duration", 1.0}}}}).pairs);
  EXPECT_TRUE(rule({{"domain", {{"sides", "periodic"}}}}).walls);
  EXPECT_FALSE(rule({{"material", {{"youngs_modulus", 1e9}}}}).pairs);
  EXPECT_FALSE(rule({{"material", {{"youngs_modulus", 1e9}}}}).walls);
  EXPECT_FALSE(rule({{"contact", {{"force_rule", "keep"}}}}).pairs);
  EXPECT_TRUE(rule({{"wall", {{"material", {{"friction", 0.9}}}}}}).pairs);
  EXPECT_FALSE(rule({{"wall", {{"material", {{"friction", 0.9}}}}}}).walls);
}

// The branch runs and its energy ledger closes as a fresh run's does (physics.md check 7:
// within 1e-4 of the initial energy), the stored energy of its contacts at t = 0 booked.
TEST(Branch, RunsAndItsEnergyLedgerCloses) {
  nlohmann::json patch = {{"material", {{"friction", 0.1}}}, {"time", {{"duration", 0.01}}}, {"name", "branch"}};
  h5::Handle f = h5::open_file((parent_run() / "result.h5").string());
  nlohmann::json doc = nlohmann::json::parse(h5::attr_string(f, "job"));
  doc["insertion"] = {{"kind", "hdf5"}, {"path", (parent_run() / "checkpoint.h5").string()}};
  doc.merge_patch(patch);
  const fs::path out = scratch("branch-run");
  ASSERT_EQ(run("run " + write_json("branch-run", doc) + " --out " + out.string()), 0);
  h5::Handle r = h5::open_file((out / "result.h5").string());
  double worst = 0;
  for (double v : h5::read_doubles(r, "series/energy_residual_relative")) worst = std::max(worst, std::abs(v));
  EXPECT_LT(worst, 1e-4);
  double parent_worst = 0;
  for (double v : h5::read_doubles(f, "series/energy_residual_relative")) parent_worst = std::max(parent_worst, std::abs(v));
  EXPECT_LT(parent_worst, 1e-4);
  EXPECT_DOUBLE_EQ(h5::read_doubles(r, "series/time").front(), 0.0);
}

// The parent's final snapshot as a packing file: it touches everywhere, passes the bound
// by a wide margin, and the first window counts every contact in touch at t = 0.
TEST(Packing, ASettledBedRunsAndItsContactsAreCountedAtTheStart) {
  h5::Handle f = h5::open_file((parent_run() / "result.h5").string());
  const std::string last_step = "snapshots/60000/";
  const fs::path packing = fs::temp_directory_path() / "frazil-branch-packing.h5";
  {
    h5::Handle p = h5::create_file(packing.string());
    for (const char* d : {"positions", "velocities", "angular_velocities"}) {
      std::vector<hsize_t> dims;
      const std::vector<double> v = h5::read_doubles(f, last_step + d, &dims);
      h5::write(p, d, v, dims);
    }
    h5::write(p, "radii", h5::read_doubles(f, last_step + "radii"));
  }
  nlohmann::json doc = nlohmann::json::parse(h5::attr_string(f, "job"));
  doc["insertion"] = {{"kind", "hdf5"}, {"path", packing.string()}};
  const JobConfig job = parse_job(doc);
  const Simulation sim = start(job);
  const Diagnostics d = sim.diagnostics();
  EXPECT_GT(d.get("contacts"), 100);
  EXPECT_LT(d.get("max_overlap_relative"), kMaxInitialOverlap / 10);  // a wide margin
  EXPECT_EQ(double(sim.impacts().total(ImpactKind::pair)), d.get("contacts"));
  EXPECT_EQ(double(sim.impacts().total(ImpactKind::wall)), d.get("wall_contacts"));
  EXPECT_LT(d.get("elastic_energy_tangential"), 0.5 * last(parent_run(), "elastic_energy_tangential"));
  EXPECT_GT(d.get("elastic_energy_normal"), 0.0);
}

// Past the bound, the refusal names the worst pair, or the particle and the wall, with
// its overlap as a fraction of R.
TEST(Packing, OverlapsPastTheBoundAreRefusedNamingTheWorst) {
  auto refusal = [](ParticleInit p, Sides sides) {
    nlohmann::json doc = {{"insertion", {{"kind", "hdf5"}, {"path", "unused.h5"}}},
                          {"domain", {{"size_x", 0.3}, {"size_y", 0.3}, {"sides", sides == Sides::walls ? "walls" : "periodic"}}}};
    const JobConfig job = parse_job(doc);
    try {
      check_particles(job, p);
    } catch (const JobError& e) {
      EXPECT_EQ(e.field(), "insertion.path");
      return std::string(e.why());
    }
    return std::string("passed");
  };
  const double r = 0.015;
  auto three = [&](double gap01, double gap12, double z) {
    ParticleInit p;
    p.x = {0.1, 0.1 + 2 * r - gap01, 0.1 + 4 * r - gap01 - gap12};
    p.y = {0.1, 0.1, 0.1};
    p.z = {z, z, z};
    p.vx = p.vy = p.vz = {0, 0, 0};
    p.radius = {r, r, r};
    return p;
  };
  // Touching within the bound (0.5 % of R) passes; 3 % between 1 and 2 is named.
  EXPECT_EQ(refusal(three(0.005 * r, 0.001 * r, 0.05), Sides::periodic), "passed");
  const std::string pair = refusal(three(0.005 * r, 0.03 * r, 0.05), Sides::periodic);
  EXPECT_NE(pair.find("particles 1 and 2 overlap by 0.03 of the smaller radius"), std::string::npos) << pair;
  // The ground: 0.5 % passes, 2 % is named, a centre below z = 0 is named as such.
  EXPECT_EQ(refusal(three(0, 0, r * 0.995), Sides::periodic), "passed");
  const std::string ground = refusal(three(0, 0, r * 0.98), Sides::periodic);
  EXPECT_NE(ground.find("overlaps the ground by 0.02 of its radius"), std::string::npos) << ground;
  EXPECT_NE(refusal(three(0, 0, -0.001), Sides::periodic).find("below the ground"), std::string::npos);
  // A wall: the first particle 5 % into x = 0.
  ParticleInit w = three(0, 0, 0.05);
  for (double& x : w.x) x -= 0.1 - 0.95 * r;
  const std::string wall = refusal(w, Sides::walls);
  EXPECT_NE(wall.find("particle 0"), std::string::npos) << wall;
  EXPECT_NE(wall.find("the wall x = 0 by 0.05 of its radius"), std::string::npos) << wall;
}

// A job whose final status was lost is handed out again with the final checkpoint its
// worker had shipped, and no result.h5: resuming assembles the result from the
// checkpoint's series (and whatever snapshots came with it) instead of returning empty.
TEST(Continue, AFinishedCheckpointWithoutItsResultGetsItsResultAgain) {
  const fs::path again = scratch("again");
  fs::create_directories(again);
  fs::copy_file(parent_run() / "checkpoint.h5", again / "checkpoint.h5");
  ASSERT_EQ(run("resume " + again.string()), 0);
  ASSERT_TRUE(fs::exists(again / "result.h5"));
  h5::Handle a = h5::open_file((parent_run() / "result.h5").string()), b = h5::open_file((again / "result.h5").string());
  for (const char* n : {"series/time", "series/kinetic_energy", "series/contacts"})
    EXPECT_TRUE(frazil::testing::same(h5::read_doubles(a, n), h5::read_doubles(b, n))) << n;
  EXPECT_TRUE(h5::read_u64(a, "impacts/pair/speed") == h5::read_u64(b, "impacts/pair/speed"));
  // A folder that has its result is left as it is.
  const auto written = fs::last_write_time(again / "result.h5");
  ASSERT_EQ(run("resume " + again.string()), 0);
  EXPECT_EQ(fs::last_write_time(again / "result.h5"), written);
}
