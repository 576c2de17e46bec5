#pragma once
// The MAC of a status and of a statistic (proto/keys.md, "Message MACs"; issue 27,
// finding 10). The assignment token travels in every message, so every viewer reads it:
// it names the assignment but cannot authenticate it. The MAC is an HMAC-SHA256 of the
// message's fields under a key derived from the assignment's control token, which only the
// service and this engine hold. The byte layout is the one of frazil_proto.codec
// (status_mac_input, stats_mac_input): strings as u32 length + bytes, numbers little-endian.
#include <array>
#include <cstdint>
#include <string>
#include <string_view>

#include <frazil/wire.hpp>

namespace frazil::worker {

using MessageMac = std::array<std::uint8_t, 32>;

// HMAC-SHA256(control_token, "frazil/v1/message-mac"); empty token: an empty key (no MACs).
std::string message_mac_key(std::string_view control_token);

MessageMac status_mac(std::string_view key, const wire::StatusData& s);
MessageMac stats_mac(std::string_view key, const wire::StatsData& s);

}  // namespace frazil::worker
