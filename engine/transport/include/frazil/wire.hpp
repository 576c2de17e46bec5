// Canonical C++ encoders and checked decoders of the Frazil v1 wire messages
// (proto/v1/*.fbs). Header-only; link frazil::proto for the generated headers.
//
// Why not the generated CreateX() helpers: they add fields largest-first, while the
// Python builder has no such helper. To get byte-identical buffers from C++ and Python
// (checked against proto/examples/wire by both test suites) every encoder here follows
// the canonical build order of proto/README.md:
//   1. create the strings and vectors a table refers to, in field order (ascending id);
//      a vector of tables: per element its strings then the element table, then the
//      vector of their offsets;
//   2. start the table and add every present field in field order (the builder itself
//      skips scalars equal to their default; force_defaults stays off);
//   3. finish with the message's file identifier, not size-prefixed.
// Strings are always written (possibly empty), except engine_id and token of frames,
// statistics, status and control (added in v1 later): those only when non-empty, so a
// message without them keeps its earlier bytes; likewise Statistics.impacts (a table:
// its four vectors in field order, then the table, after every other child). ids/positions/velocities and the stats
// list always (possibly empty); radii and angular_velocities only when present.
#pragma once

#include <cstdint>
#include <optional>
#include <span>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include <frazil/proto/v1/control_generated.h>
#include <frazil/proto/v1/engine_generated.h>
#include <frazil/proto/v1/frame_generated.h>
#include <frazil/proto/v1/stats_generated.h>
#include <frazil/proto/v1/status_generated.h>

