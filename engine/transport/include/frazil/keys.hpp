// Key expressions of the Frazil v1 wire contract; the grammar is proto/keys.md.
// The Python twin is proto/python/frazil_proto/keys.py; keep both in step with keys.md.
#pragma once

#include <stdexcept>
#include <string>
#include <string_view>

namespace frazil::keys {

// What the sender of each put key uses: the "QoS" column of proto/keys.md (a test reads
// these lines back against it; frazil_proto.keys.PUT_QOS is the Python twin). Zenoh's
// own default for a put drops the message when the link's queue stays full for a
// millisecond, so every key but the frame stream blocks instead.
struct Qos {
  bool congestion_block = true;  // false: drop under congestion (the frame stream)
  int priority = 0;              // 1 (real time) .. 7 (background); 0 = default (5)
  bool express = false;          // true: no batching
};
inline constexpr Qos kFramesQos{false, 5, false};        // frazil/v1/jobs/{job}/frames
inline constexpr Qos kStatsQos{true, 5, false};          // frazil/v1/jobs/{job}/stats
inline constexpr Qos kStatusQos{true, 4, true};          // frazil/v1/jobs/{job}/status
inline constexpr Qos kControlQos{true, 2, true};         // frazil/v1/jobs/{job}/control
inline constexpr Qos kFilesQos{true, 5, false};          // frazil/v1/jobs/{job}/files
inline constexpr Qos kAnnouncementQos{true, 5, false};   // frazil/v1/engines/{engine}
inline constexpr Qos kEngineJobsQos{true, 4, true};      // frazil/v1/engines/{engine}/jobs

inline constexpr std::string_view kPrefix = "frazil/v1";
inline constexpr std::string_view kWorkRequest = "frazil/v1/work/request";
inline constexpr std::string_view kEnginesWildcard = "frazil/v1/engines/*";

// An id is one Zenoh chunk without wildcards or verbatim markers, because it is pasted
// into key expressions: [A-Za-z0-9][A-Za-z0-9_.-]{0,127}.
inline bool valid_id(std::string_view id) {
  if (id.empty() || id.size() > 128) return false;
  auto alnum = [](char c) { return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9'); };
  if (!alnum(id.front())) return false;
  for (char c : id) {
    if (!alnum(c) && c != '_' && c != '.' && c != '-') return false;
  }
  return true;
}

inline std::string checked(std::string_view id) {
  if (!valid_id(id)) throw std::invalid_argument("invalid frazil id '" + std::string(id) + "'");
  return std::string(id);
}

inline std::string job(std::string_view job_id, std::string_view topic) {
  return std::string(kPrefix) + "/jobs/" + checked(job_id) + "/" + std::string(topic);
}

inline std::string job_frames(std::string_view id) { return job(id, "frames"); }
inline std::string job_stats(std::string_view id) { return job(id, "stats"); }
inline std::string job_status(std::string_view id) { return job(id, "status"); }
inline std::string job_control(std::string_view id) { return job(id, "control"); }
inline std::string job_latest_frame(std::string_view id) { return job(id, "latest_frame"); }
inline std::string job_files(std::string_view id) { return job(id, "files"); }
inline std::string job_inputs(std::string_view id) { return job(id, "inputs"); }

inline std::string engine(std::string_view engine_id) {
  return std::string(kPrefix) + "/engines/" + checked(engine_id);
}
inline std::string engine_jobs(std::string_view engine_id) { return engine(engine_id) + "/jobs"; }
inline std::string engine_files(std::string_view engine_id) { return engine(engine_id) + "/files"; }

// The selector a worker queries to ask the service for a job.
inline std::string work_request_selector(std::string_view engine_id) {
  return std::string(kWorkRequest) + "?engine_id=" + checked(engine_id);
}

// With the engine's secret (random per process, hex): a later request under the same
// engine id must repeat it before the service re-queues that engine's running job.
// With the content of DIR/data-id, when the worker's data dir has one: the service then
// sees that the worker shares its DATA and sends no files (proto/keys.md).
inline std::string work_request_selector(std::string_view engine_id, std::string_view secret,
                                         std::string_view data_id = {}) {
  std::string s = work_request_selector(engine_id);
  if (!secret.empty()) s += ";secret=" + checked(secret);
  if (!data_id.empty()) s += ";data_id=" + checked(data_id);
  return s;
}

}  // namespace frazil::keys
