// RAII C++ wrapper over the frazil_zenoh C ABI (zenoh_c_abi.h). Link frazil::zenoh.
//
// Every failure throws frazil::zenoh::Error with the Rust side's message. Handles are
// move-only and release their entity in the destructor; when a Subscriber or Queryable
// destructor returns, its callback is not running and never runs again, so the callback
// may capture references to objects that outlive the handle. Never destroy a handle from
// inside its own callback (it would wait for itself).
//
// Callbacks run on Zenoh's threads, possibly concurrently. An exception escaping a
// callback is caught here (it must not unwind into Rust) and reported on stderr.
#pragma once

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <functional>
#include <memory>
#include <optional>
#include <span>
#include <stdexcept>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include <frazil/keys.hpp>
#include <frazil/zenoh_c_abi.h>

namespace frazil::zenoh {

class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

using Bytes = std::span<const std::uint8_t>;

inline Bytes as_bytes(std::string_view s) { return {reinterpret_cast<const std::uint8_t*>(s.data()), s.size()}; }
inline std::string_view as_string(Bytes b) { return {reinterpret_cast<const char*>(b.data()), b.size()}; }

namespace detail {

inline void check(int rc, const char* what) {
  if (rc != 0) throw Error(std::string(what) + " failed: " + fz_last_error());
}

// Owns one C handle; Free is the C release function.
template <class T, void (*Free)(T*)>
class Handle {
 public:
  Handle() = default;
  explicit Handle(T* p) : p_(p) {}
  Handle(Handle&& o) noexcept : p_(std::exchange(o.p_, nullptr)) {}
  Handle& operator=(Handle&& o) noexcept {
    if (this != &o) {
      reset();
      p_ = std::exchange(o.p_, nullptr);
    }
    return *this;
  }
  Handle(const Handle&) = delete;
  Handle& operator=(const Handle&) = delete;
  ~Handle() { reset(); }
  void reset() {
    if (p_) Free(std::exchange(p_, nullptr));
  }
  T* get() const { return p_; }
  explicit operator bool() const { return p_ != nullptr; }

 private:
  T* p_ = nullptr;
};

template <class F>
void drop_fn(void* ctx) {
  delete static_cast<F*>(ctx);
}

inline void report(const char* where, const char* what) {
  std::fprintf(stderr, "frazil::zenoh: exception escaped a %s callback: %s\n", where, what);
}

}  // namespace detail

// A received sample; the views are valid only during the callback.
struct Sample {
  std::string_view key;
  Bytes payload;
};

// A query being answered; valid only during the queryable callback.
class Query {
 public:
  explicit Query(const fz_query* q) : q_(q) {}
  std::string_view key() const {
    std::size_t n = 0;
    const char* p = fz_query_key(q_, &n);
    return {p, n};
  }
  // Selector parameters, e.g. "engine_id=e1".
  std::string_view parameters() const {
    std::size_t n = 0;
    const char* p = fz_query_parameters(q_, &n);
    return {p, n};
  }
  // The value of one parameter ("a=1;b=2" syntax), if present.
  std::optional<std::string_view> parameter(std::string_view name) const {
    std::string_view ps = parameters();
    while (!ps.empty()) {
      std::size_t end = ps.find(';');
      std::string_view kv = ps.substr(0, end);
      std::size_t eq = kv.find('=');
      if (kv.substr(0, eq) == name) return eq == std::string_view::npos ? std::string_view() : kv.substr(eq + 1);
      if (end == std::string_view::npos) break;
      ps.remove_prefix(end + 1);
    }
    return std::nullopt;
  }
  std::optional<Bytes> payload() const {
    std::size_t n = 0;
    const std::uint8_t* p = fz_query_payload(q_, &n);
    if (!p) return std::nullopt;
    return Bytes(p, n);
  }
  // Reply on the query's own key (key empty) or on a key it matches.
  void reply(Bytes data, const std::string& key = {}) const {
    detail::check(fz_query_reply(q_, key.empty() ? nullptr : key.c_str(), data.data(), data.size()),
                  "fz_query_reply");
  }
  void reply_err(std::string_view message) const {
    detail::check(fz_query_reply_err(q_, as_bytes(message).data(), message.size()), "fz_query_reply_err");
  }

