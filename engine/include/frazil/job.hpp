#pragma once
// The job document (proto/job.schema.json): validation, defaults, and the physical set-up
// it describes. Every rejection is a JobError naming the field and saying why.
#include <cstdint>
#include <stdexcept>
#include <string>

#include <nlohmann/json.hpp>

#include "frazil/sim_config.hpp"

namespace frazil {

class JobError : public std::runtime_error {
 public:
  JobError(std::string field, const std::string& why)
      : std::runtime_error(field + ": " + why), field_(std::move(field)), why_(why) {}
  const std::string& field() const { return field_; }
  const std::string& why() const { return why_; }

 private:
  std::string field_, why_;
};

// The most particles a job may have: the schema's limit for insertion.count, far below
// what the 32-bit particle and contact indices of the lists hold (~8 contacts each).
constexpr std::int64_t kMaxParticles = 100'000'000;

struct InsertionSpec {
  enum class Kind { grid_cloud, hdf5 } kind = Kind::grid_cloud;
  std::int64_t count = 8000;
  int nx = 20, ny = 20, nz = 20;
  double radius = 0.015, radius_max = 0.015, spacing = 0.036;
  double base_height = 0.14, shift = 0.1, velocity = 0.05;
  std::uint64_t seed = 1;
  bool grid_given = false;  // insertion.grid (else insertion.count) sets the cloud
  // hdf5: exactly one source. `path` is a local file (the engine CLI); `packing` (an
  // upload) and `from_job` (a job's final state) are resolved by the service, which puts
  // the file at DATA/jobs/{id}/input.h5 for the worker (proto/keys.md, job files).
  std::string path, packing, from_job;
  // The field that names where the particles come from, for error messages.
  std::string source_field() const;
};

struct OutputSpec {
  int diagnostics_every = 200;
  double snapshot_interval = 0.05, checkpoint_interval = 0.1;
};

struct JobConfig {
  nlohmann::json document;  // the job with every default filled in, as recorded in results
  std::string name;
  SimConfig sim;
  InsertionSpec insertion;
  OutputSpec output;
  double duration = 0.5;
  double max_dt_fraction = 0.2;
  std::int64_t total_steps() const;
};

// Schema validation (the same schema the service validates with), defaults from the
// schema, then the checks a schema cannot express. Throws JobError.
JobConfig parse_job(const nlohmann::json& document);
JobConfig parse_job_file(const std::string& path);

// Validates a document against proto/job.schema.json only; throws JobError.
void validate_against_schema(const nlohmann::json& document);
// Validates one restitution object against the schema's restitution block; errors name
// fields under `where`; throws JobError.
void validate_restitution_against_schema(const nlohmann::json& model, const std::string& where);
// Fills every "default" of the schema into the document (objects created as needed).
nlohmann::json with_schema_defaults(const nlohmann::json& document);
// One `restitution` object (as in a job, e.g. `impact --restitution`): checked against the
// schema's restitution block, defaults filled in, parsed. Errors name fields under `where`.
RestitutionModel parse_restitution(const nlohmann::json& model, const std::string& where = "restitution");

// The job's restitution profiles and labels ({"pair": ..., "wall": ...}, restitution.hpp),
// as the validator reports them and run writes them to restitution.json (issue 30).
nlohmann::json restitution_profiles(const JobConfig& job);

// The largest dt accepted: max_dt_fraction x min(Rayleigh time, Hertz contact time at
// the fastest expected impact speed) (physics.md section 5). `why` describes the limit.
double stable_dt_limit(const JobConfig& job, double r_min, double impact_speed, std::string* why);

}  // namespace frazil
