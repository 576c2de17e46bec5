#pragma once
// A job's input files over the fabric (proto/keys.md, "Files over the fabric"): a worker
// without the service's DATA fetches what the envelope lists (input.h5, and the checkpoint
// and snapshots a resumed job continues from) from the service's queryable
// frazil/v1/jobs/{job}/inputs, chunk by chunk, each chunk and the whole file checked
// against their SHA-256.
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include <frazil/zenoh.hpp>

namespace frazil::worker {

struct InputFile {
  std::string name;  // relative to the job folder, one of transferable_name()
  std::uint64_t size = 0;
  std::string sha256;  // hex
};

// The names a file may have on the fabric: job.json, input.h5, checkpoint.h5, result.h5,
// result.xdmf, snapshots/step_NNNNNNNNNNNN.h5 (nothing else; never a path out of the folder).
bool transferable_name(std::string_view name);

// Fetches every file into dir (written beside as NAME.part, checked, renamed into place).
// Throws std::runtime_error naming the file when the service does not deliver it.
void fetch_inputs(const zenoh::Session& session, const std::string& job_id, const std::string& engine_id,
                  const std::string& token, const std::vector<InputFile>& files, const std::string& dir);

}  // namespace frazil::worker
