#pragma once
// The worker's outbound stream of one job: frames, statistics and status, encoded and put
// by a thread of its own so the time loop never waits for the network (proto/keys.md).
// Frames go through a bounded queue that drops the oldest frame when full (and counts the
// drops); statistics and status are never dropped.
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include <frazil/wire.hpp>
#include <frazil/zenoh.hpp>

#include "frazil/contact/impact_histogram.hpp"

namespace frazil {
class Simulation;
}

namespace frazil::worker {

// One frame, owned (the physics goes on while it waits to be sent). Rows in id order.
struct OwnedFrame {
  std::uint64_t step = 0;
  double time = 0;
  std::vector<std::uint32_t> ids;
  std::vector<float> radii, positions, velocities, angular_velocities;
  bool send_radii = false;
};

struct OwnedStats {
  std::uint64_t step = 0;
  double time = 0;
  std::vector<std::pair<std::string, double>> values;
  std::optional<ImpactCounts> impacts;  // the window's impact statistics (proto/impacts.json)
};

struct OwnedStatus {
  wire::v1::JobState state = wire::v1::JobState::Running;
  double progress = 0, eta_s = -1;
  std::string message;
};

// Who sends, and the token of the assignment (the work reply's): carried by every message.
// mac_key (message_mac_key of the control token) signs every status and statistic: the
// token is readable by every viewer (issue 27, finding 10). Empty: no MACs.
struct Assignment {
  std::string engine_id;
  std::string token;
  std::string mac_key;
};

class FramePublisher {
 public:
  // Declares the job's frames, stats and status publishers with the QoS of proto/keys.md
  // and its latest_frame queryable, and starts the sending thread.
  FramePublisher(const zenoh::Session& session, std::string job_id, Assignment assignment = {},
                 std::size_t max_queued_frames = 4);
  ~FramePublisher();  // sends what is queued, then stops
  FramePublisher(const FramePublisher&) = delete;
  FramePublisher& operator=(const FramePublisher&) = delete;

  void frame(std::shared_ptr<const OwnedFrame> f);
  void stats(OwnedStats s);
  void status(OwnedStatus s);
  // Called (on the caller's thread) just before a final status (finished, failed,
  // cancelled) is queued: whoever sees that status may at once hand its worker the next
  // job, so the worker must be ready for it by then.
  void on_final(std::function<void()> f) { on_final_ = std::move(f); }
  // Blocks until everything queued so far has been put (used before a final status).
  void flush();

  std::uint64_t frames_sent() const;
  std::uint64_t frames_dropped() const;
  double busy_seconds() const;  // time the sending thread spent encoding and putting

 private:
  void loop();
  void put_frame(const OwnedFrame& f, bool with_radii);

  std::string job_id_;
  Assignment assignment_;
  zenoh::Publisher frames_pub_, stats_pub_, status_pub_;
  zenoh::Queryable latest_q_;
  std::size_t max_frames_;

  mutable std::mutex mu_;
  std::condition_variable cv_, idle_cv_;
  std::deque<std::shared_ptr<const OwnedFrame>> frames_;
  std::deque<OwnedStats> stats_;
  std::deque<OwnedStatus> status_;
  std::shared_ptr<const OwnedFrame> latest_;  // for latest_frame gets (radii always kept)
  std::uint64_t sent_ = 0, dropped_ = 0;
  double busy_s_ = 0;
  bool busy_ = false, done_ = false;
  flatbuffers::FlatBufferBuilder frame_builder_{1 << 20}, small_builder_{4096};
  std::function<void()> on_final_;
  std::thread thread_;
};

// The frame of a simulation now, positions and velocities as float32 (proto/v1/frame.fbs).
std::shared_ptr<OwnedFrame> capture_frame(const Simulation& sim, bool send_radii);

}  // namespace frazil::worker
