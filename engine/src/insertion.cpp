#include "frazil/insertion.hpp"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <random>
#include <sstream>

#include "frazil/contact_carry.hpp"
#include "frazil/io/h5_file.hpp"
#include "frazil/neighbor/pair_list.hpp"

namespace frazil {

namespace {
double uniform01(std::mt19937_64& rng) { return static_cast<double>(rng() >> 11) * 0x1.0p-53; }
double uniform(std::mt19937_64& rng, double lo, double hi) { return lo + (hi - lo) * uniform01(rng); }

std::string gib(double bytes) {
  std::ostringstream s;
  s.precision(3);
  s << bytes / double(1 << 30) << " GiB";
  return s.str();
}

// The bytes every check must fit into, and how the messages name them.
double limit_bytes(double memory_bytes) { return memory_bytes > 0 ? memory_bytes : machine_memory_bytes(); }
std::string limit_name(double memory_bytes) { return memory_bytes > 0 ? "a worker's " : "this machine's "; }

void check_finite(const std::vector<double>& v, const char* what, const std::string& field) {
  for (std::size_t i = 0; i < v.size(); ++i)
    if (!std::isfinite(v[i]))
      throw JobError(field, "particle " + std::to_string(i) + " has a " + what + " that is not a finite number");
}

}  // namespace

double machine_memory_bytes() {
  return static_cast<double>(sysconf(_SC_PHYS_PAGES)) * static_cast<double>(sysconf(_SC_PAGE_SIZE));
}

CostEstimate estimate_cost(double n, const Domain& domain, double r_max, double z_extent) {
  CostEstimate c;
  c.particles = n;
  // ~210 B of particle state, ~8 listed pairs of ~140 B each per particle in a dense bed
  // (contact lists, history, wall lists).
  c.particle_bytes = n * (210.0 + 8 * 140.0);
  // The finest cell grid the engine builds is the overlap check's (cells 2 R_max wide,
  // make_grid): two uint32 per cell (cell starts and their fill copy, build_pairs). The
  // run's own grid (cells 2 R_max + skin wide, one uint32 per cell) is smaller. Doubles
  // throughout: a 3 km side over 3 cm cells must not overflow before it is refused.
  const double cutoff = 2 * r_max;
  c.cells_x = std::max(1.0, std::floor(domain.size_x / cutoff));
  c.cells_y = std::max(1.0, std::floor(domain.size_y / cutoff));
  c.cells_z = std::floor(std::max(0.0, z_extent) / cutoff) + 1;
  c.cells = c.cells_x * c.cells_y * c.cells_z;
  c.grid_bytes = 8.0 * c.cells;
  return c;
}

void check_cost(const JobConfig& job, const CostEstimate& c, double memory_bytes) {
  const double limit = 0.8 * limit_bytes(memory_bytes);
  const std::string of = limit_name(memory_bytes) + gib(limit_bytes(memory_bytes));
  if (c.particles > double(kMaxParticles))
    throw JobError(job.insertion.source_field(), std::to_string(std::int64_t(c.particles)) + " particles are more than the " +
                                                     std::to_string(kMaxParticles) + " a job may have");
  if (!(c.total() <= limit)) {
    std::ostringstream why;
    why.precision(3);
    if (c.particle_bytes > limit) {
      why << std::int64_t(c.particles) << " particles need about " << gib(c.particle_bytes) << ", more than 80% of " << of
          << "; use fewer particles";
      throw JobError(job.insertion.source_field(), why.str());
    }
    const Domain& d = job.sim.domain;
    why << "the neighbour-search grid of " << c.cells << " cells (" << c.cells_x << " x " << c.cells_y << " x " << c.cells_z
        << ") needs about " << gib(c.grid_bytes) << ", with the particles' " << gib(c.particle_bytes)
        << " more than 80% of " << of << "; ";
    if (c.cells_x * c.cells_y * 8.0 + c.particle_bytes > limit) {
      why << "use a smaller domain than " << d.size_x << " m x " << d.size_y << " m";
      throw JobError("domain.size_x", why.str());
    }
    why << "the particles reach over " << (c.cells_z - 1) * 2 * job.insertion.radius_max
        << " m of height; start them closer together";
    throw JobError(job.insertion.source_field(), why.str());
  }
}

CostEstimate grid_cloud_cost(const JobConfig& job) {
  const InsertionSpec& ins = job.insertion;
  const double jitter = ins.shift * (ins.spacing - 2 * ins.radius_max) / 2;
  return estimate_cost(double(ins.count), job.sim.domain, ins.radius_max, (ins.nz - 1) * ins.spacing + 2 * jitter);
}

ParticleInit insert_particles(const JobConfig& job, double memory_bytes) {
  const InsertionSpec& ins = job.insertion;
  ParticleInit p;
  if (ins.kind == InsertionSpec::Kind::hdf5) {
    if (ins.path.empty())
      throw JobError(ins.source_field(), "names a file the service keeps; the engine command line reads a local file: "
                                         "give insertion.path");
    if (!std::filesystem::exists(ins.path)) throw JobError("insertion.path", "no file '" + ins.path + "'");
    try {
      h5::Handle f = h5::open_file(ins.path);
      if (is_checkpoint_file(f)) {
        // Another run's state with its contacts (a branch): the count first, as below.
        std::vector<hsize_t> dims;
        {
          h5::Handle g = h5::open_group(f, "particles");
          dims = h5::local_dataset_dims(g, "x");
        }
        check_cost(job, estimate_cost(double(dims.empty() ? 0 : dims[0]), job.sim.domain, ins.radius_max, 0.0),
                   memory_bytes);
        f = h5::Handle();
        return particles_from_checkpoint(ins.path, job, ins.source_field());
      }
      // The shapes first: nothing is read (allocated) before the count is known to fit.
      const std::vector<hsize_t> dims = h5::local_dataset_dims(f, "positions");
      if (dims.size() != 2 || dims[1] != 3) throw JobError(ins.source_field(), "dataset 'positions' must be N x 3");
      const std::size_t n = dims[0];
      check_cost(job, estimate_cost(double(n), job.sim.domain, ins.radius_max, 0.0), memory_bytes);
      const bool radii = h5::exists(f, "radii");
      if (radii && h5::local_dataset_dims(f, "radii") != std::vector<hsize_t>{n})
        throw JobError(ins.source_field(), "dataset 'radii' must have N entries");
      for (const char* name : {"velocities", "angular_velocities"})
        if (h5::exists(f, name) && h5::local_dataset_dims(f, name) != std::vector<hsize_t>{n, 3})
          throw JobError(ins.source_field(), std::string("dataset '") + name + "' must be N x 3");
      auto read_vectors = [&](const char* name, std::vector<double>& a, std::vector<double>& b, std::vector<double>& c) {
        a.assign(n, 0); b.assign(n, 0); c.assign(n, 0);
        if (!h5::exists(f, name)) return;
        const std::vector<double> v = h5::read_doubles(f, name);
        for (std::size_t i = 0; i < n; ++i) {
          a[i] = v[3 * i]; b[i] = v[3 * i + 1]; c[i] = v[3 * i + 2];
        }
      };
      read_vectors("positions", p.x, p.y, p.z);
      p.radius = radii ? h5::read_doubles(f, "radii") : std::vector<double>(n, ins.radius);
      read_vectors("velocities", p.vx, p.vy, p.vz);
      read_vectors("angular_velocities", p.wx, p.wy, p.wz);
    } catch (const h5::Error& e) {
      throw JobError(ins.source_field(), std::string("cannot read '") + ins.path + "': " + e.what());
    }
    return p;
  }
  // Checked before the cloud is drawn (issue 15, finding 9: particles came first).
  check_cost(job, grid_cloud_cost(job), memory_bytes);
  std::mt19937_64 rng(ins.seed);
  const std::size_t n = static_cast<std::size_t>(ins.count);
  p.radius.reserve(n); p.x.reserve(n); p.y.reserve(n); p.z.reserve(n);
  p.vx.reserve(n); p.vy.reserve(n); p.vz.reserve(n);
  const double s = ins.spacing;
  const double jitter = ins.shift * (s - 2 * ins.radius_max) / 2;
  const bool poly = ins.radius_max > ins.radius;
  for (std::size_t k = 0; k < n; ++k) {
    const std::size_t ix = k % ins.nx, iy = (k / ins.nx) % ins.ny, iz = k / (std::size_t(ins.nx) * ins.ny);
    p.radius.push_back(poly ? uniform(rng, ins.radius, ins.radius_max) : ins.radius);
    p.x.push_back((ix + 0.5) * s + uniform(rng, -jitter, jitter));
    p.y.push_back((iy + 0.5) * s + uniform(rng, -jitter, jitter));
    p.z.push_back(ins.base_height + iz * s + uniform(rng, -jitter, jitter));
    p.vx.push_back(uniform(rng, -ins.velocity, ins.velocity));
    p.vy.push_back(uniform(rng, -ins.velocity, ins.velocity));
    p.vz.push_back(uniform(rng, -ins.velocity, ins.velocity));
  }
  return p;
}

void check_particles(const JobConfig& job, const ParticleInit& init, double memory_bytes) {
  const std::size_t n = init.size();
  const std::string source = job.insertion.source_field();
  if (n == 0) throw JobError("insertion", "no particles to simulate");
  // NaN compares false with everything, so it passed the ground check below (issue 15,
  // finding 9): every number must be finite before any is compared.
  check_finite(init.x, "position", source);
  check_finite(init.y, "position", source);
  check_finite(init.z, "position", source);
  check_finite(init.vx, "velocity", source);
  check_finite(init.vy, "velocity", source);
  check_finite(init.vz, "velocity", source);
  check_finite(init.radius, "radius", source);
  const Domain& dom = job.sim.domain;
  double r_min = init.radius[0], r_max = 0, top = 0, v_init = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const double r = init.radius[i];
    if (!(r > 0)) throw JobError(source, "particle " + std::to_string(i) + " has a non-positive radius");
    r_min = std::min(r_min, r);
    r_max = std::max(r_max, r);
    top = std::max(top, init.z[i]);
    v_init = std::max(v_init, std::sqrt(init.vx[i] * init.vx[i] + init.vy[i] * init.vy[i] + init.vz[i] * init.vz[i]));
    if (dom.sides == Sides::periodic && (init.x[i] < -dom.size_x || init.x[i] > 2 * dom.size_x ||
                                         init.y[i] < -dom.size_y || init.y[i] > 2 * dom.size_y)) {
      std::ostringstream why;
      why << "particle " << i << " at (" << init.x[i] << ", " << init.y[i] << ") m lies more than one period outside the "
          << dom.size_x << " m x " << dom.size_y << " m footprint";
      throw JobError(source, why.str());
    }
  }
  // Ground and walls: the same bound as pairs (kMaxInitialOverlap of the radius).
  for (std::size_t i = 0; i < n; ++i) {
    const double r = init.radius[i];
    if (!(init.z[i] > 0)) {
      std::ostringstream why;
      why << "particle " << i << " at (" << init.x[i] << ", " << init.y[i] << ", " << init.z[i]
          << ") m has its centre at or below the ground (z = 0); lift the packing by at least its radius " << r << " m";
      throw JobError(source, why.str());
    }
    struct Touch { double d; const char* what; };
    Touch worst{r - init.z[i], "the ground"};
    if (dom.sides == Sides::walls)
      for (const Touch t : {Touch{r - init.x[i], "the wall x = 0"}, Touch{init.x[i] + r - dom.size_x, "the wall x = size_x"},
                            Touch{r - init.y[i], "the wall y = 0"}, Touch{init.y[i] + r - dom.size_y, "the wall y = size_y"}})
        if (t.d > worst.d) worst = t;
    if (worst.d <= 0) continue;
    if (worst.d > kMaxInitialOverlap * r) {
      std::ostringstream why;
      why.precision(4);
      why << "particle " << i << " at (" << init.x[i] << ", " << init.y[i] << ", " << init.z[i] << ") m overlaps "
          << worst.what << " by " << worst.d / r << " of its radius R (" << worst.d << " m); initial overlaps may be at most "
          << kMaxInitialOverlap << " R (docs/job-reference.md, \"Packings with contacts\")";
      throw JobError(source, why.str());
    }
  }
  // The cell grids span the particles' height: one far-out particle makes it tall
  // (issue 15, finding 5), so the grid is counted before any is built.
  const double bottom = *std::min_element(init.z.begin(), init.z.end());
  check_cost(job, estimate_cost(double(n), dom, r_max, top - bottom), memory_bytes);
  // Overlaps, found with the neighbour search itself (skin 0), bounded by
  // kMaxInitialOverlap of the smaller radius.
  const CellGrid grid = make_grid(dom, 2 * r_max, init.z);
  const PairList pairs = build_pairs(grid, dom, 0.0, init.x, init.y, init.z, init.radius);
  double worst = 0;
  std::size_t worst_pair = 0;
  for (std::size_t q = 0; q < pairs.size(); ++q) {
    const std::uint32_t a = pairs.first[q], b = pairs.second[q];
    double dx = init.x[b] - init.x[a], dy = init.y[b] - init.y[a];
    if (dom.sides == Sides::periodic) {  // the minimum image, as build_pairs found the pair
      dx -= dom.size_x * std::round(dx / dom.size_x);
      dy -= dom.size_y * std::round(dy / dom.size_y);
    }
    const double dz = init.z[b] - init.z[a];
    const double ra = init.radius[a], rb = init.radius[b];
    const double d = ra + rb - std::sqrt(dx * dx + dy * dy + dz * dz);
    if (!(d > 0)) continue;
    const double ratio = d / std::min(ra, rb);
    if (ratio > worst) {
      worst = ratio;
      worst_pair = q;
    }
  }
  if (worst > kMaxInitialOverlap) {
    const std::uint32_t a = pairs.first[worst_pair], b = pairs.second[worst_pair];
    std::ostringstream why;
    why.precision(4);
    why << "particles " << a << " and " << b << " overlap by " << worst << " of the smaller radius R ("
        << worst * std::min(init.radius[a], init.radius[b]) << " m), the most of any pair; initial overlaps may be at most "
        << kMaxInitialOverlap << " R (docs/job-reference.md, \"Packings with contacts\")";
    throw JobError(source, why.str());
  }
  // dt against the fastest impact: free fall from the top plus the initial speed. (An
  // initial overlap within the bound needs nothing more: kMaxInitialOverlap, insertion.hpp.)
  const double impact = std::sqrt(2 * job.sim.gravity * top) + v_init;
  std::string why;
  const double limit = stable_dt_limit(job, r_min, impact, &why);
  if (job.sim.dt > limit) {
    std::ostringstream msg;
    msg.precision(3);
    msg << job.sim.dt << " s exceeds the stability limit " << limit << " s (" << why << "); use dt <= " << limit;
    throw JobError("time.dt", msg.str());
  }
}

ParticleInit prepare_particles(const JobConfig& job, double memory_bytes) {
  ParticleInit init = insert_particles(job, memory_bytes);
  check_particles(job, init, memory_bytes);
  return init;
}

}  // namespace frazil
