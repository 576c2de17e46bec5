#pragma once
// How a job was run (issue 29): one segment per process that advanced it, the fresh run
// and each resume (after a stop, a lost worker, a continuation's parent), with the worker,
// host, instruction-set path and thread count that ran it. Carried from checkpoint to
// checkpoint, so the result of a job that ran on three workers names all three. None of it
// changes the bits: it is the record, kept beside the results (result.h5's attributes).
#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace frazil {

struct RunSegment {
  std::string kind;           // "run", "resume" or "continue"
  std::string worker_id;      // the worker's engine id; "" on the command line
  std::string host;           // gethostname
  std::string simd;           // the instruction-set path the hot loops ran on
  int threads = 0;            // OpenMP threads
  std::string started;        // UTC, ISO 8601
  std::int64_t first_step = 0, last_step = 0;
  double wall_seconds = 0;
};

struct Provenance {
  std::vector<RunSegment> segments;

  double wall_seconds() const;          // every segment's together
  std::string dump() const;             // JSON: {"segments": [{...}, ...]}
  static Provenance parse(const std::string& text);  // "" or unreadable: no segments
};

std::string host_name();
std::string utc_now();

}  // namespace frazil
