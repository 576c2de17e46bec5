#pragma once
// SHA-256 of the files that travel over the fabric (proto/keys.md, "Files over the
// fabric"): the whole file's digest is in its offer, each chunk carries its own.
#include <array>
#include <cstdint>
#include <memory>
#include <span>
#include <string>

namespace frazil::worker {

using Digest = std::array<std::uint8_t, 32>;

// Incremental SHA-256 (OpenSSL's EVP interface).
class Sha256 {
 public:
  Sha256();
  ~Sha256();
  Sha256(const Sha256&) = delete;
  Sha256& operator=(const Sha256&) = delete;
  void update(std::span<const std::uint8_t> bytes);
  Digest finish();

 private:
  struct Ctx;
  std::unique_ptr<Ctx> ctx_;
};

Digest sha256(std::span<const std::uint8_t> bytes);
std::string hex(const Digest& d);
// The digest of the first `size` bytes of an open file (pread: the file offset is untouched).
std::string sha256_hex_of_fd(int fd, std::uint64_t size);

}  // namespace frazil::worker
