#include "frazil/job_input.hpp"

#include <algorithm>
#include <filesystem>
#include <system_error>

namespace fs = std::filesystem;

namespace frazil {

namespace {

bool inside(const fs::path& root, const fs::path& p) {
  const auto [r, q] = std::mismatch(root.begin(), root.end(), p.begin(), p.end());
  return r == root.end() && q != p.end();
}

}  // namespace

void resolve_job_input(JobConfig& job, const std::string& data_dir, const std::string& job_id) {
  InsertionSpec& ins = job.insertion;
  if (ins.kind != InsertionSpec::Kind::hdf5) return;
  std::error_code ec;
  const fs::path root = fs::weakly_canonical(fs::absolute(data_dir), ec);
  if (ec) throw JobError("--data", "cannot resolve the data dir '" + data_dir + "'");
  if (ins.path.empty()) {
    ins.path = (root / "jobs" / job_id / kJobInputFile).string();
    return;
  }
  // canonical resolves every link (a link inside the data dir may point out of it) and
  // reads no file; is_regular_file is a stat, so a FIFO or device is never opened.
  const fs::path real = fs::weakly_canonical(fs::absolute(ins.path), ec);
  if (ec || !inside(root, real) || !fs::is_regular_file(real, ec))
    throw JobError("insertion.path", "a worker reads input files only inside its data dir; submit jobs through the "
                                     "service with insertion.packing or insertion.from_job");
  ins.path = real.string();
}

}  // namespace frazil
