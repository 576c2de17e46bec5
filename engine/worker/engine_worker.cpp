#include "engine_worker.hpp"

#include <omp.h>
#include <sys/stat.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <deque>
#include <filesystem>
#include <mutex>
#include <optional>
#include <random>
#include <thread>

#include <frazil/keys.hpp>
#include <frazil/wire.hpp>
#include <frazil/zenoh.hpp>

#include "file_shelf.hpp"
#include "frame_publisher.hpp"
#include "frazil/build_info.hpp"
#include "frazil/io/h5_file.hpp"
#include "frazil/io/provenance.hpp"
#include "frazil/job.hpp"
#include "frazil/job_input.hpp"
#include "frazil/run_driver.hpp"
#include "job_envelope.hpp"
#include "message_mac.hpp"

namespace frazil::worker {

namespace fs = std::filesystem;
namespace z = frazil::zenoh;
using JobState = wire::v1::JobState;
using Clock = std::chrono::steady_clock;

namespace {

void log(const char* fmt, const std::string& a, const std::string& b = "") {
  std::fprintf(stderr, "[frazil-worker] ");
  std::fprintf(stderr, fmt, a.c_str(), b.c_str());
  std::fprintf(stderr, "\n");
}

// What a job folder holds already: nothing, an unfinished run (resume it), or a result.
enum class JobFolder { empty, resumable, finished };

// The engine's secret for its work requests (proto/keys.md): 128 random bits, hex. It
// proves to the service that a later request under this engine id comes from this process.
std::string random_secret() {
  std::random_device rd;
  static const char* hex = "0123456789abcdef";
  std::string out;
  for (int i = 0; i < 4; ++i) {
    std::uint32_t v = rd();
    for (int k = 0; k < 8; ++k, v >>= 4) out.push_back(hex[v & 15]);
  }
  return out;
}

// A control token compared without an early exit (its bytes should not leak by timing).
bool same_token(std::string_view a, std::string_view b) {
  if (a.size() != b.size()) return false;
  unsigned char d = 0;
  for (std::size_t i = 0; i < a.size(); ++i) d |= static_cast<unsigned char>(a[i] ^ b[i]);
  return d == 0;
}

JobFolder inspect(const std::string& dir) {
  const std::string ckpt = dir + "/checkpoint.h5";
  if (!fs::exists(ckpt)) return JobFolder::empty;
  try {
    h5::Handle f = h5::open_file(ckpt);
    if (h5::attr_int(f, "finished") == 1 && fs::exists(dir + "/result.h5")) return JobFolder::finished;
  } catch (const std::exception&) {
    // An unreadable checkpoint cannot happen (written by rename); let resume report it.
  }
  return JobFolder::resumable;
}

// DIR/data-id, written by the service into its DATA: a worker that finds the same one in
// its data dir shares the service's files, and says so in its work requests (proto/keys.md).
std::string read_data_id(const std::string& data_dir) {
  std::FILE* f = std::fopen((data_dir + "/data-id").c_str(), "r");
  if (!f) return "";
  char buf[130] = {0};
  const std::size_t n = std::fread(buf, 1, sizeof buf - 1, f);
  std::fclose(f);
  std::string id(buf, n);
  while (!id.empty() && (id.back() == '\n' || id.back() == ' ')) id.pop_back();
  return keys::valid_id(id) ? id : "";
}

// How long an interrupted job waits for the service to fetch its last checkpoint before
// the worker gives the job back (the service fetches only while the job runs there).
constexpr auto kCheckpointHandOver = std::chrono::seconds(20);

// One job from envelope to final status.
class JobRun {
 public:
  // busy: the worker's "runs a job" flag, which refuses pushed jobs; cleared as the final
  // status goes out, so that a job pushed by whoever saw that status is queued, not refused.
  JobRun(const z::Session& session, const WorkerOptions& opt, const std::atomic<bool>& stop, FileShelf& shelf,
         std::atomic<bool>& busy)
      : session_(session), opt_(opt), stop_(stop), shelf_(shelf), busy_(busy) {}

