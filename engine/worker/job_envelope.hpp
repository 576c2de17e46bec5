#pragma once
// The job envelope (proto/keys.md): {"schema_version": 1, "job_id": "...", "job": {...}},
// the one JSON document by which a job reaches a worker, pulled or pushed.
#include <stdexcept>
#include <string>
#include <string_view>

#include <nlohmann/json.hpp>

#include "input_fetch.hpp"

namespace frazil::worker {

struct JobEnvelope {
  std::string job_id;
  nlohmann::json job;  // a proto/job.schema.json document, not yet validated
  // The assignment (proto/keys.md): `token` goes into every status, statistic and frame
  // of the job; a Cancel counts only with `control_token`. Empty when the sender gave none.
  std::string token;
  std::string control_token;
  // How the job's files travel (proto/keys.md, "Files over the fabric"): "shared" (the
  // worker's data dir is the service's DATA; also when the field is absent) or "fabric"
  // (the worker fetches `files` first and offers what it writes).
  bool over_fabric = false;
  std::vector<InputFile> files;
};

// An envelope that cannot be used. job_id is set when it could be read, so the failure can
// be reported on that job's status key; otherwise the error can only be logged.
class EnvelopeError : public std::runtime_error {
 public:
  EnvelopeError(std::string job_id, const std::string& what) : std::runtime_error(what), job_id(std::move(job_id)) {}
  std::string job_id;
};

JobEnvelope parse_envelope(std::string_view bytes);

}  // namespace frazil::worker
