#include "input_fetch.hpp"

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <regex>
#include <stdexcept>
#include <thread>

#include <frazil/keys.hpp>

#include "sha256.hpp"

namespace frazil::worker {

namespace fs = std::filesystem;

bool transferable_name(std::string_view name) {
  static const std::regex re(R"(^(job\.json|input\.h5|checkpoint\.h5|result\.h5|result\.xdmf|snapshots/step_[0-9]{12}\.h5)$)");
  return std::regex_match(name.begin(), name.end(), re);
}

namespace {

constexpr std::uint64_t kChunk = 1u << 20;
// A chunk is asked for again this many times, half a second apart, so a service restart
// (a few seconds) does not fail the job.
constexpr int kTries = 60;

std::vector<std::uint8_t> fetch_chunk(const zenoh::Session& session, const std::string& selector, std::uint64_t want,
                                      const std::string& what) {
  std::string last = "no reply (is the service reachable?)";
  for (int attempt = 0; attempt < kTries; ++attempt) {
    if (attempt) std::this_thread::sleep_for(std::chrono::milliseconds(500));
    try {
      for (const zenoh::Reply& r : session.get(selector, std::chrono::seconds(10))) {
        if (r.is_error) {
          last = std::string(r.payload.begin(), r.payload.end());
          continue;
        }
        if (r.payload.size() != 32 + want) {
          last = "a chunk of the wrong size";
          continue;
        }
        const Digest d = sha256({r.payload.data() + 32, r.payload.size() - 32});
        if (!std::equal(d.begin(), d.end(), r.payload.begin())) {
          last = "a chunk whose SHA-256 does not match";
          continue;
        }
        return {r.payload.begin() + 32, r.payload.end()};
      }
    } catch (const std::exception& e) {
      last = e.what();
    }
  }
  throw std::runtime_error("cannot fetch " + what + " from the service: " + last);
}

}  // namespace

void fetch_inputs(const zenoh::Session& session, const std::string& job_id, const std::string& engine_id,
                  const std::string& token, const std::vector<InputFile>& files, const std::string& dir) {
  for (const InputFile& f : files) {
    if (!transferable_name(f.name)) throw std::runtime_error("job envelope: '" + f.name + "' is not a file name of a job");
    const fs::path target = fs::path(dir) / f.name;
    fs::create_directories(target.parent_path());
    const fs::path part = target.string() + ".part";
    {
      std::ofstream out(part, std::ios::binary | std::ios::trunc);
      Sha256 whole;
      for (std::uint64_t off = 0; off < f.size; off += kChunk) {
        const std::uint64_t n = std::min(kChunk, f.size - off);
        const std::string selector = keys::job_inputs(job_id) + "?engine_id=" + keys::checked(engine_id) +
                                     ";token=" + token + ";name=" + f.name + ";offset=" + std::to_string(off) +
                                     ";length=" + std::to_string(n);
        const std::vector<std::uint8_t> body = fetch_chunk(session, selector, n, f.name);
        whole.update(body);
        out.write(reinterpret_cast<const char*>(body.data()), static_cast<std::streamsize>(body.size()));
      }
      out.close();
      if (!out) throw std::runtime_error("cannot write " + part.string());
      if (hex(whole.finish()) != f.sha256) {
        fs::remove(part);
        throw std::runtime_error("the fetched " + f.name + " does not match its SHA-256");
      }
    }
    fs::rename(part, target);
  }
}

}  // namespace frazil::worker
