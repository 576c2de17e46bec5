#include "job_envelope.hpp"

#include <frazil/keys.hpp>

namespace frazil::worker {

JobEnvelope parse_envelope(std::string_view bytes) {
  nlohmann::json doc;
  try {
    doc = nlohmann::json::parse(bytes);
  } catch (const nlohmann::json::parse_error& e) {
    throw EnvelopeError("", std::string("job envelope is not JSON: ") + e.what());
  }
  if (!doc.is_object()) throw EnvelopeError("", "job envelope: expected a JSON object");
  std::string id;
  if (auto it = doc.find("job_id"); it != doc.end() && it->is_string()) id = it->get<std::string>();
  if (id.empty()) throw EnvelopeError("", "job envelope: 'job_id' (a non-empty string) is required");
  if (!frazil::keys::valid_id(id))
    throw EnvelopeError("", "job envelope: job_id '" + id +
                                "' is not a valid id (letters, digits, '_', '.', '-'; at most 128; see proto/keys.md)");
  auto version = doc.find("schema_version");
  if (version == doc.end() || !version->is_number_integer() || version->get<int>() != 1)
    throw EnvelopeError(id, "job envelope: schema_version must be 1 (this engine speaks v1)");
  auto job = doc.find("job");
  if (job == doc.end() || !job->is_object()) throw EnvelopeError(id, "job envelope: 'job' (a JSON object) is required");
  for (const auto& [key, value] : doc.items()) {
    (void)value;
    if (key != "schema_version" && key != "job_id" && key != "job" && key != "attempt" && key != "token" &&
        key != "control_token")
      throw EnvelopeError(id, "job envelope: unknown field '" + key + "'");
  }
  JobEnvelope env{id, *job, "", ""};
  for (const char* name : {"token", "control_token"}) {
    auto it = doc.find(name);
    if (it == doc.end()) continue;
    if (!it->is_string() || it->get<std::string>().size() > 128)
      throw EnvelopeError(id, std::string("job envelope: '") + name + "' must be a string of at most 128 bytes");
    (std::string(name) == "token" ? env.token : env.control_token) = it->get<std::string>();
  }
  return env;
}

}  // namespace frazil::worker
