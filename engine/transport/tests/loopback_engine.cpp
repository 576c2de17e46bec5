// A stand-in engine worker for the C++ -> Python loopback test
// (tests/proto/test_zenoh_loopback.py). It does what the real worker will do on the wire,
// with synthetic particles instead of physics:
//   1. connect (peer, explicit endpoint, no multicast; or the Zenoh config file of
//      --zenoh, e.g. the closed fabric's TLS client config), declare the liveliness token
//      frazil/v1/engines/{engine} and answer gets on it with an EngineAnnouncement;
//   2. ask frazil/v1/work/request?engine_id={engine} for a job until one arrives;
//   3. serve frazil/v1/jobs/{job}/latest_frame, listen on .../control;
//   4. publish status(running), the frames (radii in the first only), stats every 10
//      frames, then status(finished) or status(cancelled);
//   5. print one RESULT line (JSON: frames, bytes, seconds) and wait for a line on stdin
//      (or EOF) before exiting, so the test can still query it.
// Frame content is a function of (step, i) so the test can check every value:
//   ids[i] = i, radii[i] = 0.001 + i * 1e-6, positions[3i+k] = i + k / 4 + step / 1024,
//   velocities = -positions, angular_velocities[3i+k] = step.
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <sstream>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <frazil/keys.hpp>
#include <frazil/wire.hpp>
#include <frazil/zenoh.hpp>

namespace z = frazil::zenoh;
namespace w = frazil::wire;
using namespace std::chrono_literals;

