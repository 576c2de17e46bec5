// Bounds a job must meet before the engine allocates anything for it (issue 15, findings
// 5 and 9; docs/engine.md, "Bounds"): no integer overflow in the grid, the cell grid of
// the domain counted in the memory estimate, finite HDF5 input stored in the file itself,
// and a worker's inputs only inside its data dir. Each attack fails; the paper case and a
// valid HDF5 input still pass.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <functional>
#include <array>
#include <optional>
#include <sys/stat.h>
#include <unistd.h>

#include "frazil/insertion.hpp"
#include "frazil/io/h5_file.hpp"
#include "frazil/job.hpp"
#include "frazil/job_input.hpp"

namespace fs = std::filesystem;
using namespace frazil;

namespace {

constexpr double kGiB = double(1 << 30);

std::string field_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const JobError& e) {
    return e.field() + ": " + e.why();
  }
  return "";
}

fs::path temp_dir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("frazil-bounds-" + name + "-" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

// A packing of n spheres of radius 0.015 m on a 0.04 m lattice, one of them moved to `odd`.
void write_packing(const fs::path& path, int n, std::optional<std::array<double, 3>> odd = std::nullopt) {
  std::vector<double> pos;
  for (int i = 0; i < n; ++i) {
    pos.push_back(0.02 + 0.04 * (i % 5));
    pos.push_back(0.02 + 0.04 * ((i / 5) % 5));
    pos.push_back(0.02 + 0.04 * (i / 25));
  }
  if (odd) {
    pos[3 * (n - 1)] = (*odd)[0];
    pos[3 * (n - 1) + 1] = (*odd)[1];
    pos[3 * (n - 1) + 2] = (*odd)[2];
  }
  h5::Handle f = h5::create_file(path.string());
  h5::write(f, "positions", pos, {hsize_t(n), 3});
}

nlohmann::json hdf5_job(const fs::path& path) {
  return {{"insertion", {{"kind", "hdf5"}, {"path", path.string()}}},
          {"domain", {{"size_x", 0.2}, {"size_y", 0.2}}}};
}

void full_check(const JobConfig& job, double memory) { check_particles(job, insert_particles(job, memory), memory); }

}  // namespace

TEST(Bounds, GridSidesCannotOverflow) {
  // 2^31 wrapped to a negative int and passed validate; run then died with bad_alloc.
  const std::string e = field_of([] { parse_job({{"insertion", {{"grid", {2147483648LL, 1, 1}}}}}); });
  EXPECT_EQ(e.rfind("insertion.grid: ", 0), 0u) << e;
  const std::string big = field_of([] { parse_job({{"insertion", {{"grid", {100000, 100000, 100000}}}}}); });
  EXPECT_EQ(big.rfind("insertion.grid: ", 0), 0u) << big;
  EXPECT_NE(big.find("more than"), std::string::npos) << big;
  // A legitimate grid still parses to its count.
  EXPECT_EQ(parse_job({{"insertion", {{"grid", {10, 20, 3}}}}}).insertion.count, 600);
}

TEST(Bounds, TheCellGridOfTheDomainIsCountedBeforeAnythingIsMade) {
  // Four particles in 3 km x 3 km: 10^10 cells. Refused naming the domain, before any
  // particle or cell exists (a bad_alloc before).
  auto job_with_side = [](double side) {
    return parse_job({{"insertion", {{"grid", {2, 2, 1}}}}, {"domain", {{"size_x", side}, {"size_y", side}}}});
  };
  const JobConfig huge = job_with_side(3000);
  const CostEstimate c = grid_cloud_cost(huge);
  EXPECT_GT(c.cells, 9e9);
  EXPECT_GT(c.grid_bytes, 70 * kGiB);
  const std::string e = field_of([&] { insert_particles(huge, 4 * kGiB); });
  EXPECT_EQ(e.rfind("domain.size_x: ", 0), 0u) << e;
  EXPECT_NE(e.find("cells"), std::string::npos) << e;
  // 300 m (779 MB measured at peak) is 10^8 cells, 0.8 GB: refused by a 512 MiB worker,
  // accepted by a 4 GiB one.
  const JobConfig mid = job_with_side(300);
  EXPECT_NEAR(grid_cloud_cost(mid).grid_bytes, 8e8, 1e7);
  EXPECT_EQ(field_of([&] { insert_particles(mid, 0.5 * kGiB); }).rfind("domain.size_x: ", 0), 0u);
  EXPECT_EQ(field_of([&] { check_cost(mid, grid_cloud_cost(mid), 4 * kGiB); }), "");
}

TEST(Bounds, ThePaperCaseStillFits) {
  // 135,000 particles (the paper's bed): ~170 MiB with its grid, far inside a 4 GiB worker.
  const JobConfig job = parse_job({{"insertion", {{"count", 135000}}}});
  const CostEstimate c = grid_cloud_cost(job);
  EXPECT_LT(c.total(), 0.25 * kGiB);
  EXPECT_GT(c.particle_bytes, c.grid_bytes);
  EXPECT_EQ(field_of([&] { full_check(job, 4 * kGiB); }), "");
}

