#include "frazil/contact_carry.hpp"

#include "frazil/io/checkpoint.hpp"
#include "frazil/io/h5_file.hpp"

namespace frazil {

namespace {

bool same(const nlohmann::json& a, const nlohmann::json& b, const char* section) {
  const auto ia = a.find(section), ib = b.find(section);
  if (ia == a.end() || ib == b.end()) return ia == a.end() && ib == b.end();
  return *ia == *ib;
}

}  // namespace

CarryRule carry_rule(const nlohmann::json& parent, const nlohmann::json& child) {
  CarryRule r;
  const bool common = same(parent, child, "material") && same(parent, child, "contact");
  r.pairs = common && same(parent, child, "restitution");
  r.walls = common && same(parent, child, "wall");
  return r;
}

bool is_checkpoint_file(hid_t file) {
  if (H5Aexists(file, "format") <= 0) return false;
  try {
    return h5::attr_string(file, "format") == "frazil-checkpoint";
  } catch (const h5::Error&) {
    return false;
  }
}

ParticleInit particles_from_checkpoint(const std::string& path, const JobConfig& job, const std::string& field) {
  Checkpoint c = read_checkpoint(path);
  nlohmann::json parent;
  try {
    parent = nlohmann::json::parse(c.job_document);
  } catch (const nlohmann::json::exception&) {
    throw JobError(field, "the checkpoint '" + path + "' holds no readable job document");
  }
  const ParticleState& s = c.snapshot.state;
  const std::size_t n = s.size();
  if (s.id.size() != n) throw JobError(field, "the checkpoint's particle ids do not match its particles");
  std::vector<char> seen(n, 0);
  for (const std::uint32_t id : s.id) {
    if (id >= n || seen[id]) throw JobError(field, "the checkpoint's particle ids are not 0..N-1, each once");
    seen[id] = 1;
  }
  ParticleInit p;
  for (auto* a : {&p.x, &p.y, &p.z, &p.vx, &p.vy, &p.vz, &p.wx, &p.wy, &p.wz, &p.radius}) a->resize(n);
  for (std::size_t k = 0; k < n; ++k) {
    const std::uint32_t i = s.id[k];
    p.x[i] = s.x[k]; p.y[i] = s.y[k]; p.z[i] = s.z[k];
    p.vx[i] = s.vx[k]; p.vy[i] = s.vy[k]; p.vz[i] = s.vz[k];
    p.wx[i] = s.wx[k]; p.wy[i] = s.wy[k]; p.wz[i] = s.wz[k];
    p.radius[i] = s.radius[k];
  }
  const CarryRule rule = carry_rule(parent, job.document);
  if (!rule.pairs && !rule.walls) return p;
  auto carried = std::make_shared<CarriedContacts>();
  // Only contacts in touch have a history worth carrying (transfer_history skips the rest).
  if (rule.pairs) {
    const PairList& from = c.snapshot.pairs;
    for (std::size_t q = 0; q < from.size(); ++q) {
      if (!(from.history[q].overlap_prev > 0)) continue;
      if (from.first[q] >= n || from.second[q] >= n) throw JobError(field, "the checkpoint lists a pair of no particle");
      carried->pairs.first.push_back(s.id[from.first[q]]);
      carried->pairs.second.push_back(s.id[from.second[q]]);
      carried->pairs.history.push_back(from.history[q]);
    }
  }
  if (rule.walls) {
    const WallList& from = c.snapshot.walls;
    for (std::size_t q = 0; q < from.size(); ++q) {
      if (!(from.history[q].overlap_prev > 0)) continue;
      if (from.particle[q] >= n || from.wall[q] > std::uint8_t(Wall::y_high))
        throw JobError(field, "the checkpoint lists a wall contact of no particle or wall");
      carried->walls.particle.push_back(s.id[from.particle[q]]);
      carried->walls.wall.push_back(from.wall[q]);
      carried->walls.history.push_back(from.history[q]);
    }
  }
  p.contacts = std::move(carried);
  return p;
}

}  // namespace frazil