namespace {

struct Args {
  std::string connect;
  std::string zenoh_config;  // a Zenoh JSON5 config file; replaces --connect
  std::string engine = "loopback-engine";
  int frames = 50;
  int particles = 100000;
  int interval_ms = 0;
};

Args parse(int argc, char** argv) {
  Args a;
  for (int i = 1; i + 1 < argc; i += 2) {
    std::string k = argv[i], v = argv[i + 1];
    if (k == "--connect") a.connect = v;
    else if (k == "--zenoh") a.zenoh_config = v;
    else if (k == "--engine") a.engine = v;
    else if (k == "--frames") a.frames = std::stoi(v);
    else if (k == "--particles") a.particles = std::stoi(v);
    else if (k == "--interval-ms") a.interval_ms = std::stoi(v);
    else throw std::invalid_argument("unknown option " + k);
  }
  if (a.connect.empty() && a.zenoh_config.empty())
    throw std::invalid_argument("--connect ENDPOINT or --zenoh CONFIG.json5 is required");
  return a;
}

// The job id from the work reply {"schema_version":1,"job_id":"...","job":{...}}; a real
// worker parses it with nlohmann::json, this stand-in avoids the dependency.
std::string job_id_of(std::string_view json) {
  auto k = json.find("\"job_id\"");
  if (k == std::string_view::npos) throw std::runtime_error("no job_id in work reply");
  auto q1 = json.find('"', json.find(':', k) + 1);
  auto q2 = json.find('"', q1 + 1);
  return std::string(json.substr(q1 + 1, q2 - q1 - 1));
}

void put_status(const z::Publisher& pub, flatbuffers::FlatBufferBuilder& b, const std::string& job,
                w::v1::JobState state, double progress, std::string_view msg) {
  w::encode_status(b, {.job_id = job, .state = state, .progress = progress, .eta_s = -1, .message = msg});
  pub.put(w::bytes_of(b));
}

int run(const Args& args) {
  std::string config;
  if (!args.zenoh_config.empty()) {
    std::ifstream in(args.zenoh_config);
    if (!in) throw std::runtime_error("cannot read " + args.zenoh_config);
    std::stringstream ss;
    ss << in.rdbuf();
    config = ss.str();
  } else {
    config = z::peer_config({}, {args.connect});
  }
  auto session = z::Session::open(config);
  const std::string engine_key = frazil::keys::engine(args.engine);

  flatbuffers::FlatBufferBuilder ab;
  w::encode_announcement(ab, {.engine_id = args.engine, .version = "0.1.0-loopback", .threads = 1, .host = "localhost"});
  const std::vector<std::uint8_t> announcement(w::bytes_of(ab).begin(), w::bytes_of(ab).end());
  auto token = session.declare_liveliness_token(engine_key);
  auto announce_q = session.declare_queryable(engine_key, [&](const z::Query& q) { q.reply(announcement); });
  session.put(engine_key, announcement, frazil::keys::kAnnouncementQos);

  // Ask for work until the service answers with a job (an empty reply means "none yet").
  std::string job;
  for (auto end = std::chrono::steady_clock::now() + 20s; job.empty();) {
    if (std::chrono::steady_clock::now() > end) throw std::runtime_error("no work offered within 20 s");
    for (const auto& r : session.get(frazil::keys::work_request_selector(args.engine), 1s)) {
      if (!r.is_error && !r.payload.empty()) job = job_id_of(z::as_string(r.payload));
    }
    if (job.empty()) std::this_thread::sleep_for(100ms);
  }
  std::cout << "JOB " << job << std::endl;

  const std::size_t n = static_cast<std::size_t>(args.particles);
  std::vector<std::uint32_t> ids(n);
  std::vector<float> radii(n), pos(3 * n), vel(3 * n), ang(3 * n);
  for (std::size_t i = 0; i < n; ++i) {
    ids[i] = static_cast<std::uint32_t>(i);
    radii[i] = 0.001f + static_cast<float>(i) * 1e-6f;
  }

  std::mutex latest_m;
  std::vector<std::uint8_t> latest;  // always with radii: a late subscriber has none
  auto latest_q = session.declare_queryable(frazil::keys::job_latest_frame(job), [&](const z::Query& q) {
    std::lock_guard lk(latest_m);
    if (latest.empty()) q.reply_err("no frame yet");
    else q.reply(latest);
  });
  std::atomic<bool> cancel{false};
  auto control = session.declare_subscriber(frazil::keys::job_control(job), [&](const z::Sample& s) {
    try {
      if (w::decode_control(s.payload).command() == w::v1::ControlCommand::Cancel) cancel = true;
    } catch (const w::WireError& e) {
      std::cerr << "bad control message: " << e.what() << std::endl;
    }
  });

  // In this test the frame stream blocks instead of dropping (production QoS: drop, see
  // proto/keys.md) so that the test can require every frame to arrive.
  auto frames = session.declare_publisher(frazil::keys::job_frames(job), {.congestion_block = true});
  auto stats = session.declare_publisher(frazil::keys::job_stats(job), frazil::keys::kStatsQos);
  auto status = session.declare_publisher(frazil::keys::job_status(job), frazil::keys::kStatusQos);

  flatbuffers::FlatBufferBuilder fb(64 + n * 44), sb, tb;
  put_status(status, tb, job, w::v1::JobState::Running, 0.0, "started");
  std::size_t bytes = 0;
  int sent = 0;
  auto t0 = std::chrono::steady_clock::now();
  for (int f = 0; f < args.frames && !cancel; ++f) {
    const std::uint64_t step = static_cast<std::uint64_t>(f) * 100;
    for (std::size_t i = 0; i < n; ++i) {
      for (std::size_t k = 0; k < 3; ++k) {
        pos[3 * i + k] = static_cast<float>(i) + static_cast<float>(k) / 4 + static_cast<float>(step) / 1024;
        vel[3 * i + k] = -pos[3 * i + k];
        ang[3 * i + k] = static_cast<float>(step);
      }
    }
    w::FrameData fd{.job_id = job, .step = step, .time = step * 1e-5, .ids = ids, .radii = std::nullopt,
                    .positions = pos, .velocities = vel, .angular_velocities = ang};
    if (f == 0) fd.radii = radii;
    w::encode_frame(fb, fd);
    frames.put(w::bytes_of(fb));
    bytes += fb.GetSize();
    ++sent;
    if (f != 0) {
      fd.radii = radii;
      w::encode_frame(fb, fd);
    }
    {
      std::lock_guard lk(latest_m);
      latest.assign(w::bytes_of(fb).begin(), w::bytes_of(fb).end());
    }
    if (f % 10 == 0) {
      const w::Stat vals[] = {{"kinetic_energy_translational", 0.5 * f}, {"max_speed", 1.0 * f}};
      w::encode_stats(sb, {.job_id = job, .step = step, .time = step * 1e-5, .values = vals});
      stats.put(w::bytes_of(sb));
    }
    if (args.interval_ms > 0) std::this_thread::sleep_for(std::chrono::milliseconds(args.interval_ms));
  }
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (cancel) put_status(status, tb, job, w::v1::JobState::Cancelled, double(sent) / args.frames, "cancelled");
  else put_status(status, tb, job, w::v1::JobState::Finished, 1.0, "ok");

  std::printf("RESULT {\"frames\": %d, \"bytes\": %zu, \"seconds\": %.6f, \"cancelled\": %s}\n", sent, bytes, seconds,
              cancel ? "true" : "false");
  std::fflush(stdout);
  std::string line;
  std::getline(std::cin, line);  // the test says when it is done querying us
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    return run(parse(argc, argv));
  } catch (const std::exception& e) {
    std::cerr << "frazil-zenoh-loopback: " << e.what() << std::endl;
    return 1;
  }
}