namespace frazil::wire {

namespace v1 = ::frazil::v1;

inline constexpr std::uint16_t kSchemaVersion = 1;

// A buffer that is not a valid v1 message of the expected type.
class WireError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

using Bytes = std::span<const std::uint8_t>;

// ---------------------------------------------------------------------------- inputs

struct FrameData {
  std::string_view job_id;
  std::uint64_t step = 0;
  double time = 0.0;
  std::span<const std::uint32_t> ids;                         // N
  std::optional<std::span<const float>> radii;                // N; first frame / on request
  std::span<const float> positions;                           // 3N
  std::span<const float> velocities;                          // 3N
  std::optional<std::span<const float>> angular_velocities;   // 3N; optional
  std::string_view engine_id;                                 // sender and assignment token
  std::string_view token;
};

struct Stat {
  std::string_view name;
  double value = 0.0;
};

// Impact statistics of one window (proto/impacts.json): 52 speed and 20 restitution
// counts per kind.
struct ImpactData {
  std::span<const std::uint64_t> pair_speed, pair_restitution, wall_speed, wall_restitution;
};

struct StatsData {
  std::string_view job_id;
  std::uint64_t step = 0;
  double time = 0.0;
  std::span<const Stat> values;
  std::string_view engine_id;
  std::string_view token;
  std::optional<ImpactData> impacts;  // written only when present (added in v1 later)
  // HMAC-SHA256 of the fields (proto/keys.md, "Message MACs"; issue 27, finding 10);
  // written only when non-empty.
  std::span<const std::uint8_t> mac;
};

struct StatusData {
  std::string_view job_id;
  v1::JobState state = v1::JobState::Queued;
  double progress = 0.0;
  double eta_s = -1.0;  // -1 = unknown
  std::string_view message;
  std::string_view engine_id;
  std::string_view token;
  std::span<const std::uint8_t> mac;  // as StatsData::mac
};

struct AnnouncementData {
  std::string_view engine_id;
  std::string_view version;
  std::uint32_t threads = 0;
  std::string_view host;
  std::string_view commit;
};

struct ControlData {
  std::string_view job_id;
  v1::ControlCommand command = v1::ControlCommand::None;
  std::string_view reason;
  std::string_view token;  // the job's control token (a Cancel needs it)
};

namespace detail {

inline flatbuffers::Offset<flatbuffers::String> str(flatbuffers::FlatBufferBuilder& b, std::string_view s) {
  return b.CreateString(s.data(), s.size());
}

// engine_id and token: written only when non-empty (a null offset is not added).
inline flatbuffers::Offset<flatbuffers::String> opt_str(flatbuffers::FlatBufferBuilder& b, std::string_view s) {
  return s.empty() ? flatbuffers::Offset<flatbuffers::String>() : str(b, s);
}

template <class T>
flatbuffers::Offset<flatbuffers::Vector<T>> vec(flatbuffers::FlatBufferBuilder& b, std::span<const T> v) {
  return b.CreateVector(v.data(), v.size());
}

inline void check_len(std::size_t got, std::size_t want, const char* what) {
  if (got != want) {
    throw WireError(std::string(what) + ": " + std::to_string(got) + " values, want " + std::to_string(want));
  }
}

template <class T>
const T* verified(Bytes buf, const char* ident, const char* what) {
  if (buf.size() < 8 || !flatbuffers::BufferHasIdentifier(buf.data(), ident)) {
    throw WireError(std::string("not a ") + what + " buffer (want file identifier " + ident + ")");
  }
  flatbuffers::Verifier v(buf.data(), buf.size());
  if (!v.VerifyBuffer<T>(ident)) throw WireError(std::string(what) + ": buffer fails verification");
  const T* t = flatbuffers::GetRoot<T>(buf.data());
  if (t->schema_version() != kSchemaVersion) {
    throw WireError(std::string(what) + ": schema_version " + std::to_string(t->schema_version()) +
                    ", this reader speaks " + std::to_string(kSchemaVersion));
  }
  return t;
}

inline std::size_t size_of(const flatbuffers::Vector<float>* v) { return v ? v->size() : 0; }

}  // namespace detail

// ---------------------------------------------------------------------------- encoders
// Each clears the builder, then leaves the finished message in it:
// std::span(b.GetBufferPointer(), b.GetSize()). Reuse one builder per stream so frames
// do not reallocate.

inline void encode_frame(flatbuffers::FlatBufferBuilder& b, const FrameData& f) {
  const std::size_t n = f.ids.size();
  detail::check_len(f.positions.size(), 3 * n, "positions");
  detail::check_len(f.velocities.size(), 3 * n, "velocities");
  if (f.radii) detail::check_len(f.radii->size(), n, "radii");
  if (f.angular_velocities) detail::check_len(f.angular_velocities->size(), 3 * n, "angular_velocities");
  b.Clear();
  auto job = detail::str(b, f.job_id);
  auto ids = detail::vec(b, f.ids);
  flatbuffers::Offset<flatbuffers::Vector<float>> radii;
  if (f.radii) radii = detail::vec(b, *f.radii);
  auto pos = detail::vec(b, f.positions);
  auto vel = detail::vec(b, f.velocities);
  flatbuffers::Offset<flatbuffers::Vector<float>> ang;
  if (f.angular_velocities) ang = detail::vec(b, *f.angular_velocities);
  auto eid = detail::opt_str(b, f.engine_id);
  auto tok = detail::opt_str(b, f.token);
  v1::ParticleFrameBuilder t(b);
  t.add_schema_version(kSchemaVersion);
  t.add_job_id(job);
  t.add_step(f.step);
  t.add_time(f.time);
  t.add_ids(ids);
  if (f.radii) t.add_radii(radii);
  t.add_positions(pos);
  t.add_velocities(vel);
  if (f.angular_velocities) t.add_angular_velocities(ang);
  if (!eid.IsNull()) t.add_engine_id(eid);
  if (!tok.IsNull()) t.add_token(tok);
  v1::FinishParticleFrameBuffer(b, t.Finish());
}

inline void encode_stats(flatbuffers::FlatBufferBuilder& b, const StatsData& s) {
  b.Clear();
  auto job = detail::str(b, s.job_id);
  std::vector<flatbuffers::Offset<v1::NamedValue>> items;
  items.reserve(s.values.size());
  for (const Stat& st : s.values) {
    auto name = detail::str(b, st.name);
    v1::NamedValueBuilder nv(b);
    nv.add_name(name);
    nv.add_value(st.value);
    items.push_back(nv.Finish());
  }
  auto values = b.CreateVector(items);
  auto eid = detail::opt_str(b, s.engine_id);
  auto tok = detail::opt_str(b, s.token);
  // The nested table last (its field is the last): its vectors in field order, then it.
  flatbuffers::Offset<v1::ImpactCounts> imp;
  if (s.impacts) {
    auto ps = detail::vec(b, s.impacts->pair_speed);
    auto pr = detail::vec(b, s.impacts->pair_restitution);
    auto ws = detail::vec(b, s.impacts->wall_speed);
    auto wr = detail::vec(b, s.impacts->wall_restitution);
    v1::ImpactCountsBuilder ib(b);
    ib.add_pair_speed(ps);
    ib.add_pair_restitution(pr);
    ib.add_wall_speed(ws);
    ib.add_wall_restitution(wr);
    imp = ib.Finish();
  }
  flatbuffers::Offset<flatbuffers::Vector<std::uint8_t>> mac;
  if (!s.mac.empty()) mac = b.CreateVector(s.mac.data(), s.mac.size());
  v1::StatisticsBuilder t(b);
  t.add_schema_version(kSchemaVersion);
  t.add_job_id(job);
  t.add_step(s.step);
  t.add_time(s.time);
  t.add_values(values);
  if (!eid.IsNull()) t.add_engine_id(eid);
  if (!tok.IsNull()) t.add_token(tok);
  if (s.impacts) t.add_impacts(imp);
  if (!s.mac.empty()) t.add_mac(mac);
  v1::FinishStatisticsBuffer(b, t.Finish());
}

inline void encode_status(flatbuffers::FlatBufferBuilder& b, const StatusData& s) {
  b.Clear();
  auto job = detail::str(b, s.job_id);
  auto msg = detail::str(b, s.message);
  auto eid = detail::opt_str(b, s.engine_id);
  auto tok = detail::opt_str(b, s.token);
  flatbuffers::Offset<flatbuffers::Vector<std::uint8_t>> mac;
  if (!s.mac.empty()) mac = b.CreateVector(s.mac.data(), s.mac.size());
  v1::JobStatusBuilder t(b);
  t.add_schema_version(kSchemaVersion);
  t.add_job_id(job);
  t.add_state(s.state);
  t.add_progress(s.progress);
  t.add_eta_s(s.eta_s);
  t.add_message(msg);
  if (!eid.IsNull()) t.add_engine_id(eid);
  if (!tok.IsNull()) t.add_token(tok);
  if (!s.mac.empty()) t.add_mac(mac);
  v1::FinishJobStatusBuffer(b, t.Finish());
}

inline void encode_announcement(flatbuffers::FlatBufferBuilder& b, const AnnouncementData& a) {
  b.Clear();
  auto eid = detail::str(b, a.engine_id);
  auto ver = detail::str(b, a.version);
  auto host = detail::str(b, a.host);
  auto commit = a.commit.empty() ? flatbuffers::Offset<flatbuffers::String>() : detail::str(b, a.commit);
  v1::EngineAnnouncementBuilder t(b);
  t.add_schema_version(kSchemaVersion);
  t.add_engine_id(eid);
  t.add_version(ver);
  t.add_threads(a.threads);
  t.add_host(host);
  if (!commit.IsNull()) t.add_commit(commit);
  v1::FinishEngineAnnouncementBuffer(b, t.Finish());
}

inline void encode_control(flatbuffers::FlatBufferBuilder& b, const ControlData& c) {
  b.Clear();
  auto job = detail::str(b, c.job_id);
  auto reason = detail::str(b, c.reason);
  auto tok = detail::opt_str(b, c.token);
  v1::JobControlBuilder t(b);
  t.add_schema_version(kSchemaVersion);
  t.add_job_id(job);
  t.add_command(c.command);
  t.add_reason(reason);
  if (!tok.IsNull()) t.add_token(tok);
  v1::FinishJobControlBuffer(b, t.Finish());
}

inline Bytes bytes_of(const flatbuffers::FlatBufferBuilder& b) { return {b.GetBufferPointer(), b.GetSize()}; }

// ---------------------------------------------------------------------------- decoders
// Verify the buffer (identifier, bounds, schema_version, 3N lengths) and return the
// FlatBuffers table, which reads in place: it is valid as long as buf is.

inline std::string_view identifier(Bytes buf) {
  if (buf.size() < 8) return {};
  return {reinterpret_cast<const char*>(buf.data()) + 4, 4};
}

inline const v1::ParticleFrame& decode_frame(Bytes buf) {
  const auto* f = detail::verified<v1::ParticleFrame>(buf, v1::ParticleFrameIdentifier(), "ParticleFrame");
  const std::size_t n = f->ids() ? f->ids()->size() : 0;
  detail::check_len(detail::size_of(f->positions()), 3 * n, "ParticleFrame.positions");
  detail::check_len(detail::size_of(f->velocities()), 3 * n, "ParticleFrame.velocities");
  if (f->radii()) detail::check_len(f->radii()->size(), n, "ParticleFrame.radii");
  if (f->angular_velocities()) {
    detail::check_len(f->angular_velocities()->size(), 3 * n, "ParticleFrame.angular_velocities");
  }
  return *f;
}

inline const v1::Statistics& decode_stats(Bytes buf) {
  return *detail::verified<v1::Statistics>(buf, v1::StatisticsIdentifier(), "Statistics");
}

inline const v1::JobStatus& decode_status(Bytes buf) {
  const auto* s = detail::verified<v1::JobStatus>(buf, v1::JobStatusIdentifier(), "JobStatus");
  if (s->state() < v1::JobState::MIN || s->state() > v1::JobState::MAX) throw WireError("JobStatus: unknown state");
  return *s;
}

inline const v1::EngineAnnouncement& decode_announcement(Bytes buf) {
  return *detail::verified<v1::EngineAnnouncement>(buf, v1::EngineAnnouncementIdentifier(), "EngineAnnouncement");
}

inline const v1::JobControl& decode_control(Bytes buf) {
  return *detail::verified<v1::JobControl>(buf, v1::JobControlIdentifier(), "JobControl");
}

// ---------------------------------------------------------------------------- views

inline std::string_view view(const flatbuffers::String* s) {
  return s ? std::string_view(s->c_str(), s->size()) : std::string_view();
}

template <class T>
std::span<const T> view(const flatbuffers::Vector<T>* v) {
  return v ? std::span<const T>(v->data(), v->size()) : std::span<const T>();
}

// Names as in JSON (job API, proto/examples/wire/*.json).
inline const char* state_name(v1::JobState s) {
  switch (s) {
    case v1::JobState::Queued: return "queued";
    case v1::JobState::Running: return "running";
    case v1::JobState::Finished: return "finished";
    case v1::JobState::Failed: return "failed";
    case v1::JobState::Cancelled: return "cancelled";
  }
  return "unknown";
}

inline const char* command_name(v1::ControlCommand c) {
  switch (c) {
    case v1::ControlCommand::None: return "none";
    case v1::ControlCommand::Cancel: return "cancel";
    case v1::ControlCommand::SendRadii: return "send_radii";
  }
  return "unknown";
}

}  // namespace frazil::wire