  // The job, and whether it finished with its result offered over the fabric.
  const std::string& job_id() const { return job_id_; }
  bool finished_over_fabric() const { return finished_over_fabric_; }

  void run(const std::string& payload) {
    JobEnvelope env;
    try {
      env = parse_envelope(payload);
    } catch (const EnvelopeError& e) {
      if (e.job_id.empty()) {
        busy_ = false;  // nothing to answer: ready for the next push at once
        log("rejected a job envelope: %s%s", e.what());
        return;
      }
      FramePublisher pub(session_, e.job_id);
      pub.on_final([this] { busy_ = false; });
      pub.status({JobState::Failed, 0, -1, e.what()});
      pub.flush();
      log("job %s failed: %s", e.job_id, e.what());
      return;
    }
    job_id_ = env.job_id;
    FramePublisher pub(session_, env.job_id, {opt_.engine_id, env.token, message_mac_key(env.control_token)});
    pub.on_final([this] { busy_ = false; });
    try {
      execute(env, pub);
    } catch (const JobError& e) {
      pub.status({JobState::Failed, 0, -1, e.what()});
      log("job %s failed: %s", env.job_id, e.what());
    } catch (const std::exception& e) {
      pub.status({JobState::Failed, 0, -1, std::string("internal: ") + e.what()});
      log("job %s failed: internal: %s", env.job_id, e.what());
    }
    pub.flush();
  }

