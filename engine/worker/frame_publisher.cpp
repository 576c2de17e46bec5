#include "frame_publisher.hpp"

#include <chrono>
#include <cstdio>

#include <frazil/keys.hpp>

#include "message_mac.hpp"

#include "frazil/simulation.hpp"

namespace frazil::worker {

namespace z = frazil::zenoh;

FramePublisher::FramePublisher(const z::Session& session, std::string job_id, Assignment assignment,
                               std::size_t max_queued_frames)
    : job_id_(std::move(job_id)), assignment_(std::move(assignment)), max_frames_(std::max<std::size_t>(1, max_queued_frames)) {
  // QoS per proto/keys.md: frames drop under congestion, stats and status block;
  // status is express so a final state is seen at once.
  frames_pub_ = session.declare_publisher(keys::job_frames(job_id_), keys::kFramesQos);
  stats_pub_ = session.declare_publisher(keys::job_stats(job_id_), keys::kStatsQos);
  status_pub_ = session.declare_publisher(keys::job_status(job_id_), keys::kStatusQos);
  latest_q_ = session.declare_queryable(keys::job_latest_frame(job_id_), [this](const z::Query& q) {
    std::shared_ptr<const OwnedFrame> f;
    {
      std::lock_guard lock(mu_);
      f = latest_;
    }
    if (!f) {
      q.reply_err("no frame yet");
      return;
    }
    flatbuffers::FlatBufferBuilder b(f->positions.size() * 8 + 4096);
    wire::encode_frame(b, {.job_id = job_id_, .step = f->step, .time = f->time, .ids = f->ids,
                           .radii = std::span<const float>(f->radii), .positions = f->positions,
                           .velocities = f->velocities,
                           .angular_velocities = f->angular_velocities.empty()
                                                     ? std::nullopt
                                                     : std::optional<std::span<const float>>(f->angular_velocities),
                           .engine_id = assignment_.engine_id, .token = assignment_.token});
    q.reply(wire::bytes_of(b));
  });
  thread_ = std::thread([this] { loop(); });
}

FramePublisher::~FramePublisher() {
  latest_q_ = z::Queryable{};  // no query may run into the members being destroyed
  {
    std::lock_guard lock(mu_);
    done_ = true;
  }
  cv_.notify_all();
  if (thread_.joinable()) thread_.join();
}

void FramePublisher::frame(std::shared_ptr<const OwnedFrame> f) {
  {
    std::lock_guard lock(mu_);
    latest_ = f;
    frames_.push_back(std::move(f));
    while (frames_.size() > max_frames_) {
      // The oldest frame is worth least: drop it, but never lose the radii it carried.
      const bool radii = frames_.front()->send_radii;
      frames_.pop_front();
      ++dropped_;
      if (radii && !frames_.empty() && !frames_.front()->send_radii) {
        auto copy = std::make_shared<OwnedFrame>(*frames_.front());
        copy->send_radii = true;
        frames_.front() = std::move(copy);
      }
    }
  }
  cv_.notify_one();
}

void FramePublisher::stats(OwnedStats s) {
  {
    std::lock_guard lock(mu_);
    stats_.push_back(std::move(s));
  }
  cv_.notify_one();
}

void FramePublisher::status(OwnedStatus s) {
  using wire::v1::JobState;
  if (on_final_ && (s.state == JobState::Finished || s.state == JobState::Failed || s.state == JobState::Cancelled))
    on_final_();
  {
    std::lock_guard lock(mu_);
    status_.push_back(std::move(s));
  }
  cv_.notify_one();
}

void FramePublisher::flush() {
  std::unique_lock lock(mu_);
  idle_cv_.wait(lock, [&] { return frames_.empty() && stats_.empty() && status_.empty() && !busy_; });
}

std::uint64_t FramePublisher::frames_sent() const {
  std::lock_guard lock(mu_);
  return sent_;
}

double FramePublisher::busy_seconds() const {
  std::lock_guard lock(mu_);
  return busy_s_;
}

std::uint64_t FramePublisher::frames_dropped() const {
  std::lock_guard lock(mu_);
  return dropped_;
}

void FramePublisher::put_frame(const OwnedFrame& f, bool with_radii) {
  wire::encode_frame(frame_builder_,
                     {.job_id = job_id_, .step = f.step, .time = f.time, .ids = f.ids,
                      .radii = with_radii ? std::optional<std::span<const float>>(f.radii) : std::nullopt,
                      .positions = f.positions, .velocities = f.velocities,
                      .angular_velocities = f.angular_velocities.empty()
                                                ? std::nullopt
                                                : std::optional<std::span<const float>>(f.angular_velocities),
                      .engine_id = assignment_.engine_id, .token = assignment_.token});
  frames_pub_.put(wire::bytes_of(frame_builder_));
}

void FramePublisher::loop() {
  std::unique_lock lock(mu_);
  for (;;) {
    cv_.wait(lock, [&] { return done_ || !frames_.empty() || !stats_.empty() || !status_.empty(); });
    if (frames_.empty() && stats_.empty() && status_.empty()) {
      if (done_) return;
      continue;
    }
    busy_ = true;
    // Status first (small, and what a user waits for), then statistics, then one frame.
    std::deque<OwnedStatus> status;
    std::deque<OwnedStats> stats;
    status.swap(status_);
    stats.swap(stats_);
    std::shared_ptr<const OwnedFrame> frame;
    if (!frames_.empty()) {
      frame = std::move(frames_.front());
      frames_.pop_front();
    }
    lock.unlock();
    const auto t0 = std::chrono::steady_clock::now();
    try {
      for (const OwnedStatus& s : status) {
        wire::StatusData data{.job_id = job_id_, .state = s.state, .progress = s.progress, .eta_s = s.eta_s,
                              .message = s.message, .engine_id = assignment_.engine_id, .token = assignment_.token};
        MessageMac mac{};
        if (!assignment_.mac_key.empty()) {
          mac = status_mac(assignment_.mac_key, data);
          data.mac = mac;
        }
        wire::encode_status(small_builder_, data);
        status_pub_.put(wire::bytes_of(small_builder_));
      }
      for (const OwnedStats& s : stats) {
        std::vector<wire::Stat> values;
        values.reserve(s.values.size());
        for (const auto& [name, value] : s.values) values.push_back({name, value});
        std::optional<wire::ImpactData> impacts;
        if (s.impacts) {
          const ImpactCounts& c = *s.impacts;
          const int pair = static_cast<int>(ImpactKind::pair), wall = static_cast<int>(ImpactKind::wall);
          impacts = wire::ImpactData{c.speed[pair], c.restitution[pair], c.speed[wall], c.restitution[wall]};
        }
        wire::StatsData data{.job_id = job_id_, .step = s.step, .time = s.time, .values = values,
                             .engine_id = assignment_.engine_id, .token = assignment_.token, .impacts = impacts};
        MessageMac mac{};
        if (!assignment_.mac_key.empty()) {
          mac = stats_mac(assignment_.mac_key, data);
          data.mac = mac;
        }
        wire::encode_stats(small_builder_, data);
        stats_pub_.put(wire::bytes_of(small_builder_));
      }
      if (frame) put_frame(*frame, frame->send_radii);
    } catch (const std::exception& e) {
      // A put can fail while the network is away; the worker keeps computing.
      std::fprintf(stderr, "[frazil-worker] %s: publish failed: %s\n", job_id_.c_str(), e.what());
    }
    const double busy = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    lock.lock();
    busy_s_ += busy;
    if (frame) ++sent_;
    busy_ = false;
    if (frames_.empty() && stats_.empty() && status_.empty()) idle_cv_.notify_all();
  }
}

std::shared_ptr<OwnedFrame> capture_frame(const Simulation& sim, bool send_radii) {
  const ParticleState& s = sim.state();
  const std::size_t n = s.size();
  auto f = std::make_shared<OwnedFrame>();
  f->step = static_cast<std::uint64_t>(sim.step_index());
  f->time = sim.time();
  f->send_radii = send_radii;
  f->ids.resize(n);
  f->radii.resize(n);
  f->positions.resize(3 * n);
  f->velocities.resize(3 * n);
  f->angular_velocities.resize(3 * n);
  // Rows in id order, like the snapshots of result.h5.
  for (std::size_t i = 0; i < n; ++i) {
    const std::size_t k = s.id[i];
    f->ids[k] = static_cast<std::uint32_t>(k);
    f->radii[k] = static_cast<float>(s.radius[i]);
    f->positions[3 * k] = static_cast<float>(s.x[i]);
    f->positions[3 * k + 1] = static_cast<float>(s.y[i]);
    f->positions[3 * k + 2] = static_cast<float>(s.z[i]);
    f->velocities[3 * k] = static_cast<float>(s.vx[i]);
    f->velocities[3 * k + 1] = static_cast<float>(s.vy[i]);
    f->velocities[3 * k + 2] = static_cast<float>(s.vz[i]);
    f->angular_velocities[3 * k] = static_cast<float>(s.wx[i]);
    f->angular_velocities[3 * k + 1] = static_cast<float>(s.wy[i]);
    f->angular_velocities[3 * k + 2] = static_cast<float>(s.wz[i]);
  }
  return f;
}

}  // namespace frazil::worker
