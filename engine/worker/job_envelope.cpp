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
        key != "control_token" && key != "transfer" && key != "files")
      throw EnvelopeError(id, "job envelope: unknown field '" + key + "'");
  }
  JobEnvelope env;
  env.job_id = id;
  env.job = *job;
  for (const char* name : {"token", "control_token"}) {
    auto it = doc.find(name);
    if (it == doc.end()) continue;
    if (!it->is_string() || it->get<std::string>().size() > 128)
      throw EnvelopeError(id, std::string("job envelope: '") + name + "' must be a string of at most 128 bytes");
    (std::string(name) == "token" ? env.token : env.control_token) = it->get<std::string>();
  }
  if (auto it = doc.find("transfer"); it != doc.end()) {
    if (!it->is_string() || (*it != "shared" && *it != "fabric"))
      throw EnvelopeError(id, "job envelope: 'transfer' must be \"shared\" or \"fabric\"");
    env.over_fabric = *it == "fabric";
  }
  if (auto it = doc.find("files"); it != doc.end()) {
    if (!it->is_array() || it->size() > 100000) throw EnvelopeError(id, "job envelope: 'files' must be an array");
    for (const auto& f : *it) {
      if (!f.is_object() || !f.contains("name") || !f["name"].is_string() || !f.contains("size") ||
          !f["size"].is_number_unsigned() || !f.contains("sha256") || !f["sha256"].is_string() ||
          f["sha256"].get<std::string>().size() != 64)
        throw EnvelopeError(id, "job envelope: each of 'files' is {\"name\", \"size\", \"sha256\"}");
      InputFile in{f["name"].get<std::string>(), f["size"].get<std::uint64_t>(), f["sha256"].get<std::string>()};
      if (!transferable_name(in.name))
        throw EnvelopeError(id, "job envelope: files: '" + in.name + "' is not a file name of a job");
      env.files.push_back(std::move(in));
    }
    if (!env.files.empty() && !env.over_fabric)
      throw EnvelopeError(id, "job envelope: 'files' come only with \"transfer\": \"fabric\"");
  }
  return env;
}

}  // namespace frazil::worker