 private:
  void execute(const JobEnvelope& env, FramePublisher& pub) {
    // Subscribed before anything else: the service may cancel the job the moment it is
    // handed out, and a Cancel put before this subscriber exists would be lost (the worker
    // would then run a cancelled job to its end while the lab waits).
    std::atomic<bool> cancel{false}, send_radii{true}, job_stop{false};
    std::atomic<double> progress{0.0};
    z::Subscriber control = session_.declare_subscriber(keys::job_control(env.job_id), [&](const z::Sample& s) {
      try {
        const auto& c = wire::decode_control(s.payload);
        if (c.command() == wire::v1::ControlCommand::Cancel) {
          // Only the service knows the control token (the recorder may put SendRadii on
          // this key, docs/security.md): a Cancel without it is ignored.
          if (!env.control_token.empty() && !same_token(wire::view(c.token()), env.control_token)) {
            log("job %s: ignored a Cancel without the job's control token%s", env.job_id);
            return;
          }
          cancel = true;
          job_stop = true;
        } else if (c.command() == wire::v1::ControlCommand::SendRadii) {
          send_radii = true;
        }
      } catch (const wire::WireError& e) {
        // Answered on the job's status key, so the sender learns why nothing happened;
        // the job itself goes on.
        pub.status({JobState::Running, progress.load(), -1, std::string("ignored a control message: ") + e.what()});
        log("job %s: ignored a control message: %s", env.job_id, e.what());
      }
    });

    JobConfig job = parse_job(env.job);  // JobError names the field
    const std::string dir = opt_.data_dir + "/jobs/" + env.job_id;
    if (env.over_fabric && !read_data_id(opt_.data_dir).empty())
      throw JobError("--data", "'" + opt_.data_dir + "' holds the data-id of another service's DATA; give this "
                                                     "worker a data dir of its own (docs/service.md, several hosts)");
    if (env.over_fabric) {
      // The service's copy is the job's state: whatever an earlier attempt left here goes,
      // and the inputs (a packing, the checkpoint and snapshots to resume from) come first.
      fs::remove_all(dir);
      fs::create_directories(dir);
      if (!env.files.empty()) {
        pub.status({JobState::Running, 0, -1, "fetching " + std::to_string(env.files.size()) + " input files"});
        try {
          fetch_inputs(session_, env.job_id, opt_.engine_id, env.token, env.files, dir);
        } catch (const std::runtime_error& e) {
          throw JobError("files", e.what());
        }
      }
    }
    resolve_job_input(job, opt_.data_dir, env.job_id);
    const JobFolder folder = inspect(dir);
    if (folder == JobFolder::finished) {
      pub.status({JobState::Finished, 1, 0, "already finished"});
      return;
    }
    const std::int64_t frame_every = std::max<std::int64_t>(1, std::llround(opt_.frame_interval / job.sim.dt));
    auto last_status = Clock::now() - std::chrono::seconds(10);
    // What publishing costs the time loop itself (capturing frames, queueing messages).
    double loop_publish_s = 0;
    const auto run_start = Clock::now();
    RunOptions ro;
    ro.out_dir = dir;
    ro.worker_id = opt_.engine_id;
    // What offering files costs the time loop itself (opening each; hashing and sending
    // are the shelf's and Zenoh's threads').
    double loop_offer_s = 0;
    std::uint64_t offered = 0;
    if (env.over_fabric)
      ro.on_file = [&](const std::string& name) {
        const auto t = Clock::now();
        shelf_.offer(env.job_id, env.token, name);
        loop_offer_s += std::chrono::duration<double>(Clock::now() - t).count();
        ++offered;
      };
    ro.progress = false;
    ro.stop = &job_stop;
    ro.on_step_every = frame_every;  // frames on their steps; status and the stop flag after every advance
    ro.on_step = [&](const Simulation& sim, const ProgressMeter& meter) {
      if (stop_.load()) job_stop = true;
      const std::int64_t k = sim.step_index();
      if (k % frame_every == 0) {
        const auto t = Clock::now();
        pub.frame(capture_frame(sim, send_radii.exchange(false)));
        loop_publish_s += std::chrono::duration<double>(Clock::now() - t).count();
      }
      if (Clock::now() - last_status > std::chrono::seconds(1)) {
        last_status = Clock::now();
        progress = meter.fraction(k);
        pub.status({JobState::Running, meter.fraction(k), meter.eta_s(k), ""});
      }
    };
    ro.on_diagnostics = [&](const Simulation& sim, const Diagnostics& d) {
      const auto t = Clock::now();
      OwnedStats s;
      s.step = static_cast<std::uint64_t>(sim.step_index());
      s.time = sim.time();
      s.values = d.values;
      s.impacts = d.impacts;
      pub.stats(std::move(s));
      if (sim.step_index() == 0) pub.frame(capture_frame(sim, send_radii.exchange(false)));
      loop_publish_s += std::chrono::duration<double>(Clock::now() - t).count();
    };

    pub.status({JobState::Running, 0, -1, folder == JobFolder::resumable ? "resuming from checkpoint" : ""});
    log(folder == JobFolder::resumable ? "job %s: resuming in %s" : "job %s: running in %s", env.job_id, dir);
    // A resumable folder whose checkpoint is finished holds the parent of a continuation
    // (the service put it there): resume_job runs it on to this job's end.
    const RunOutcome outcome = folder == JobFolder::resumable ? resume_job(ro, &job) : run_job(job, ro);
    pub.flush();  // the last frames and statistics before the final status
    const double run_s = std::chrono::duration<double>(Clock::now() - run_start).count();
    char cost[320];
    std::snprintf(cost, sizeof cost, "%llu frames sent, %llu dropped; publishing took %.3f s of the time loop's %.1f s (%.2f %%), "
                  "%.3f s on the publisher thread; %llu files offered in %.4f s of the time loop",
                  static_cast<unsigned long long>(pub.frames_sent()), static_cast<unsigned long long>(pub.frames_dropped()),
                  loop_publish_s, run_s, 100 * loop_publish_s / std::max(run_s, 1e-9), pub.busy_seconds(),
                  static_cast<unsigned long long>(offered), loop_offer_s);
    if (env.over_fabric) {
      // The service counts the job finished once it holds result.h5 (it fetches while the
      // job still runs here); an interrupted job's last checkpoint is handed over first.
      shelf_.flush();
      if (outcome != RunOutcome::finished && !shelf_.wait_fetched(env.job_id, kCheckpointHandOver))
        log("job %s: the service did not fetch the last checkpoint in time%s", env.job_id);
    }
    if (outcome == RunOutcome::finished) {
      finished_over_fabric_ = env.over_fabric;
      pub.status({JobState::Finished, 1, 0, ""});
      log("job %s: finished; %s", env.job_id, cost);
    } else if (cancel) {
      pub.status({JobState::Cancelled, 0, -1, "cancelled; checkpoint kept"});
      log("job %s: cancelled%s", env.job_id);
    } else {
      pub.status({JobState::Queued, 0, -1, "interrupted: engine " + opt_.engine_id +
                                               " stopped; resumes from checkpoint"});
      log("job %s: interrupted, checkpoint written in %s", env.job_id, dir);
    }
  }

