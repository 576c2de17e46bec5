#pragma once
// Where a worker reads a job's initial particles (insertion.kind hdf5): never a file
// outside its own data dir (issue 15, finding 4). The service puts an uploaded packing or
// a job's final state at DATA/jobs/{job_id}/input.h5 (proto/keys.md, "Job files").
#include <string>

#include "frazil/job.hpp"

namespace frazil {

inline constexpr const char* kJobInputFile = "input.h5";

// Sets job.insertion.path for a run in DATA/jobs/{job_id}/: input.h5 there for
// insertion.packing and insertion.from_job; insertion.path only if it is a regular file
// inside data_dir once every symbolic link is resolved. Throws JobError otherwise, with one
// message whatever the path is (nothing about the file is told).
void resolve_job_input(JobConfig& job, const std::string& data_dir, const std::string& job_id);

}  // namespace frazil
