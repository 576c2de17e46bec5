#include "frazil/job.hpp"

#include <cmath>
#include <fstream>
#include <sstream>

namespace frazil {

namespace {

Material read_material(const nlohmann::json& j, Material base) {
  if (j.contains("density")) base.density = j["density"];
  if (j.contains("youngs_modulus")) base.youngs_modulus = j["youngs_modulus"];
  if (j.contains("poisson_ratio")) base.poisson_ratio = j["poisson_ratio"];
  if (j.contains("friction")) base.friction = j["friction"];
  if (j.contains("rolling_friction")) base.rolling_friction = j["rolling_friction"];
  return base;
}

nlohmann::json material_json(const Material& m) {
  return {{"density", m.density}, {"youngs_modulus", m.youngs_modulus}, {"poisson_ratio", m.poisson_ratio},
          {"friction", m.friction}, {"rolling_friction", m.rolling_friction}};
}

std::string fmt(double v) {
  std::ostringstream s;
  s.precision(3);
  s << v;
  return s.str();
}

}  // namespace

std::string InsertionSpec::source_field() const {
  if (kind == Kind::grid_cloud) return grid_given ? "insertion.grid" : "insertion.count";
  if (!packing.empty()) return "insertion.packing";
  if (!from_job.empty()) return "insertion.from_job";
  return "insertion.path";
}

std::int64_t JobConfig::total_steps() const {
  return static_cast<std::int64_t>(std::llround(duration / sim.dt));
}

RestitutionModel parse_restitution(const nlohmann::json& model, const std::string& where) {
  // Checked as the `restitution` of a document with nothing else: the schema's block
  // for it, then the model's own parser (which also refuses a foreign field by itself).
  validate_restitution_against_schema(model, where);
  return RestitutionModel::parse(with_schema_defaults({{"restitution", model}})["restitution"], where);
}

nlohmann::json restitution_profiles(const JobConfig& job) {
  return frazil::restitution_profiles(job.sim.particle_restitution, job.sim.wall_restitution,
                                      job.document["restitution"], job.document["wall"]["restitution"]);
}

JobConfig parse_job(const nlohmann::json& input) {
  if (!input.is_object()) throw JobError("(document)", "a job must be a JSON object");
  validate_against_schema(input);
  nlohmann::json doc = with_schema_defaults(input);
  JobConfig job;
  job.name = doc["name"];
  SimConfig& sim = job.sim;

  sim.particle_material = read_material(doc["material"], Material{});
  sim.particle_restitution = RestitutionModel::parse(doc["restitution"], "restitution");
  const nlohmann::json wall = input.value("wall", nlohmann::json::object());
  sim.wall_material = read_material(wall.value("material", nlohmann::json::object()), sim.particle_material);
  if (wall.contains("restitution")) {
    sim.wall_restitution = RestitutionModel::parse(with_schema_defaults({{"restitution", wall["restitution"]}})["restitution"], "wall.restitution");
    doc["wall"]["restitution"] = with_schema_defaults({{"restitution", wall["restitution"]}})["restitution"];
  } else {
    sim.wall_restitution = sim.particle_restitution;
    doc["wall"]["restitution"] = doc["restitution"];
  }
  doc["wall"]["material"] = material_json(sim.wall_material);

  const auto& contact = doc["contact"];
  const std::string damping = contact["damping"]["model"];
  if (damping == "generalised") {
    if (!contact["damping"].contains("b")) throw JobError("contact.damping.b", "required when contact.damping.model is 'generalised'");
    sim.damping_b = contact["damping"]["b"];
  } else {
    damping_exponent(damping, sim.damping_b);
    if (contact["damping"].contains("b")) throw JobError("contact.damping.b", "only allowed with model 'generalised' (model '" + damping + "' fixes b)");
  }
  sim.rule = contact["force_rule"] == "keep" ? ForceRule::keep : ForceRule::cut;
  sim.tangential = contact["tangential"]["model"] == "none" ? TangentialModel::none : TangentialModel::mindlin;
  sim.tangential_damping_ratio = contact["tangential"]["damping_ratio"];
  sim.rolling = contact["rolling"]["model"] == "constant_torque" ? RollingModel::constant_torque : RollingModel::none;
  sim.gravity = doc["gravity"];
  sim.skin = doc["neighbor"]["skin"];
  sim.dt = doc["time"]["dt"];
  job.duration = doc["time"]["duration"];
  job.max_dt_fraction = doc["time"]["max_dt_fraction"];
  // total_steps() rounds to an int64: refuse counts that cannot be one (1e300 / 1e-300).
  if (!(job.duration / sim.dt <= 1e15))
    throw JobError("time.duration", fmt(job.duration / sim.dt) + " steps is too many");

  InsertionSpec& ins = job.insertion;
  const auto& in = doc["insertion"];
  ins.kind = in["kind"] == "hdf5" ? InsertionSpec::Kind::hdf5 : InsertionSpec::Kind::grid_cloud;
  ins.radius = in["radius"];
  ins.radius_max = in.value("radius_max", ins.radius);
  if (ins.radius_max < ins.radius)
    throw JobError("insertion.radius_max", "must be at least insertion.radius (" + fmt(ins.radius) + " m)");
  ins.base_height = in["base_height"];
  ins.shift = in["shift"];
  ins.velocity = in["velocity"];
  ins.seed = in["seed"];
  if (in.contains("at") && !in.contains("from_job"))
    throw JobError("insertion.at", "a snapshot time of the job named by insertion.from_job; give from_job too");
  if (ins.kind == InsertionSpec::Kind::hdf5) {
    const int sources = int(in.contains("path")) + int(in.contains("packing")) + int(in.contains("from_job"));
    if (sources == 0)
      throw JobError("insertion.path", "required when insertion.kind is 'hdf5' (through the service: insertion.packing "
                                       "or insertion.from_job)");
    if (sources > 1) throw JobError("insertion", "give only one of insertion.path, insertion.packing, insertion.from_job");
    ins.path = in.value("path", std::string());
    ins.packing = in.value("packing", std::string());
    ins.from_job = in.value("from_job", std::string());
  } else {
    if (in.contains("grid")) {
      // Checked as doubles before any integer is formed: [2147483648, 1, 1] wrapped to a
      // negative int and passed (issue 15, finding 9).
      ins.grid_given = true;
      double product = 1;
      for (int k = 0; k < 3; ++k) {
        const double side = in["grid"][k].get<double>();
        if (!(side >= 1 && side <= double(kMaxParticles)))
          throw JobError("insertion.grid", "[" + std::to_string(k) + "] = " + fmt(side) + " is out of range: a grid side is 1 to " +
                                               std::to_string(kMaxParticles));
        product *= side;
      }
      if (product > double(kMaxParticles))
        throw JobError("insertion.grid", fmt(product) + " grid nodes are more than the " + std::to_string(kMaxParticles) +
                                             " particles a job may have; use a smaller grid");
      ins.nx = in["grid"][0].get<int>();
      ins.ny = in["grid"][1].get<int>();
      ins.nz = in["grid"][2].get<int>();
      ins.count = std::int64_t(ins.nx) * ins.ny * ins.nz;
    } else {
      // Default 8,000: the reduced seed case. Smallest nx = ny >= cbrt(count), filled by layers.
      ins.count = in.value("count", std::int64_t{8000});
      if (ins.count < 1 || ins.count > kMaxParticles)
        throw JobError("insertion.count", "must be 1 to " + std::to_string(kMaxParticles));
      ins.nx = ins.ny = static_cast<int>(std::ceil(std::cbrt(static_cast<double>(ins.count)) - 1e-9));
      ins.nz = static_cast<int>((ins.count + std::int64_t(ins.nx) * ins.ny - 1) / (std::int64_t(ins.nx) * ins.ny));
      doc["insertion"]["count"] = ins.count;
    }
    // Default spacing 2.4 R_max: a gap of 0.4 R between neighbours of the grid.
    ins.spacing = in.value("spacing", 2.4 * ins.radius_max);
    doc["insertion"]["spacing"] = ins.spacing;
    if (!(ins.spacing > 2 * ins.radius_max))
      throw JobError("insertion.spacing", fmt(ins.spacing) + " m must exceed 2 x radius_max = " + fmt(2 * ins.radius_max) + " m, or the grid spheres overlap");
  }

  Domain& dom = sim.domain;
  dom.sides = doc["domain"]["sides"] == "walls" ? Sides::walls : Sides::periodic;
  const bool grid = ins.kind == InsertionSpec::Kind::grid_cloud;
  if (!doc["domain"].contains("size_x") && !grid) throw JobError("domain.size_x", "required when insertion.kind is 'hdf5'");
  if (!doc["domain"].contains("size_y") && !grid) throw JobError("domain.size_y", "required when insertion.kind is 'hdf5'");
  dom.size_x = doc["domain"].value("size_x", grid ? ins.nx * ins.spacing : 1.0);
  dom.size_y = doc["domain"].value("size_y", grid ? ins.ny * ins.spacing : 1.0);
  doc["domain"]["size_x"] = dom.size_x;
  doc["domain"]["size_y"] = dom.size_y;
  const double min_side = 2 * (2 * ins.radius_max + sim.skin * ins.radius_max);
  for (const auto& [name, size] : {std::pair{"domain.size_x", dom.size_x}, std::pair{"domain.size_y", dom.size_y}}) {
    if (size < min_side)
      throw JobError(name, fmt(size) + " m is too small: a side must be at least " + fmt(min_side) + " m (two neighbour-search cells)");
  }
  if (grid) {
    if (ins.nx * ins.spacing > dom.size_x * (1 + 1e-12))
      throw JobError("domain.size_x", fmt(dom.size_x) + " m cannot hold " + std::to_string(ins.nx) + " grid nodes at spacing " + fmt(ins.spacing) + " m");
    if (ins.ny * ins.spacing > dom.size_y * (1 + 1e-12))
      throw JobError("domain.size_y", fmt(dom.size_y) + " m cannot hold " + std::to_string(ins.ny) + " grid nodes at spacing " + fmt(ins.spacing) + " m");
    if (ins.base_height < ins.radius_max)
      throw JobError("insertion.base_height", fmt(ins.base_height) + " m puts the lowest spheres into the ground; use at least radius_max = " + fmt(ins.radius_max) + " m");
  }

  job.output.diagnostics_every = doc["output"]["diagnostics_every"];
  job.output.snapshot_interval = doc["output"]["snapshot_interval"];
  job.output.checkpoint_interval = doc["output"]["checkpoint_interval"];
  job.document = doc;
  return job;
}

JobConfig parse_job_file(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw JobError("JOB", "cannot open '" + path + "'");
  nlohmann::json doc;
  try {
    doc = nlohmann::json::parse(in);
  } catch (const nlohmann::json::parse_error& e) {
    throw JobError("JOB", "'" + path + "' is not valid JSON: " + e.what());
  }
  return parse_job(doc);
}

double stable_dt_limit(const JobConfig& job, double r_min, double impact_speed, std::string* why) {
  const Material& m = job.sim.particle_material;
  const double g_mod = m.shear_modulus();
  // Rayleigh time pi R sqrt(rho/G) / (0.1631 nu + 0.8766).
  const double t_r = M_PI * r_min * std::sqrt(m.density / g_mod) / (0.1631 * m.poisson_ratio + 0.8766);
  // Hertz contact duration 2.87 (m*^2 / (R* E*^2 v))^{1/5}, for the pair and the wall.
  const double mass = m.density * 4.0 / 3.0 * M_PI * r_min * r_min * r_min;
  const double v = std::max(impact_speed, 1e-3);
  auto t_c = [&](double m_star, double r_star, double e_star) {
    return 2.87 * std::pow(m_star * m_star / (r_star * e_star * e_star * v), 0.2);
  };
  const double tc_pp = t_c(mass / 2, r_min / 2, mix(m, m).e_star);
  const double tc_pw = t_c(mass, r_min, mix(m, job.sim.wall_material).e_star);
  const double tc = std::min(tc_pp, tc_pw);
  const double limit = job.max_dt_fraction * std::min(t_r, tc);
  if (why) {
    *why = fmt(job.max_dt_fraction) + " x min(Rayleigh time " + fmt(t_r) + " s, Hertz contact time " + fmt(tc) +
           " s at " + fmt(v) + " m/s)";
  }
  return limit;
}

}  // namespace frazil