  const z::Session& session_;
  const WorkerOptions& opt_;
  const std::atomic<bool>& stop_;
  FileShelf& shelf_;
  std::atomic<bool>& busy_;
  std::string job_id_;
  bool finished_over_fabric_ = false;
};

}  // namespace

std::string default_engine_id() {
  std::string h = host_name();
  for (char& c : h)
    if (!std::isalnum(static_cast<unsigned char>(c)) && c != '-' && c != '_' && c != '.') c = '-';
  return h + "-" + std::to_string(getpid());
}

int serve(const WorkerOptions& opt_in, const std::atomic<bool>& stop) {
  WorkerOptions opt = opt_in;
  if (opt.engine_id.empty()) opt.engine_id = default_engine_id();
  if (!keys::valid_id(opt.engine_id))
    throw JobError("--engine-id", "'" + opt.engine_id + "' is not a valid id (letters, digits, '_', '.', '-')");
  if (opt.threads > 0) omp_set_num_threads(opt.threads);
  // Results and checkpoints are the service account's only (docs/security.md).
  umask(077);
  fs::create_directories(opt.data_dir + "/jobs");
  const std::string secret = random_secret();

  // A worker on another host must say why it lost the fabric (refused certificate, router
  // gone), so Zenoh's warnings reach its log.
  z::init_log("warn");
  z::Session session = z::Session::open(opt.zenoh_config);
  const std::string engine_key = keys::engine(opt.engine_id);
  flatbuffers::FlatBufferBuilder ab;
  wire::encode_announcement(ab, {.engine_id = opt.engine_id, .version = engine_version(),
                                 .threads = static_cast<std::uint32_t>(omp_get_max_threads()), .host = host_name(),
                                 .commit = engine_commit()});
  const std::vector<std::uint8_t> announcement(wire::bytes_of(ab).begin(), wire::bytes_of(ab).end());
  z::Queryable announce_q = session.declare_queryable(engine_key, [&](const z::Query& q) { q.reply(announcement); });
  session.put(engine_key, announcement, keys::kAnnouncementQos);
  // Files of jobs that travel over the fabric, offered for as long as this worker runs.
  FileShelf shelf(session, opt.engine_id, opt.data_dir);

  // Pushed jobs wait here; a worker runs one job at a time.
  std::mutex inbox_mu;
  std::deque<std::string> inbox;
  std::atomic<bool> busy{false};
  z::Subscriber push = session.declare_subscriber(keys::engine_jobs(opt.engine_id), [&](const z::Sample& s) {
    std::string payload(reinterpret_cast<const char*>(s.payload.data()), s.payload.size());
    if (busy) {
      // Busy: say so on that job's status key (if it has a readable id) and forget it.
      try {
        const JobEnvelope env = parse_envelope(payload);
        flatbuffers::FlatBufferBuilder b;
        const std::string message = "engine busy: " + opt.engine_id + " runs another job";
        wire::StatusData busy_status{.job_id = env.job_id, .state = JobState::Failed, .progress = 0, .eta_s = -1,
                                     .message = message, .engine_id = opt.engine_id, .token = env.token};
        MessageMac mac{};
        if (!env.control_token.empty()) {
          mac = status_mac(message_mac_key(env.control_token), busy_status);
          busy_status.mac = mac;
        }
        wire::encode_status(b, busy_status);
        session.put(keys::job_status(env.job_id), wire::bytes_of(b), keys::kStatusQos);
      } catch (const std::exception& e) {
        log("rejected a pushed job while busy: %s%s", e.what());
      }
      return;
    }
    std::lock_guard lock(inbox_mu);
    inbox.push_back(std::move(payload));
  });
  // Alive last: whoever sees the token can at once query the announcement and push a job
  // (declarations reach a peer in the order they were made). Declared before them, a push
  // or an announcement query could come before the subscriber or the queryable existed.
  z::LivelinessToken token = session.declare_liveliness_token(engine_key);
  log("engine %s serving (data %s)", opt.engine_id, opt.data_dir);

  constexpr long kWorkReplyTimeoutMs = 5000;
  auto next_poll = Clock::now();
  std::string last_refusal;  // the service's last reason to refuse work, logged once
  std::vector<std::string> finished_over_fabric;
  while (!stop.load()) {
    std::optional<std::string> job;
    {
      std::lock_guard lock(inbox_mu);
      if (!inbox.empty()) {
        job = std::move(inbox.front());
        inbox.pop_front();
      }
    }
    if (!job && Clock::now() >= next_poll) {
      next_poll = Clock::now() + std::chrono::milliseconds(static_cast<long>(opt.poll_interval * 1000));
      try {
        // Read at every request: the service writes DATA/data-id when it starts, which may be
        // after this worker did.
        const std::string selector = keys::work_request_selector(opt.engine_id, secret, read_data_id(opt.data_dir));
        // Generous: a hand-out whose reply comes after the worker gave up stays assigned to
        // it until its next request re-queues it (proto/keys.md), and a loaded service can
        // take over a second to answer. With no service the get returns at once.
        for (const z::Reply& r : session.get(selector, std::chrono::milliseconds(kWorkReplyTimeoutMs))) {
          if (r.is_error) {
            // The service refuses work under this id (issue 27, finding 1: the id is bound to
            // another process's secret): say why once, not every poll.
            std::string why(r.payload.begin(), r.payload.end());
            if (why != last_refusal) log("work request refused: %s%s", why);
            last_refusal = std::move(why);
            continue;
          }
          last_refusal.clear();
          if (!r.payload.empty()) {
            job = std::string(r.payload.begin(), r.payload.end());
            break;
          }
        }
      } catch (const std::exception& e) {
        log("work request failed: %s%s", e.what());
      }
    }
    if (!job) {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
      continue;
    }
    busy = true;
    JobRun run(session, opt, stop, shelf, busy);
    run.run(*job);
    if (run.finished_over_fabric()) {
      // The next work request waits for the service to have fetched this result: asked
      // earlier, it could overtake the Finished status and find no result in DATA.
      finished_over_fabric.push_back(run.job_id());
      if (!shelf.wait_fetched(run.job_id(), std::chrono::seconds(60)))
        log("job %s: the service has not fetched its result in a minute; serving on%s", run.job_id());
    }
    busy = false;
    if (opt.once) break;
  }
  // A result the service has not fetched yet would be lost with this process (the job
  // would run again elsewhere): give it a minute.
  const auto give_up = Clock::now() + std::chrono::seconds(60);
  for (const std::string& id : finished_over_fabric)
    if (!shelf.wait_fetched(id, std::chrono::duration_cast<std::chrono::milliseconds>(give_up - Clock::now())))
      log("job %s: stopping before the service fetched its result%s", id);
  log("engine %s stopping", opt.engine_id);
  return 0;
}

}  // namespace frazil::worker