 private:
  const fz_query* q_;
};

struct Reply {
  std::string key;
  std::vector<std::uint8_t> payload;
  bool is_error = false;
};

// Congestion control, priority and express of a publisher or a one-shot put; each key's
// own are in keys.hpp (proto/keys.md, "QoS").
using PublisherOptions = keys::Qos;

class Publisher {
 public:
  Publisher() = default;
  void put(Bytes data) const { detail::check(fz_publisher_put(h_.get(), data.data(), data.size()), "put"); }
  explicit operator bool() const { return bool(h_); }

 private:
  friend class Session;
  explicit Publisher(fz_publisher* p) : h_(p) {}
  detail::Handle<fz_publisher, fz_publisher_undeclare> h_;
};

class Subscriber {
 public:
  using Callback = std::function<void(const Sample&)>;
  Subscriber() = default;
  explicit operator bool() const { return bool(h_); }

 private:
  friend class Session;
  explicit Subscriber(fz_subscriber* p) : h_(p) {}
  detail::Handle<fz_subscriber, fz_subscriber_undeclare> h_;
};

class Queryable {
 public:
  using Callback = std::function<void(const Query&)>;
  Queryable() = default;
  explicit operator bool() const { return bool(h_); }

 private:
  friend class Session;
  explicit Queryable(fz_queryable* p) : h_(p) {}
  detail::Handle<fz_queryable, fz_queryable_undeclare> h_;
};

class LivelinessToken {
 public:
  LivelinessToken() = default;
  explicit operator bool() const { return bool(h_); }

 private:
  friend class Session;
  explicit LivelinessToken(fz_token* p) : h_(p) {}
  detail::Handle<fz_token, fz_liveliness_undeclare> h_;
};

// A Zenoh configuration for a peer on explicit endpoints with multicast scouting off:
// what the engine uses in tests and in docker-compose, where discovery must not depend
// on multicast.
inline std::string peer_config(const std::vector<std::string>& listen, const std::vector<std::string>& connect) {
  auto list = [](const std::vector<std::string>& v) {
    std::string s = "[";
    for (std::size_t i = 0; i < v.size(); ++i) s += (i ? ",'" : "'") + v[i] + "'";
    return s + "]";
  };
  return "{mode:'peer',listen:{endpoints:" + list(listen) + "},connect:{endpoints:" + list(connect) +
         "},scouting:{multicast:{enabled:false}}}";
}

// Sends Zenoh's own log (link losses, reconnects, refused handshakes) to stderr at RUST_LOG's
// level if set, else at `fallback_level`; once per process, before the first session.
inline void init_log(const char* fallback_level) { detail::check(fz_init_log(fallback_level), "fz_init_log"); }

class Session {
 public:
  // json5: a Zenoh configuration (see peer_config); empty = Zenoh defaults.
  static Session open(const std::string& json5) {
    fz_session* s = nullptr;
    detail::check(fz_session_open(json5.c_str(), &s), "fz_session_open");
    return Session(s);
  }

  Session() = default;
  explicit operator bool() const { return bool(h_); }
  // Closes now (the destructor also does); entities declared on it become inert.
  void close() { h_.reset(); }

  std::string zid() const {
    char buf[64];
    detail::check(fz_session_zid(h_.get(), buf, sizeof buf), "fz_session_zid");
    return buf;
  }

  // The key's QoS from keys.hpp (the default blocks: lossless, priority 5).
  void put(const std::string& key, Bytes data, const PublisherOptions& o = {}) const {
    fz_publisher_options c{o.congestion_block ? 1 : 0, o.priority, o.express ? 1 : 0};
    detail::check(fz_put(h_.get(), key.c_str(), data.data(), data.size(), &c), "fz_put");
  }

  Publisher declare_publisher(const std::string& key, const PublisherOptions& o = {}) const {
    fz_publisher_options c{o.congestion_block ? 1 : 0, o.priority, o.express ? 1 : 0};
    fz_publisher* p = nullptr;
    detail::check(fz_publisher_declare(h_.get(), key.c_str(), &c, &p), "fz_publisher_declare");
    return Publisher(p);
  }