TEST(Bounds, TooManyParticlesAreRefusedBeforeTheyAreMade) {
  const JobConfig job = parse_job({{"insertion", {{"count", 100000000}}}});
  const std::string e = field_of([&] { insert_particles(job, 4 * kGiB); });
  EXPECT_EQ(e.rfind("insertion.count: ", 0), 0u) << e;
  EXPECT_NE(e.find("GiB"), std::string::npos) << e;
}

TEST(Bounds, NonFiniteHdf5PositionsAreRefused) {
  const fs::path d = temp_dir("nan");
  for (double bad : {std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity()}) {
    write_packing(d / "bad.h5", 30, std::array<double, 3>{0.1, 0.1, bad});
    const std::string e = field_of([&] { full_check(parse_job(hdf5_job(d / "bad.h5")), 4 * kGiB); });
    EXPECT_EQ(e.rfind("insertion.path: ", 0), 0u) << e;
    EXPECT_NE(e.find("not a finite number"), std::string::npos) << e;
  }
  write_packing(d / "good.h5", 30);
  EXPECT_EQ(field_of([&] { full_check(parse_job(hdf5_job(d / "good.h5")), 4 * kGiB); }), "");
  fs::remove_all(d);
}

TEST(Bounds, AFarOutHdf5ParticleIsRefusedByTheHeightOfItsGrid) {
  const fs::path d = temp_dir("far");
  write_packing(d / "far.h5", 30, std::array<double, 3>{0.1, 0.1, 1e6});
  const std::string e = field_of([&] { full_check(parse_job(hdf5_job(d / "far.h5")), 4 * kGiB); });
  EXPECT_EQ(e.rfind("insertion.path: ", 0), 0u) << e;
  EXPECT_NE(e.find("height"), std::string::npos) << e;
  fs::remove_all(d);
}

TEST(Bounds, Hdf5DatasetsMustBeStoredInTheFileItself) {
  const fs::path d = temp_dir("links");
  write_packing(d / "other.h5", 30);
  {
    h5::Handle f = h5::create_file((d / "linked.h5").string());
    ASSERT_GE(H5Lcreate_external((d / "other.h5").c_str(), "positions", f, "positions", H5P_DEFAULT, H5P_DEFAULT), 0);
  }
  const std::string e = field_of([&] { full_check(parse_job(hdf5_job(d / "linked.h5")), 4 * kGiB); });
  EXPECT_EQ(e.rfind("insertion.path: ", 0), 0u) << e;
  EXPECT_NE(e.find("external link"), std::string::npos) << e;
  EXPECT_EQ(field_of([&] { full_check(parse_job(hdf5_job(d / "other.h5")), 4 * kGiB); }), "");
  fs::remove_all(d);
}

TEST(Bounds, AWorkerReadsInputsOnlyInsideItsDataDir) {
  const fs::path d = temp_dir("worker");
  fs::create_directories(d / "data" / "jobs" / "job-1");
  write_packing(d / "data" / "jobs" / "job-1" / "input.h5", 30);
  write_packing(d / "outside.h5", 30);
  fs::create_symlink(d / "outside.h5", d / "data" / "link.h5");
  ::mkfifo((d / "data" / "fifo").c_str(), 0600);
  const std::string data = (d / "data").string();
  for (const fs::path& bad : {fs::path("/etc/passwd"), d / "outside.h5", d / "data" / "link.h5", d / "data" / "fifo",
                              d / "data" / "jobs", d / "data" / ".." / "outside.h5", d / "data" / "missing.h5"}) {
    JobConfig job = parse_job(hdf5_job(bad));
    const std::string e = field_of([&] { resolve_job_input(job, data, "job-1"); });
    EXPECT_EQ(e, "insertion.path: a worker reads input files only inside its data dir; submit jobs through the "
                 "service with insertion.packing or insertion.from_job") << bad;
  }
  // The service's layout: a packing or a job's final state is DATA/jobs/{id}/input.h5.
  JobConfig job = parse_job({{"insertion", {{"kind", "hdf5"}, {"packing", "pk-0123"}}},
                             {"domain", {{"size_x", 0.2}, {"size_y", 0.2}}}});
  resolve_job_input(job, data, "job-1");
  EXPECT_EQ(fs::path(job.insertion.path), fs::weakly_canonical(d / "data" / "jobs" / "job-1" / "input.h5"));
  EXPECT_EQ(field_of([&] { full_check(job, 4 * kGiB); }), "");
  JobConfig inside = parse_job(hdf5_job(d / "data" / "jobs" / "job-1" / "input.h5"));
  EXPECT_EQ(field_of([&] { resolve_job_input(inside, data, "job-1"); }), "");
  // The command line keeps local paths, and says what a packing id needs.
  JobConfig cli = parse_job({{"insertion", {{"kind", "hdf5"}, {"from_job", "job-1"}}},
                             {"domain", {{"size_x", 0.2}, {"size_y", 0.2}}}});
  EXPECT_EQ(field_of([&] { insert_particles(cli); }).rfind("insertion.from_job: ", 0), 0u);
  fs::remove_all(d);
}
