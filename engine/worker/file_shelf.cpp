#include "file_shelf.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <charconv>
#include <cstdio>
#include <vector>

#include <frazil/keys.hpp>
#include <nlohmann/json.hpp>

#include "sha256.hpp"

namespace frazil::worker {

namespace {

std::optional<std::uint64_t> number(const zenoh::Query& q, std::string_view name) {
  const auto v = q.parameter(name);
  if (!v || v->empty()) return std::nullopt;
  std::uint64_t out = 0;
  const auto [end, ec] = std::from_chars(v->data(), v->data() + v->size(), out);
  if (ec != std::errc() || end != v->data() + v->size()) return std::nullopt;
  return out;
}

}  // namespace

FileShelf::FileShelf(const zenoh::Session& session, std::string engine_id, std::string data_dir)
    : session_(session), engine_id_(std::move(engine_id)), data_dir_(std::move(data_dir)) {
  // Only the service role may query this key (the fabric's access control); the job id
  // named in the query must still match the offer's.
  queryable_ = session_.declare_queryable(keys::engine_files(engine_id_), [this](const zenoh::Query& q) { serve(q); });
  thread_ = std::thread([this] { loop(); });
}

FileShelf::~FileShelf() {
  {
    std::lock_guard lock(mu_);
    stop_ = true;
  }
  cv_.notify_all();
  thread_.join();
  queryable_ = {};
  for (auto& [seq, o] : offers_)
    if (o.fd >= 0) close(o.fd);
  for (int fd : to_close_) close(fd);
}

void FileShelf::offer(const std::string& job_id, const std::string& token, const std::string& name) {
  const std::string path = data_dir_ + "/jobs/" + job_id + "/" + name;
  const int fd = open(path.c_str(), O_RDONLY | O_CLOEXEC | O_NOFOLLOW);
  struct stat st{};
  if (fd < 0 || fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    if (fd >= 0) close(fd);
    std::fprintf(stderr, "[frazil-worker] job %s: cannot offer %s\n", job_id.c_str(), name.c_str());
    return;
  }
  {
    std::lock_guard lock(mu_);
    const std::uint64_t seq = next_seq_++;
    offers_[seq] = Offer{job_id, token, name, "", fd, static_cast<std::uint64_t>(st.st_size), 0, false};
    to_announce_.push_back(seq);
    evict_locked();
  }
  cv_.notify_all();
}

void FileShelf::evict_locked() {
  std::map<std::pair<std::string, std::string>, std::size_t> versions;
  // Newest first: a (job, file) keeps its kVersionsPerFile newest offers, the shelf its
  // kMostOffers newest; never one still waiting to be announced.
  std::size_t kept = 0;
  for (auto it = offers_.rbegin(); it != offers_.rend();) {
    Offer& o = it->second;
    const bool waiting = !o.announced;
    const bool keep = waiting || (++versions[{o.job_id, o.name}] <= kVersionsPerFile && kept < kMostOffers);
    if (keep) {
      ++kept;
      ++it;
      continue;
    }
    to_close_.push_back(o.fd);
    it = std::make_reverse_iterator(offers_.erase(std::next(it).base()));
  }
}

void FileShelf::loop() {
  std::unique_lock lock(mu_);
  while (true) {
    cv_.wait(lock, [&] { return stop_ || !to_announce_.empty() || !to_close_.empty(); });
    if (!to_close_.empty()) {
      std::vector<int> fds;
      fds.swap(to_close_);
      lock.unlock();
      for (int fd : fds) close(fd);
      lock.lock();
      continue;
    }
    if (to_announce_.empty()) return;  // stopping, nothing left
    const std::uint64_t seq = to_announce_.front();
    to_announce_.pop_front();
    busy_ = true;
    lock.unlock();
    try {
      announce(seq);
    } catch (const std::exception& e) {
      std::fprintf(stderr, "[frazil-worker] offer %llu: %s\n", static_cast<unsigned long long>(seq), e.what());
    }
    lock.lock();
    busy_ = false;
    cv_.notify_all();
  }
}

void FileShelf::announce(std::uint64_t seq) {
  Offer o;
  {
    std::lock_guard lock(mu_);
    auto it = offers_.find(seq);
    if (it == offers_.end()) return;
    o = it->second;
  }
  const std::string digest = sha256_hex_of_fd(o.fd, o.size);
  {
    std::lock_guard lock(mu_);
    auto it = offers_.find(seq);
    if (it == offers_.end()) return;
    it->second.sha256 = digest;
    it->second.announced = true;
  }
  const nlohmann::json doc = {{"schema_version", 1}, {"job_id", o.job_id}, {"engine_id", engine_id_},
                              {"token", o.token},    {"name", o.name},     {"size", o.size},
                              {"sha256", digest},    {"seq", seq}};
  session_.put(keys::job_files(o.job_id), zenoh::as_bytes(doc.dump()), keys::kFilesQos);
}

void FileShelf::flush() {
  std::unique_lock lock(mu_);
  cv_.wait(lock, [&] { return to_announce_.empty() && !busy_; });
}

bool FileShelf::wait_fetched(const std::string& job_id, std::chrono::milliseconds timeout) {
  std::unique_lock lock(mu_);
  return cv_.wait_for(lock, timeout, [&] {
    // Per file: is its newest offer read to the end?
    std::map<std::pair<std::string, std::string>, bool> newest_done;
    for (const auto& [seq, o] : offers_)
      if (job_id.empty() || o.job_id == job_id) newest_done[{o.job_id, o.name}] = o.announced && o.served_to >= o.size;
    for (const auto& [name, done] : newest_done)
      if (!done) return false;
    return true;
  });
}

void FileShelf::serve(const zenoh::Query& q) {
  const auto job = q.parameter("job");
  const auto seq = number(q, "seq"), offset = number(q, "offset"), length = number(q, "length");
  if (!job || !seq || !offset || !length || *length == 0 || *length > kMaxChunk) {
    q.reply_err("want job=ID;seq=N;offset=BYTES;length=BYTES (at most 4 MiB)");
    return;
  }
  // One lock for the lookup and the read: eviction closes descriptors under it, and a
  // chunk (at most 4 MiB, from the page cache) takes well under a millisecond.
  std::vector<std::uint8_t> out;
  std::uint64_t n = 0, got = 0;
  {
    std::lock_guard lock(mu_);
    auto it = offers_.find(*seq);
    if (it == offers_.end() || it->second.job_id != *job || !it->second.announced) {
      q.reply_err("no such offer (superseded or never made)");
      return;
    }
    Offer& o = it->second;
    if (*offset > o.size) {
      q.reply_err("offset past the end of the file");
      return;
    }
    n = std::min(*length, o.size - *offset);
    out.resize(32 + n);
    while (got < n) {
      const ssize_t r = pread(o.fd, out.data() + 32 + got, n - got, static_cast<off_t>(*offset + got));
      if (r <= 0) break;
      got += static_cast<std::uint64_t>(r);
    }
    if (got == n) o.served_to = std::max(o.served_to, *offset + n);
  }
  if (got != n) {
    q.reply_err("cannot read the offered file");
    return;
  }
  const Digest d = sha256({out.data() + 32, n});
  std::copy(d.begin(), d.end(), out.begin());
  q.reply(out);
  cv_.notify_all();
}

}  // namespace frazil::worker
