#include "frazil/insertion.hpp"

#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <random>
#include <sstream>

#include "frazil/io/h5_file.hpp"
#include "frazil/neighbor/pair_list.hpp"

namespace frazil {

namespace {
double uniform01(std::mt19937_64& rng) { return static_cast<double>(rng() >> 11) * 0x1.0p-53; }
double uniform(std::mt19937_64& rng, double lo, double hi) { return lo + (hi - lo) * uniform01(rng); }
}  // namespace

ParticleInit insert_particles(const JobConfig& job) {
  const InsertionSpec& ins = job.insertion;
  ParticleInit p;
  if (ins.kind == InsertionSpec::Kind::hdf5) {
    if (!std::filesystem::exists(ins.path)) throw JobError("insertion.path", "no file '" + ins.path + "'");
    try {
      h5::Handle f = h5::open_file(ins.path);
      std::vector<hsize_t> dims;
      const std::vector<double> pos = h5::read_doubles(f, "positions", &dims);
      if (dims.size() != 2 || dims[1] != 3) throw JobError("insertion.path", "dataset 'positions' must be N x 3");
      const std::size_t n = dims[0];
      p.x.resize(n); p.y.resize(n); p.z.resize(n);
      for (std::size_t i = 0; i < n; ++i) {
        p.x[i] = pos[3 * i]; p.y[i] = pos[3 * i + 1]; p.z[i] = pos[3 * i + 2];
      }
      p.radius = h5::exists(f, "radii") ? h5::read_doubles(f, "radii") : std::vector<double>(n, ins.radius);
      if (p.radius.size() != n) throw JobError("insertion.path", "dataset 'radii' must have N entries");
      p.vx.assign(n, 0); p.vy.assign(n, 0); p.vz.assign(n, 0);
      if (h5::exists(f, "velocities")) {
        const std::vector<double> vel = h5::read_doubles(f, "velocities", &dims);
        if (vel.size() != 3 * n) throw JobError("insertion.path", "dataset 'velocities' must be N x 3");
        for (std::size_t i = 0; i < n; ++i) {
          p.vx[i] = vel[3 * i]; p.vy[i] = vel[3 * i + 1]; p.vz[i] = vel[3 * i + 2];
        }
      }
    } catch (const h5::Error& e) {
      throw JobError("insertion.path", std::string("cannot read '") + ins.path + "': " + e.what());
    }
    return p;
  }
  std::mt19937_64 rng(ins.seed);
  const std::size_t n = static_cast<std::size_t>(ins.count);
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

double estimated_bytes(std::size_t n) {
  // ~210 B of particle state, ~8 listed pairs of ~140 B each per particle in a dense bed.
  return static_cast<double>(n) * (210.0 + 8 * 140.0);
}

void check_particles(const JobConfig& job, const ParticleInit& init) {
  const std::size_t n = init.size();
  if (n == 0) throw JobError("insertion", "no particles to simulate");
  const double bytes = estimated_bytes(n);
  const double phys = static_cast<double>(sysconf(_SC_PHYS_PAGES)) * static_cast<double>(sysconf(_SC_PAGE_SIZE));
  if (bytes > 0.8 * phys) {
    std::ostringstream why;
    why.precision(3);
    why << n << " particles need about " << bytes / (1 << 30) << " GiB, more than 80% of this machine's "
        << phys / (1 << 30) << " GiB; use fewer particles";
    throw JobError(job.insertion.kind == InsertionSpec::Kind::hdf5 ? "insertion.path" : "insertion.count", why.str());
  }
  const Domain& dom = job.sim.domain;
  double r_min = init.radius[0], top = 0, v_init = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const double r = init.radius[i];
    if (!(r > 0)) throw JobError("insertion.path", "particle " + std::to_string(i) + " has a non-positive radius");
    r_min = std::min(r_min, r);
    top = std::max(top, init.z[i]);
    v_init = std::max(v_init, std::sqrt(init.vx[i] * init.vx[i] + init.vy[i] * init.vy[i] + init.vz[i] * init.vz[i]));
    const bool outside = init.z[i] < r || (dom.sides == Sides::walls &&
        (init.x[i] < r || init.x[i] > dom.size_x - r || init.y[i] < r || init.y[i] > dom.size_y - r));
    if (outside) {
      std::ostringstream why;
      why << "particle " << i << " at (" << init.x[i] << ", " << init.y[i] << ", " << init.z[i]
          << ") m overlaps the ground or a wall";
      throw JobError("insertion", why.str());
    }
  }
  // Overlaps, found with the neighbour search itself (skin 0).
  double r_max = *std::max_element(init.radius.begin(), init.radius.end());
  const CellGrid grid = make_grid(dom, 2 * r_max, init.z);
  const PairList pairs = build_pairs(grid, dom, 0.0, init.x, init.y, init.z, init.radius);
  if (pairs.size() > 0) {
    const std::uint32_t a = pairs.first[0], b = pairs.second[0];
    std::ostringstream why;
    why << pairs.size() << " pairs of initial particles overlap, e.g. particles " << a << " and " << b
        << "; initial particles must not touch";
    throw JobError("insertion", why.str());
  }
  // dt against the fastest impact: free fall from the top plus the initial speed.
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

}  // namespace frazil
