#include "sha256.hpp"

#include <openssl/evp.h>
#include <unistd.h>

#include <stdexcept>
#include <vector>

namespace frazil::worker {

struct Sha256::Ctx {
  EVP_MD_CTX* md = nullptr;
};

Sha256::Sha256() : ctx_(std::make_unique<Ctx>()) {
  ctx_->md = EVP_MD_CTX_new();
  if (!ctx_->md || EVP_DigestInit_ex(ctx_->md, EVP_sha256(), nullptr) != 1)
    throw std::runtime_error("OpenSSL: cannot start a SHA-256");
}

Sha256::~Sha256() { EVP_MD_CTX_free(ctx_->md); }

void Sha256::update(std::span<const std::uint8_t> bytes) {
  if (EVP_DigestUpdate(ctx_->md, bytes.data(), bytes.size()) != 1) throw std::runtime_error("OpenSSL: SHA-256 update");
}

Digest Sha256::finish() {
  Digest d{};
  unsigned int n = 0;
  if (EVP_DigestFinal_ex(ctx_->md, d.data(), &n) != 1 || n != d.size()) throw std::runtime_error("OpenSSL: SHA-256 final");
  return d;
}

Digest sha256(std::span<const std::uint8_t> bytes) {
  Sha256 h;
  h.update(bytes);
  return h.finish();
}

std::string hex(const Digest& d) {
  static const char* digits = "0123456789abcdef";
  std::string out;
  out.reserve(2 * d.size());
  for (std::uint8_t b : d) {
    out.push_back(digits[b >> 4]);
    out.push_back(digits[b & 15]);
  }
  return out;
}

std::string sha256_hex_of_fd(int fd, std::uint64_t size) {
  Sha256 h;
  std::vector<std::uint8_t> buf(1 << 20);
  std::uint64_t off = 0;
  while (off < size) {
    const std::size_t want = static_cast<std::size_t>(std::min<std::uint64_t>(buf.size(), size - off));
    const ssize_t got = pread(fd, buf.data(), want, static_cast<off_t>(off));
    if (got <= 0) throw std::runtime_error("cannot read a file to hash it");
    h.update({buf.data(), static_cast<std::size_t>(got)});
    off += static_cast<std::uint64_t>(got);
  }
  return hex(h.finish());
}

}  // namespace frazil::worker
