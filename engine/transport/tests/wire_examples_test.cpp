// Every proto/examples/wire/*.bin decodes to the fields in its .json and re-encodes
// (with the canonical encoders of frazil/wire.hpp) to identical bytes. The Python suite
// (tests/proto/test_wire_examples.py) checks the same files, so a passing pair of suites
// means C++ and Python build byte-identical messages.
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include <frazil/keys.hpp>
#include <frazil/wire.hpp>

namespace fs = std::filesystem;
namespace w = frazil::wire;
using nlohmann::json;

namespace {

std::vector<std::uint8_t> read_bytes(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

std::vector<std::string> example_names() {
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(FRAZIL_WIRE_EXAMPLES_DIR)) {
    if (e.path().extension() == ".bin") names.push_back(e.path().stem().string());
  }
  std::sort(names.begin(), names.end());
  return names;
}

// JSON floats are the exact doubles of float32 values: the cast is exact.
std::vector<float> f32(const json& a) {
  std::vector<float> v;
  for (const auto& x : a) v.push_back(static_cast<float>(x.get<double>()));
  return v;
}

// engine_id and token (added in v1 later) are optional in the .json descriptions.
std::string opt(const json& d, const char* field) { return d.value(field, std::string()); }

// A status's or statistic's mac (issue 27, finding 10): bytes in the buffer, hex in the .json.
std::span<const std::uint8_t> mac_of(const flatbuffers::Vector<std::uint8_t>* mac, const json& d) {
  std::string hex;
  if (mac)
    for (std::uint8_t c : *mac) {
      char two[3];
      std::snprintf(two, sizeof two, "%02x", c);
      hex += two;
    }
  EXPECT_EQ(hex, opt(d, "mac"));
  return mac ? std::span<const std::uint8_t>(mac->data(), mac->size()) : std::span<const std::uint8_t>{};
}

template <class T>
std::vector<T> to_vec(std::span<const T> s) {
  return {s.begin(), s.end()};
}

std::vector<std::uint8_t> reencode_frame(const w::v1::ParticleFrame& f, const json& d) {
  EXPECT_EQ(w::view(f.job_id()), d["job_id"].get<std::string>());
  EXPECT_EQ(f.step(), d["step"].get<std::uint64_t>());
  EXPECT_EQ(f.time(), d["time"].get<double>());
  EXPECT_EQ(to_vec(w::view(f.ids())), d["ids"].get<std::vector<std::uint32_t>>());
  EXPECT_EQ(to_vec(w::view(f.positions())), f32(d["positions"]));
  EXPECT_EQ(to_vec(w::view(f.velocities())), f32(d["velocities"]));
  for (const char* field : {"radii", "angular_velocities"}) {
    const auto* v = std::string(field) == "radii" ? f.radii() : f.angular_velocities();
    if (d[field].is_null()) {
      EXPECT_EQ(v, nullptr) << field;
    } else {
      EXPECT_NE(v, nullptr) << field;  // (ASSERT_* cannot be used in a non-void function)
      if (v) EXPECT_EQ(to_vec(w::view(v)), f32(d[field])) << field;
    }
  }
  w::FrameData in{.job_id = w::view(f.job_id()),
                  .step = f.step(),
                  .time = f.time(),
                  .ids = w::view(f.ids()),
                  .radii = std::nullopt,
                  .positions = w::view(f.positions()),
                  .velocities = w::view(f.velocities()),
                  .angular_velocities = std::nullopt,
                  .engine_id = w::view(f.engine_id()),
                  .token = w::view(f.token())};
  EXPECT_EQ(w::view(f.engine_id()), opt(d, "engine_id"));
  EXPECT_EQ(w::view(f.token()), opt(d, "token"));
  if (f.radii()) in.radii = w::view(f.radii());
  if (f.angular_velocities()) in.angular_velocities = w::view(f.angular_velocities());
  flatbuffers::FlatBufferBuilder b;
  w::encode_frame(b, in);
  auto out = w::bytes_of(b);
  return {out.begin(), out.end()};
}

std::vector<std::uint8_t> reencode_stats(const w::v1::Statistics& s, const json& d) {
  EXPECT_EQ(w::view(s.job_id()), d["job_id"].get<std::string>());
  EXPECT_EQ(s.step(), d["step"].get<std::uint64_t>());
  EXPECT_EQ(s.time(), d["time"].get<double>());
  std::vector<w::Stat> values;
  if (s.values()) {
    for (const auto* nv : *s.values()) values.push_back({w::view(nv->name()), nv->value()});
  }
  EXPECT_EQ(values.size(), d["values"].size());
  for (std::size_t i = 0; i < std::min(values.size(), d["values"].size()); ++i) {
    EXPECT_EQ(values[i].name, d["values"][i]["name"].get<std::string>());
    EXPECT_EQ(values[i].value, d["values"][i]["value"].get<double>());
  }
  flatbuffers::FlatBufferBuilder b;
  EXPECT_EQ(w::view(s.engine_id()), opt(d, "engine_id"));
  EXPECT_EQ(w::view(s.token()), opt(d, "token"));
  // Impact statistics (proto/impacts.json): present in the .json exactly when in the buffer.
  std::optional<w::ImpactData> impacts;
  EXPECT_EQ(s.impacts() != nullptr, d.contains("impacts") && !d["impacts"].is_null());
  std::vector<std::vector<std::uint64_t>> counts;
  if (s.impacts()) {
    const auto* im = s.impacts();
    const flatbuffers::Vector<std::uint64_t>* fields[] = {im->pair_speed(), im->pair_restitution(), im->wall_speed(),
                                                          im->wall_restitution()};
    const char* names[] = {"pair_speed", "pair_restitution", "wall_speed", "wall_restitution"};
    for (int k = 0; k < 4; ++k) {
      counts.emplace_back(fields[k] ? std::vector<std::uint64_t>(fields[k]->begin(), fields[k]->end())
                                    : std::vector<std::uint64_t>{});
      EXPECT_EQ(counts.back(), d["impacts"][names[k]].get<std::vector<std::uint64_t>>()) << names[k];
    }
    impacts = w::ImpactData{counts[0], counts[1], counts[2], counts[3]};
  }
  w::encode_stats(b, {.job_id = w::view(s.job_id()), .step = s.step(), .time = s.time(), .values = values,
                      .engine_id = w::view(s.engine_id()), .token = w::view(s.token()), .impacts = impacts,
                      .mac = mac_of(s.mac(), d)});
  auto out = w::bytes_of(b);
  return {out.begin(), out.end()};
}

std::vector<std::uint8_t> reencode_status(const w::v1::JobStatus& s, const json& d) {
  EXPECT_EQ(w::view(s.job_id()), d["job_id"].get<std::string>());
  EXPECT_EQ(w::state_name(s.state()), d["state"].get<std::string>());
  EXPECT_EQ(s.progress(), d["progress"].get<double>());
  EXPECT_EQ(s.eta_s(), d["eta_s"].get<double>());
  EXPECT_EQ(w::view(s.message()), d["message"].get<std::string>());
  flatbuffers::FlatBufferBuilder b;
  w::encode_status(b, {.job_id = w::view(s.job_id()),
                       .state = s.state(),
                       .progress = s.progress(),
                       .eta_s = s.eta_s(),
                       .message = w::view(s.message()),
                       .engine_id = w::view(s.engine_id()),
                       .token = w::view(s.token()),
                       .mac = mac_of(s.mac(), d)});
  EXPECT_EQ(w::view(s.engine_id()), opt(d, "engine_id"));
  EXPECT_EQ(w::view(s.token()), opt(d, "token"));
  auto out = w::bytes_of(b);
  return {out.begin(), out.end()};
}

std::vector<std::uint8_t> reencode_announcement(const w::v1::EngineAnnouncement& a, const json& d) {
  EXPECT_EQ(w::view(a.engine_id()), d["engine_id"].get<std::string>());
  EXPECT_EQ(w::view(a.version()), d["version"].get<std::string>());
  EXPECT_EQ(a.threads(), d["threads"].get<std::uint32_t>());
  EXPECT_EQ(w::view(a.host()), d["host"].get<std::string>());
  EXPECT_EQ(w::view(a.commit()), opt(d, "commit"));
  flatbuffers::FlatBufferBuilder b;
  w::encode_announcement(b, {.engine_id = w::view(a.engine_id()),
                             .version = w::view(a.version()),
                             .threads = a.threads(),
                             .host = w::view(a.host()),
                             .commit = w::view(a.commit())});
  auto out = w::bytes_of(b);
  return {out.begin(), out.end()};
}

std::vector<std::uint8_t> reencode_control(const w::v1::JobControl& c, const json& d) {
  EXPECT_EQ(w::view(c.job_id()), d["job_id"].get<std::string>());
  EXPECT_EQ(w::command_name(c.command()), d["command"].get<std::string>());
  EXPECT_EQ(w::view(c.reason()), d["reason"].get<std::string>());
  flatbuffers::FlatBufferBuilder b;
  EXPECT_EQ(w::view(c.token()), opt(d, "token"));
  w::encode_control(b, {.job_id = w::view(c.job_id()), .command = c.command(), .reason = w::view(c.reason()),
                        .token = w::view(c.token())});
  auto out = w::bytes_of(b);
  return {out.begin(), out.end()};
}

class WireExample : public testing::TestWithParam<std::string> {};

TEST_P(WireExample, DecodesAndReencodesByteForByte) {
  const fs::path dir = FRAZIL_WIRE_EXAMPLES_DIR;
  const auto bin = read_bytes(dir / (GetParam() + ".bin"));
  std::ifstream jf(dir / (GetParam() + ".json"));
  ASSERT_TRUE(jf) << "missing .json for " << GetParam();
  const json d = json::parse(jf);
  ASSERT_EQ(bin.size(), d["size_bytes"].get<std::size_t>());
  const w::Bytes buf(bin);
  ASSERT_EQ(w::identifier(buf), d["file_identifier"].get<std::string>());

  const std::string type = d["type"];
  std::vector<std::uint8_t> again;
  if (type == "ParticleFrame") {
    again = reencode_frame(w::decode_frame(buf), d);
  } else if (type == "Statistics") {
    again = reencode_stats(w::decode_stats(buf), d);
  } else if (type == "JobStatus") {
    again = reencode_status(w::decode_status(buf), d);
  } else if (type == "EngineAnnouncement") {
    again = reencode_announcement(w::decode_announcement(buf), d);
  } else if (type == "JobControl") {
    again = reencode_control(w::decode_control(buf), d);
  } else {
    FAIL() << "unknown example type " << type;
  }
  EXPECT_EQ(again, bin) << GetParam() << ": re-encoding changed the bytes";
}

INSTANTIATE_TEST_SUITE_P(Examples, WireExample, testing::ValuesIn(example_names()),
                         [](const auto& info) { return info.param; });

TEST(Wire, ExamplesArePresent) { EXPECT_GE(example_names().size(), 10u); }

TEST(Wire, WrongTypeIsRejected) {
  const auto bin = read_bytes(fs::path(FRAZIL_WIRE_EXAMPLES_DIR) / "stats.bin");
  EXPECT_THROW(w::decode_frame(w::Bytes(bin)), w::WireError);
  std::vector<std::uint8_t> junk(64, 0xAB);
  EXPECT_THROW(w::decode_stats(w::Bytes(junk)), w::WireError);
}

TEST(Wire, TruncatedBufferIsRejected) {
  auto bin = read_bytes(fs::path(FRAZIL_WIRE_EXAMPLES_DIR) / "frame_first.bin");
  bin.resize(bin.size() / 2);
  EXPECT_THROW(w::decode_frame(w::Bytes(bin)), w::WireError);
}

TEST(Wire, MissingSchemaVersionIsRejected) {
  flatbuffers::FlatBufferBuilder b;
  auto job = b.CreateString("j");
  w::v1::JobStatusBuilder t(b);
  t.add_job_id(job);
  w::v1::FinishJobStatusBuffer(b, t.Finish());
  EXPECT_THROW(w::decode_status(w::bytes_of(b)), w::WireError);
}

TEST(Wire, FrameLengthsAreChecked) {
  std::vector<std::uint32_t> ids{1, 2};
  std::vector<float> pos(5), vel(6);
  flatbuffers::FlatBufferBuilder b;
  EXPECT_THROW(w::encode_frame(b, {.job_id = "j", .ids = ids, .positions = pos, .velocities = vel}), w::WireError);
}

TEST(Keys, Grammar) {
  EXPECT_EQ(frazil::keys::job_frames("job-1"), "frazil/v1/jobs/job-1/frames");
  EXPECT_EQ(frazil::keys::job_latest_frame("job-1"), "frazil/v1/jobs/job-1/latest_frame");
  EXPECT_EQ(frazil::keys::engine_jobs("e1"), "frazil/v1/engines/e1/jobs");
  EXPECT_EQ(frazil::keys::work_request_selector("e1"), "frazil/v1/work/request?engine_id=e1");
  EXPECT_EQ(frazil::keys::work_request_selector("e1", "ab12"), "frazil/v1/work/request?engine_id=e1;secret=ab12");
  for (const char* bad : {"", "a/b", "*", "$x", "a?b", ".x"}) {
    EXPECT_FALSE(frazil::keys::valid_id(bad)) << bad;
    EXPECT_THROW(frazil::keys::job_frames(bad), std::invalid_argument) << bad;
  }
}

}  // namespace
