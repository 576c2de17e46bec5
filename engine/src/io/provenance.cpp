#include "frazil/io/provenance.hpp"

#include <unistd.h>

#include <ctime>

namespace frazil {

double Provenance::wall_seconds() const {
  double s = 0;
  for (const RunSegment& g : segments) s += g.wall_seconds;
  return s;
}

std::string Provenance::dump() const {
  nlohmann::json list = nlohmann::json::array();
  for (const RunSegment& g : segments)
    list.push_back({{"kind", g.kind}, {"worker_id", g.worker_id}, {"host", g.host}, {"simd", g.simd},
                    {"threads", g.threads}, {"started", g.started}, {"first_step", g.first_step},
                    {"last_step", g.last_step}, {"wall_seconds", g.wall_seconds}});
  return nlohmann::json{{"segments", list}}.dump();
}

Provenance Provenance::parse(const std::string& text) {
  Provenance p;
  if (text.empty()) return p;
  // A record, not an input: a checkpoint of an older engine has none, and an unreadable
  // one must not stop a resume.
  const nlohmann::json doc = nlohmann::json::parse(text, nullptr, false);
  if (!doc.is_object() || !doc.contains("segments") || !doc["segments"].is_array()) return p;
  for (const nlohmann::json& g : doc["segments"]) {
    if (!g.is_object()) continue;
    RunSegment s;
    s.kind = g.value("kind", "");
    s.worker_id = g.value("worker_id", "");
    s.host = g.value("host", "");
    s.simd = g.value("simd", "");
    s.threads = g.value("threads", 0);
    s.started = g.value("started", "");
    s.first_step = g.value("first_step", std::int64_t{0});
    s.last_step = g.value("last_step", std::int64_t{0});
    s.wall_seconds = g.value("wall_seconds", 0.0);
    p.segments.push_back(std::move(s));
  }
  return p;
}

std::string host_name() {
  char buf[256] = {0};
  if (gethostname(buf, sizeof buf - 1) != 0) return "unknown";
  return buf;
}

std::string utc_now() {
  const std::time_t now = std::time(nullptr);
  char stamp[32];
  std::strftime(stamp, sizeof stamp, "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&now));
  return stamp;
}

}  // namespace frazil
