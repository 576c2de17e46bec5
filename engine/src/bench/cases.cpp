#include "frazil/bench/cases.hpp"

#include <hdf5.h>
#include <omp.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <stdexcept>

#include "frazil/insertion.hpp"
#include "frazil/io/h5_file.hpp"
#include "frazil/job.hpp"

namespace fs = std::filesystem;

namespace frazil::bench {

namespace {

constexpr const char* kBedName = "bench/data/settle8k_bed.h5";
// The 8,000-sphere settle (bench settle8k, LIGGGHTS model) at 0.3 s, velocities included:
// a bed that still moves, as the settle spends most of its time in one.
constexpr const char* kMovingBedName = "bench/data/settle8k_moving_0.3s.h5";

void read_box(hid_t file, double box[6]) {
  if (H5Aexists(file, "box") <= 0) throw std::runtime_error("no attribute 'box'");
  h5::Handle a(H5Aopen(file, "box", H5P_DEFAULT), H5Aclose);
  h5::Handle space(H5Aget_space(a), H5Sclose);
  if (H5Sget_simple_extent_npoints(space) != 6) throw std::runtime_error("attribute 'box' must hold 6 numbers");
  if (H5Aread(a, H5T_NATIVE_DOUBLE, box) < 0) throw std::runtime_error("cannot read attribute 'box'");
}

void write_box(hid_t file, const double box[6]) {
  const hsize_t n = 6;
  h5::Handle space(H5Screate_simple(1, &n, nullptr), H5Sclose);
  h5::Handle a(H5Acreate2(file, "box", H5T_IEEE_F64LE, space, H5P_DEFAULT, H5P_DEFAULT), H5Aclose);
  H5Awrite(a, H5T_NATIVE_DOUBLE, box);
}

std::vector<double> interleave(const std::vector<double>& a, const std::vector<double>& b, const std::vector<double>& c) {
  std::vector<double> out(3 * a.size());
  for (std::size_t i = 0; i < a.size(); ++i) {
    out[3 * i] = a[i];
    out[3 * i + 1] = b[i];
    out[3 * i + 2] = c[i];
  }
  return out;
}

// The job front end fills every default of the schema: the cases start from the
// engine's own defaults (material, restitution, damping, dt, skin), as users' jobs do.
JobConfig job_for(nlohmann::json doc, bool frictionless, bool liggghts) {
  if (frictionless) doc["material"]["friction"] = 0.0;
  if (liggghts) {
    // LIGGGHTS 3.8 `hertz` + `tangential history`: the normal force as computed (it
    // may pull near the end of a contact) and a tangential dashpot while sticking,
    // gamma_t / gamma_n = sqrt(S_t / S_n) = sqrt(8 G* / (2 E*)).
    const JobConfig plain = parse_job(doc);
    const PairMaterial pm = mix(plain.sim.particle_material, plain.sim.particle_material);
    doc["contact"]["force_rule"] = "keep";
    doc["contact"]["tangential"]["damping_ratio"] = std::sqrt(8 * pm.g_star / (2 * pm.e_star));
  }
  return parse_job(doc);
}

}  // namespace

Bed read_bed(const std::string& path) {
  if (!fs::exists(path)) throw std::runtime_error("no file '" + path + "'");
  Bed bed;
  try {
    h5::Handle f = h5::open_file(path);
    std::vector<hsize_t> dims;
    const std::vector<double> pos = h5::read_doubles(f, "positions", &dims);
    if (dims.size() != 2 || dims[1] != 3) throw std::runtime_error("'positions' must be N x 3");
    const std::size_t n = dims[0];
    ParticleInit& p = bed.particles;
    p.x.resize(n); p.y.resize(n); p.z.resize(n);
    for (std::size_t i = 0; i < n; ++i) {
      p.x[i] = pos[3 * i]; p.y[i] = pos[3 * i + 1]; p.z[i] = pos[3 * i + 2];
    }
    p.radius = h5::read_doubles(f, "radii");
    if (p.radius.size() != n) throw std::runtime_error("'radii' must have N entries");
    p.vx.assign(n, 0); p.vy.assign(n, 0); p.vz.assign(n, 0);
    if (h5::exists(f, "velocities")) {
      const std::vector<double> v = h5::read_doubles(f, "velocities");
      if (v.size() != 3 * n) throw std::runtime_error("'velocities' must be N x 3");
      for (std::size_t i = 0; i < n; ++i) {
        p.vx[i] = v[3 * i]; p.vy[i] = v[3 * i + 1]; p.vz[i] = v[3 * i + 2];
      }
    }
    double box[6];
    read_box(f, box);
    bed.size_x = box[1] - box[0];
    bed.size_y = box[3] - box[2];
    // Periodic in x and y: bring every centre into [0, size).
    for (std::size_t i = 0; i < n; ++i) {
      p.x[i] -= box[0];
      p.y[i] -= box[2];
      p.x[i] -= bed.size_x * std::floor(p.x[i] / bed.size_x);
      p.y[i] -= bed.size_y * std::floor(p.y[i] / bed.size_y);
      if (p.x[i] >= bed.size_x) p.x[i] = 0;
      if (p.y[i] >= bed.size_y) p.y[i] = 0;
    }
  } catch (const h5::Error& e) {
    throw std::runtime_error("cannot read '" + path + "': " + e.what());
  }
  return bed;
}

void write_bed(const std::string& path, const Bed& bed, const std::string& description) {
  const ParticleInit& p = bed.particles;
  const std::size_t n = p.size();
  h5::Handle f = h5::create_file(path);
  h5::write(f, "positions", interleave(p.x, p.y, p.z), {n, 3});
  h5::write(f, "radii", p.radius);
  h5::write(f, "velocities", interleave(p.vx, p.vy, p.vz), {n, 3});
  double zmax = 0;
  for (std::size_t i = 0; i < n; ++i) zmax = std::max(zmax, p.z[i] + p.radius[i]);
  const double box[6] = {0, bed.size_x, 0, bed.size_y, 0, zmax};
  write_box(f, box);
  h5::set_attr(f, "description", description);
  h5::set_attr(f, "box_layout", std::string("xlo xhi ylo yhi zlo zhi; x and y periodic, ground plane z = 0"));
}

Bed tile(const Bed& bed, int tx, int ty, bool with_velocities) {
  Bed out;
  out.size_x = bed.size_x * tx;
  out.size_y = bed.size_y * ty;
  const ParticleInit& p = bed.particles;
  ParticleInit& q = out.particles;
  for (int a = 0; a < ty; ++a)
    for (int b = 0; b < tx; ++b)
      for (std::size_t i = 0; i < p.size(); ++i) {
        q.x.push_back(p.x[i] + b * bed.size_x);
        q.y.push_back(p.y[i] + a * bed.size_y);
        q.z.push_back(p.z[i]);
        q.radius.push_back(p.radius[i]);
        const bool v = with_velocities && !p.vx.empty();
        q.vx.push_back(v ? p.vx[i] : 0.0);
        q.vy.push_back(v ? p.vy[i] : 0.0);
        q.vz.push_back(v ? p.vz[i] : 0.0);
      }
  return out;
}

const std::vector<std::string>& case_names() {
  static const std::vector<std::string> names = {
      "dilute135k", "dense135k", "dense135k-moving", "settle8k", "scale8k", "scale32k", "scale135k", "scale500k", "paper135k"};
  return names;
}

namespace {
std::string find_data(const char* name) {
  if (fs::exists(name)) return name;
  std::error_code ec;
  fs::path dir = fs::read_symlink("/proc/self/exe", ec).parent_path();
  for (int up = 0; up < 6 && !dir.empty(); ++up, dir = dir.parent_path())
    if (fs::exists(dir / name)) return (dir / name).string();
  return {};
}
}  // namespace

std::string default_bed_path() { return find_data(kBedName); }

Case make_case(const std::string& full_name, const CaseOptions& opt) {
  std::string name = full_name;
  bool frictionless = false;
  const std::string suffix = "-frictionless";
  if (name.size() > suffix.size() && name.compare(name.size() - suffix.size(), suffix.size(), suffix) == 0) {
    frictionless = true;
    name.resize(name.size() - suffix.size());
  }
  if (std::find(case_names().begin(), case_names().end(), name) == case_names().end())
    throw std::invalid_argument("unknown case '" + full_name + "'");
  Case c;
  c.name = full_name;
  const nlohmann::json grid_settle = {{"grid", {20, 20, 20}}, {"radius", 0.015}, {"base_height", 0.14},
                                      {"shift", 0.1}, {"velocity", 0.05}, {"seed", 1}};
  auto from_grid = [&](int nx, int ny, int nz, std::int64_t steps, const std::string& what) {
    nlohmann::json ins = grid_settle;
    ins["grid"] = {nx, ny, nz};
    const JobConfig job = job_for({{"insertion", ins}}, frictionless, opt.liggghts);
    c.config = job.sim;
    c.init = insert_particles(job);
    c.steps = steps;
    c.what = what;
  };
  auto from_bed = [&](const Bed& bed, std::int64_t steps, const std::string& what) {
    const JobConfig job = job_for({{"insertion", grid_settle}}, frictionless, opt.liggghts);
    c.config = job.sim;
    c.config.domain.size_x = bed.size_x;
    c.config.domain.size_y = bed.size_y;
    c.init = bed.particles;
    c.steps = steps;
    c.what = what;
  };
  auto settled_bed = [&]() {
    const std::string path = opt.bed.empty() ? default_bed_path() : opt.bed;
    if (path.empty())
      throw std::runtime_error(std::string("no settled bed (") + kBedName +
                               "); make one with 'frazil-engine bench settle8k --save-final " + kBedName + "'");
    return read_bed(path);
  };
  if (!opt.input.empty()) {
    const Bed in = read_bed(opt.input);
    const bool whole = name == "settle8k" || name == "paper135k";
    from_bed(in, whole ? 100000 : 300, "from " + opt.input);
  } else if (name == "dilute135k") {
    from_grid(75, 75, 24, 300, "the paper's grid cloud 75 x 75 x 24 right after the start");
  } else if (name == "paper135k") {
    from_grid(75, 75, 24, 100000, "the paper case: 75 x 75 x 24 grid cloud, whole 0.5 s settle");
  } else if (name == "settle8k") {
    from_grid(20, 20, 20, 100000, "20 x 20 x 20 grid cloud, whole 0.5 s settle");
  } else if (name == "dense135k-moving") {
    const std::string path = find_data(kMovingBedName);
    if (path.empty())
      throw std::runtime_error(std::string("no moving bed (") + kMovingBedName +
                               "); make one with 'frazil-engine bench settle8k --steps 60000 --save-final " +
                               kMovingBedName + "'");
    from_bed(tile(read_bed(path), 4, 4, true), 300,
             "the 8,000-sphere settle at 0.3 s tiled 4 x 4, with its velocities (a bed that still moves)");
  } else {
    int t = 4;
    std::int64_t steps = 300;
    if (name == "scale8k") { t = 1; steps = 4800; }
    else if (name == "scale32k") { t = 2; steps = 1200; }
    else if (name == "scale500k") { t = 8; steps = 75; }
    from_bed(tile(settled_bed(), t, t), steps,
             "settled 8,000-sphere bed tiled " + std::to_string(t) + " x " + std::to_string(t) + ", at rest");
  }
  if (opt.steps > 0) c.steps = opt.steps;
  return c;
}

std::size_t peak_rss_bytes() {
  std::ifstream in("/proc/self/status");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind("VmHWM:", 0) == 0) return static_cast<std::size_t>(std::stoull(line.substr(6))) * 1024;
  return 0;
}

void reset_peak_rss() {
  std::ofstream out("/proc/self/clear_refs");
  out << "5";
}

double triad_bandwidth(int threads, std::size_t bytes_per_array, int reps) {
  const std::size_t n = bytes_per_array / sizeof(double);
  std::unique_ptr<double[]> a(new double[n]), b(new double[n]), c(new double[n]);
  omp_set_num_threads(threads);
#pragma omp parallel for schedule(static)
  for (std::size_t i = 0; i < n; ++i) {
    a[i] = 0;
    b[i] = 1.0 + i % 7;
    c[i] = 2.0;
  }
  double best = 1e30;
  for (int r = 0; r < reps; ++r) {
    const auto t0 = std::chrono::steady_clock::now();
    double* pa = a.get();
    const double* pb = b.get();
    const double* pc = c.get();
#pragma omp parallel for schedule(static)
    for (std::size_t i = 0; i < n; ++i) pa[i] = pb[i] + 3.0 * pc[i];
    best = std::min(best, std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  }
  volatile double sink = a[n / 2];
  (void)sink;
  return 3.0 * n * sizeof(double) / best;
}

}  // namespace frazil::bench
