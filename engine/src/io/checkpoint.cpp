#include "frazil/io/checkpoint.hpp"

#include <algorithm>

#include "frazil/build_info.hpp"
#include "frazil/io/h5_file.hpp"

namespace frazil {

namespace {

void write_history(hid_t g, const std::vector<ContactHistory>& h) {
  std::vector<double> damping(h.size()), overlap(h.size()), spring(3 * h.size()), force(3 * h.size());
  for (std::size_t k = 0; k < h.size(); ++k) {
    damping[k] = h[k].damping_coeff;
    overlap[k] = h[k].overlap_prev;
    spring[3 * k] = h[k].spring.x;
    spring[3 * k + 1] = h[k].spring.y;
    spring[3 * k + 2] = h[k].spring.z;
    force[3 * k] = h[k].force_prev.x;
    force[3 * k + 1] = h[k].force_prev.y;
    force[3 * k + 2] = h[k].force_prev.z;
  }
  h5::write(g, "damping_coeff", damping);
  h5::write(g, "overlap_prev", overlap);
  h5::write(g, "spring", spring, {h.size(), 3});
  h5::write(g, "force_prev", force, {h.size(), 3});
}

std::vector<ContactHistory> read_history(hid_t g) {
  const std::vector<double> damping = h5::read_doubles(g, "damping_coeff");
  const std::vector<double> overlap = h5::read_doubles(g, "overlap_prev");
  const std::vector<double> spring = h5::read_doubles(g, "spring");
  const std::vector<double> force = h5::read_doubles(g, "force_prev");
  std::vector<ContactHistory> h(damping.size());
  for (std::size_t k = 0; k < h.size(); ++k) {
    h[k].damping_coeff = damping[k];
    h[k].overlap_prev = overlap[k];
    h[k].spring = {spring[3 * k], spring[3 * k + 1], spring[3 * k + 2]};
    h[k].force_prev = {force[3 * k], force[3 * k + 1], force[3 * k + 2]};
  }
  return h;
}

}  // namespace

void write_checkpoint(const std::string& path, const JobConfig& job, const Simulation& sim,
                      const Series& series, bool finished, const Provenance& provenance) {
  const std::string tmp = path + ".tmp";
  {
    h5::Handle f = h5::create_file(tmp);
    h5::set_attr(f, "format", std::string("frazil-checkpoint"));
    h5::set_attr(f, "format_version", std::int64_t{1});
    h5::set_attr(f, "engine_version", std::string(engine_version()));
    h5::set_attr(f, "job", job.document.dump());
    h5::set_attr(f, "step", static_cast<std::int64_t>(sim.step_index()));
    h5::set_attr(f, "rebuilds", static_cast<std::int64_t>(sim.rebuilds()));
    h5::set_attr(f, "initial_energy", sim.initial_energy());
    h5::set_attr(f, "initial_potential", sim.initial_potential());
    h5::set_attr(f, "finished", std::int64_t{finished ? 1 : 0});
    if (!provenance.segments.empty()) h5::set_attr(f, "provenance", provenance.dump());
    // The insertion RNG is consumed before step 0; its seed is in the job document.
    h5::set_attr(f, "rng", std::string("mt19937_64 seed ") + std::to_string(job.insertion.seed) + ", consumed at insertion");
    Simulation::Snapshot snap = sim.snapshot();
    {
      h5::Handle g = h5::create_group(f, "particles");
      auto arrays = snap.state.double_arrays();
      const auto& names = ParticleState::double_array_names();
      for (std::size_t k = 0; k < arrays.size(); ++k) h5::write(g, names[k], *arrays[k]);
      h5::write(g, "id", snap.state.id);
    }
    {
      h5::Handle g = h5::create_group(f, "pairs");
      h5::write(g, "first", snap.pairs.first);
      h5::write(g, "second", snap.pairs.second);
      write_history(g, snap.pairs.history);
    }
    {
      h5::Handle g = h5::create_group(f, "walls");
      h5::write(g, "particle", snap.walls.particle);
      h5::write(g, "wall", snap.walls.wall);
      write_history(g, snap.walls.history);
    }
    {
      h5::Handle g = h5::create_group(f, "series");
      for (std::size_t k = 0; k < series.names.size(); ++k) h5::write(g, series.names[k], series.columns[k]);
      std::string order;
      for (const auto& n : series.names) order += (order.empty() ? "" : ",") + n;
      h5::set_attr(g, "order", order);
    }
    // The impact statistics of the rows so far (result.h5's layout) and the counts of the
    // window still open, which the resumed run's next row continues.
    write_impacts(f, series);
    h5::Handle w = h5::create_group(f, "impact_window");
    for (int k = 0; k < kImpactKinds; ++k) {
      const ImpactCounts& c = snap.impacts;
      h5::Handle kg = h5::create_group(w, kImpactKindNames[k]);
      h5::write(kg, "speed", std::vector<std::uint64_t>(c.speed[k].begin(), c.speed[k].end()));
      h5::write(kg, "restitution", std::vector<std::uint64_t>(c.restitution[k].begin(), c.restitution[k].end()));
    }
  }
  h5::replace_atomically(tmp, path);
}

Checkpoint read_checkpoint(const std::string& path) {
  h5::Handle f = h5::open_file(path);
  if (h5::attr_string(f, "format") != "frazil-checkpoint") throw h5::Error(path + " is not a Frazil checkpoint");
  Checkpoint c;
  c.job_document = h5::attr_string(f, "job");
  c.finished = h5::attr_int(f, "finished") != 0;
  if (H5Aexists(f, "provenance") > 0) c.provenance = Provenance::parse(h5::attr_string(f, "provenance"));
  Simulation::Snapshot& snap = c.snapshot;
  snap.step = h5::attr_int(f, "step");
  snap.rebuilds = h5::attr_int(f, "rebuilds");
  snap.initial_energy = h5::attr_double(f, "initial_energy");
  snap.initial_potential = h5::attr_double(f, "initial_potential");
  {
    h5::Handle g = h5::open_group(f, "particles");
    auto arrays = snap.state.double_arrays();
    const auto& names = ParticleState::double_array_names();
    for (std::size_t k = 0; k < arrays.size(); ++k) *arrays[k] = h5::read_doubles(g, names[k]);
    snap.state.id = h5::read_u32(g, "id");
  }
  {
    h5::Handle g = h5::open_group(f, "pairs");
    snap.pairs.first = h5::read_u32(g, "first");
    snap.pairs.second = h5::read_u32(g, "second");
    snap.pairs.history = read_history(g);
  }
  {
    h5::Handle g = h5::open_group(f, "walls");
    snap.walls.particle = h5::read_u32(g, "particle");
    snap.walls.wall = h5::read_u8(g, "wall");
    snap.walls.history = read_history(g);
  }
  h5::Handle g = h5::open_group(f, "series");
  const std::string order = h5::attr_string(g, "order");
  std::size_t start = 0;
  while (start <= order.size() && !order.empty()) {
    const std::size_t comma = order.find(',', start);
    const std::string name = order.substr(start, comma == std::string::npos ? std::string::npos : comma - start);
    c.series.names.push_back(name);
    c.series.columns.push_back(h5::read_doubles(g, name));
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  read_impacts(f, c.series);
  if (h5::exists(f, "impact_window")) {
    h5::Handle w = h5::open_group(f, "impact_window");
    for (int k = 0; k < kImpactKinds; ++k) {
      const std::string kind = kImpactKindNames[k];
      const std::vector<std::uint64_t> speed = h5::read_u64(w, kind + "/speed");
      const std::vector<std::uint64_t> rest = h5::read_u64(w, kind + "/restitution");
      if (speed.size() != static_cast<std::size_t>(kImpactSpeedColumns) ||
          rest.size() != static_cast<std::size_t>(kImpactRestitutionBins))
        throw h5::Error(path + ": /impact_window/" + kind + " has the wrong number of columns");
      std::copy(speed.begin(), speed.end(), snap.impacts.speed[k].begin());
      std::copy(rest.begin(), rest.end(), snap.impacts.restitution[k].begin());
    }
  }
  return c;
}

}  // namespace frazil