  Subscriber declare_subscriber(const std::string& key, Subscriber::Callback cb) const {
    using F = Subscriber::Callback;
    auto* ctx = new F(std::move(cb));  // owned by the Rust side from here on (drop_fn frees it)
    fz_subscriber* p = nullptr;
    detail::check(fz_subscriber_declare(h_.get(), key.c_str(), &on_sample, ctx, &detail::drop_fn<F>, &p),
                  "fz_subscriber_declare");
    return Subscriber(p);
  }

  Queryable declare_queryable(const std::string& key, Queryable::Callback cb, bool complete = false) const {
    using F = Queryable::Callback;
    auto* ctx = new F(std::move(cb));
    fz_queryable* p = nullptr;
    detail::check(fz_queryable_declare(h_.get(), key.c_str(), complete ? 1 : 0, &on_query, ctx,
                                       &detail::drop_fn<F>, &p),
                  "fz_queryable_declare");
    return Queryable(p);
  }

  LivelinessToken declare_liveliness_token(const std::string& key) const {
    fz_token* t = nullptr;
    detail::check(fz_liveliness_declare(h_.get(), key.c_str(), &t), "fz_liveliness_declare");
    return LivelinessToken(t);
  }

  // Blocks until every replier answered or the timeout passed.
  // selector: "key" or "key?name=value;..."; no payload unless one is given.
  std::vector<Reply> get(const std::string& selector, std::chrono::milliseconds timeout,
                         std::optional<Bytes> payload = std::nullopt) const {
    static const std::uint8_t empty = 0;  // non-NULL pointer: "a payload of 0 bytes"
    const std::uint8_t* p = payload ? (payload->empty() ? &empty : payload->data()) : nullptr;
    fz_replies* r = nullptr;
    detail::check(fz_get(h_.get(), selector.c_str(), p, payload ? payload->size() : 0, timeout_ms(timeout), &r),
                  "fz_get");
    return take(r);
  }

  // The live liveliness tokens matching key_expr (their keys in Reply::key).
  std::vector<Reply> liveliness_get(const std::string& key_expr, std::chrono::milliseconds timeout) const {
    fz_replies* r = nullptr;
    detail::check(fz_liveliness_get(h_.get(), key_expr.c_str(), timeout_ms(timeout), &r), "fz_liveliness_get");
    return take(r);
  }

  const fz_session* raw() const { return h_.get(); }

 private:
  explicit Session(fz_session* s) : h_(s) {}

  static std::uint32_t timeout_ms(std::chrono::milliseconds t) {
    return static_cast<std::uint32_t>(std::max<std::int64_t>(0, t.count()));
  }

  static std::vector<Reply> take(fz_replies* r) {
    detail::Handle<fz_replies, fz_replies_free> owner(r);
    std::vector<Reply> out(fz_replies_count(r));
    for (std::size_t i = 0; i < out.size(); ++i) {
      const char* k = nullptr;
      std::size_t kn = 0, n = 0;
      const std::uint8_t* d = nullptr;
      std::int32_t err = 0;
      detail::check(fz_replies_at(r, i, &k, &kn, &d, &n, &err), "fz_replies_at");
      out[i].key.assign(k, kn);
      out[i].payload.assign(d, d + n);
      out[i].is_error = err != 0;
    }
    return out;
  }

  static void on_sample(void* ctx, const char* key, std::size_t key_len, const std::uint8_t* data, std::size_t len) {
    try {
      (*static_cast<Subscriber::Callback*>(ctx))(Sample{{key, key_len}, {data, len}});
    } catch (const std::exception& e) {
      detail::report("subscriber", e.what());
    } catch (...) {
      detail::report("subscriber", "unknown exception");
    }
  }

  static void on_query(void* ctx, fz_query* q) {
    try {
      (*static_cast<Queryable::Callback*>(ctx))(Query(q));
    } catch (const std::exception& e) {
      detail::report("queryable", e.what());
    } catch (...) {
      detail::report("queryable", "unknown exception");
    }
  }

  detail::Handle<fz_session, fz_session_close> h_;
};

}  // namespace frazil::zenoh
