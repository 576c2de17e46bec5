#pragma once
// The files a worker offers the service over the fabric (proto/keys.md, "Files over the
// fabric"). An offer holds the file open as it was when offered, so a checkpoint that is
// replaced by rename later still serves the bytes its digest names. The worker announces
// each offer on frazil/v1/jobs/{job}/files; the service fetches it in chunks, at its own
// pace, from the queryable frazil/v1/engines/{engine}/files. The time loop only opens the
// file; hashing and announcing happen on the shelf's thread.
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <frazil/zenoh.hpp>

namespace frazil::worker {

class FileShelf {
 public:
  FileShelf(const zenoh::Session& session, std::string engine_id, std::string data_dir);
  ~FileShelf();
  FileShelf(const FileShelf&) = delete;
  FileShelf& operator=(const FileShelf&) = delete;

  // Opens DATA/jobs/{job_id}/{name} now and queues its offer. A file that cannot be opened
  // is logged and skipped (the service then keeps what it had).
  void offer(const std::string& job_id, const std::string& token, const std::string& name);
  // Returns once every offer queued so far is on the fabric.
  void flush();
  // Waits until the service has read the newest offer of every file of job_id (of every
  // job, when job_id is empty) to its end (true), or timeout.
  bool wait_fetched(const std::string& job_id, std::chrono::milliseconds timeout);

  // At most this many bytes per chunk (the service asks for less).
  static constexpr std::uint64_t kMaxChunk = 4u << 20;
  // Offers kept per (job, file) and in all; older ones are closed (the service asks for the
  // newest, and a finished job's files are the most recent offers).
  static constexpr std::size_t kVersionsPerFile = 2, kMostOffers = 512;

 private:
  struct Offer {
    std::string job_id, token, name, sha256;
    int fd = -1;
    std::uint64_t size = 0, served_to = 0;
    bool announced = false;
  };

  void loop();
  void announce(std::uint64_t seq);
  void serve(const zenoh::Query& q);
  void evict_locked();

  const zenoh::Session& session_;
  std::string engine_id_, data_dir_;
  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::map<std::uint64_t, Offer> offers_;
  std::deque<std::uint64_t> to_announce_;
  // Descriptors of evicted offers, closed on the shelf's thread: closing the last reference
  // to a replaced 30 MB checkpoint frees its pages, which took milliseconds on the loop.
  std::vector<int> to_close_;
  std::uint64_t next_seq_ = 1;
  bool busy_ = false, stop_ = false;
  zenoh::Queryable queryable_;
  std::thread thread_;
};

}  // namespace frazil::worker
