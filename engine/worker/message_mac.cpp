#include "message_mac.hpp"

#include <openssl/evp.h>
#include <openssl/hmac.h>

#include <bit>
#include <cstring>
#include <stdexcept>
#include <vector>

namespace frazil::worker {

namespace {

constexpr std::string_view kMacKeyLabel = "frazil/v1/message-mac";

MessageMac hmac_sha256(std::string_view key, const std::vector<std::uint8_t>& data) {
  MessageMac out{};
  unsigned int len = 0;
  if (!HMAC(EVP_sha256(), key.data(), static_cast<int>(key.size()), data.data(), data.size(), out.data(), &len) ||
      len != out.size())
    throw std::runtime_error("HMAC-SHA256 failed (OpenSSL)");
  return out;
}

// The fixed layout of proto/keys.md, "Message MACs".
class MacInput {
 public:
  explicit MacInput(std::string_view ident) { bytes(ident.data(), ident.size()); }
  void str(std::string_view s) {
    u32(static_cast<std::uint32_t>(s.size()));
    bytes(s.data(), s.size());
  }
  void u8(std::uint8_t v) { out_.push_back(v); }
  void u32(std::uint32_t v) { little(v, 4); }
  void u64(std::uint64_t v) { little(v, 8); }
  void f64(double v) { u64(std::bit_cast<std::uint64_t>(v)); }
  const std::vector<std::uint8_t>& data() const { return out_; }

 private:
  void bytes(const char* p, std::size_t n) { out_.insert(out_.end(), p, p + n); }
  void little(std::uint64_t v, int n) {
    for (int i = 0; i < n; ++i, v >>= 8) out_.push_back(static_cast<std::uint8_t>(v & 0xff));
  }
  std::vector<std::uint8_t> out_;
};

}  // namespace

std::string message_mac_key(std::string_view control_token) {
  if (control_token.empty()) return "";
  const std::vector<std::uint8_t> label(kMacKeyLabel.begin(), kMacKeyLabel.end());
  const MessageMac k = hmac_sha256(control_token, label);
  return std::string(reinterpret_cast<const char*>(k.data()), k.size());
}

MessageMac status_mac(std::string_view key, const wire::StatusData& s) {
  MacInput in("FZJS");
  in.str(s.job_id);
  in.str(s.engine_id);
  in.str(s.token);
  in.u8(static_cast<std::uint8_t>(static_cast<std::int8_t>(s.state)));
  in.f64(s.progress);
  in.f64(s.eta_s);
  in.str(s.message);
  return hmac_sha256(key, in.data());
}

MessageMac stats_mac(std::string_view key, const wire::StatsData& s) {
  MacInput in("FZST");
  in.str(s.job_id);
  in.str(s.engine_id);
  in.str(s.token);
  in.u64(s.step);
  in.f64(s.time);
  in.u32(static_cast<std::uint32_t>(s.values.size()));
  for (const wire::Stat& v : s.values) {
    in.str(v.name);
    in.f64(v.value);
  }
  if (!s.impacts) {
    in.u8(0);
  } else {
    in.u8(1);
    for (auto field : {s.impacts->pair_speed, s.impacts->pair_restitution, s.impacts->wall_speed,
                       s.impacts->wall_restitution}) {
      in.u32(static_cast<std::uint32_t>(field.size()));
      for (std::uint64_t c : field) in.u64(c);
    }
  }
  return hmac_sha256(key, in.data());
}

}  // namespace frazil::worker
