// frazil::zenoh against real Zenoh sessions: two peers in this process on 127.0.0.1
// (explicit listen/connect, multicast scouting off).
#include <gtest/gtest.h>

#include <atomic>
#include <cerrno>
#include <chrono>
#include <csignal>
#include <cstdlib>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <unistd.h>

#include <frazil/zenoh.hpp>

#include "free_port.hpp"

namespace z = frazil::zenoh;
using namespace std::chrono_literals;

namespace {

template <class Pred>
bool wait_for(Pred pred, std::chrono::milliseconds timeout = 10s) {
  auto end = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < end) {
    if (pred()) return true;
    std::this_thread::sleep_for(10ms);
  }
  return pred();
}

class TwoPeers : public testing::Test {
 protected:
  void SetUp() override {
    const std::string ep = "tcp/127.0.0.1:" + std::to_string(frazil::test::free_tcp_port());
    a = z::Session::open(z::peer_config({ep}, {}));
    b = z::Session::open(z::peer_config({}, {ep}));
  }

  // Declarations travel in order on the link, so once b sees a token a declared after
  // its subscribers/queryables, b knows about those too.
  void sync_b_with_a() {
    auto token = a.declare_liveliness_token("test/sync/" + a.zid());
    ASSERT_TRUE(wait_for([&] { return !b.liveliness_get("test/sync/" + a.zid(), 1s).empty(); }));
  }

  z::Session a, b;
};

TEST_F(TwoPeers, PublishSubscribeInOrderAndIntact) {
  std::mutex m;
  std::vector<std::vector<std::uint8_t>> got;
  std::string key_seen;
  auto sub = a.declare_subscriber("test/data/**", [&](const z::Sample& s) {
    std::lock_guard lk(m);
    got.emplace_back(s.payload.begin(), s.payload.end());
    key_seen = s.key;
  });
  sync_b_with_a();

  auto pub = b.declare_publisher("test/data/x", {.congestion_block = true});
  std::vector<std::vector<std::uint8_t>> sent;
  for (int i = 0; i < 20; ++i) {
    // Sizes up to 3 MB: the size of a 100k-particle frame with positions only.
    std::vector<std::uint8_t> msg(i == 19 ? 3'000'000 : 1 + i * 1000);
    for (std::size_t k = 0; k < msg.size(); ++k) msg[k] = static_cast<std::uint8_t>(k * 7 + i);
    pub.put(msg);
    sent.push_back(std::move(msg));
  }
  ASSERT_TRUE(wait_for([&] { std::lock_guard lk(m); return got.size() == sent.size(); }));
  std::lock_guard lk(m);
  EXPECT_EQ(got, sent);
  EXPECT_EQ(key_seen, "test/data/x");
}

TEST_F(TwoPeers, QueryableRepliesToGet) {
  auto q = a.declare_queryable("test/q/**", [](const z::Query& query) {
    if (query.key() == "test/q/err") {
      query.reply_err("no such thing");
      return;
    }
    std::string body = "key=" + std::string(query.key()) +
                       " engine=" + std::string(query.parameter("engine_id").value_or("-"));
    if (auto p = query.payload()) body += " payload=" + std::string(z::as_string(*p));
    query.reply(z::as_bytes(body));
  });
  sync_b_with_a();

  auto r = b.get("test/q/one?engine_id=e1", 5s, z::as_bytes("hello"));
  ASSERT_EQ(r.size(), 1u);
  EXPECT_FALSE(r[0].is_error);
  EXPECT_EQ(r[0].key, "test/q/one");
  EXPECT_EQ(z::as_string(r[0].payload), "key=test/q/one engine=e1 payload=hello");

  auto none = b.get("test/q/two", 5s);
  ASSERT_EQ(none.size(), 1u);
  EXPECT_EQ(z::as_string(none[0].payload), "key=test/q/two engine=-");

  auto err = b.get("test/q/err", 5s);
  ASSERT_EQ(err.size(), 1u);
  EXPECT_TRUE(err[0].is_error);
  EXPECT_EQ(z::as_string(err[0].payload), "no such thing");
}

TEST_F(TwoPeers, GetWithoutQueryableTimesOutEmpty) {
  auto t0 = std::chrono::steady_clock::now();
  auto r = b.get("test/nobody/home", 300ms);
  EXPECT_TRUE(r.empty());
  EXPECT_LT(std::chrono::steady_clock::now() - t0, 5s);
}

TEST_F(TwoPeers, LivelinessTokenAppearsAndGoes) {
  {
    auto t = a.declare_liveliness_token("frazil/v1/engines/e-test");
    ASSERT_TRUE(wait_for([&] { return b.liveliness_get("frazil/v1/engines/*", 1s).size() == 1; }));
    EXPECT_EQ(b.liveliness_get("frazil/v1/engines/*", 1s).at(0).key, "frazil/v1/engines/e-test");
  }
  EXPECT_TRUE(wait_for([&] { return b.liveliness_get("frazil/v1/engines/*", 500ms).empty(); }));
}

TEST_F(TwoPeers, UndeclareWaitsForRunningCallback) {
  std::atomic<bool> started{false}, finished{false};
  auto sub = std::make_unique<z::Subscriber>(a.declare_subscriber("test/slow", [&](const z::Sample&) {
    started = true;
    std::this_thread::sleep_for(300ms);
    finished = true;
  }));
  sync_b_with_a();
  b.put("test/slow", z::as_bytes("x"));
  ASSERT_TRUE(wait_for([&] { return started.load(); }));
  sub.reset();  // must block until the callback returned
  EXPECT_TRUE(finished.load());
}

TEST(Zenoh, ErrorsCarryTheRustMessage) {
  try {
    z::Session::open("{mode:'peer', this is not json5");
    FAIL() << "expected an error";
  } catch (const z::Error& e) {
    EXPECT_NE(std::string(e.what()).find("fz_session_open"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("bad config"), std::string::npos) << e.what();
  }
  auto s = z::Session::open(z::peer_config({"tcp/127.0.0.1:" + std::to_string(frazil::test::free_tcp_port())}, {}));
  EXPECT_THROW(s.declare_publisher("bad//key"), z::Error);
  EXPECT_THROW(s.put("bad/*/wild?", z::as_bytes("x")), z::Error);
  EXPECT_FALSE(std::string(fz_last_error()).empty());
}

TEST(Zenoh, CallbackExceptionsDoNotCrash) {
  const std::string ep = "tcp/127.0.0.1:" + std::to_string(frazil::test::free_tcp_port());
  auto a = z::Session::open(z::peer_config({ep}, {}));
  std::atomic<int> calls{0};
  auto sub = a.declare_subscriber("test/throw", [&](const z::Sample&) {
    ++calls;
    throw std::runtime_error("boom (expected in this test)");
  });
  a.put("test/throw", z::as_bytes("1"));  // local delivery: same session
  a.put("test/throw", z::as_bytes("2"));
  EXPECT_TRUE(wait_for([&] { return calls.load() == 2; }));
}

// Writes to a pipe whose reader is closed: EPIPE if SIGPIPE is ignored, else the signal
// kills the process. The same happens to a Zenoh link written after its peer went away.
int write_to_closed_pipe() {
  int fd[2];
  if (pipe(fd) != 0) return -2;
  close(fd[0]);
  const bool epipe = write(fd[1], "x", 1) == -1 && errno == EPIPE;
  close(fd[1]);
  return epipe ? 0 : -3;
}

void on_pipe(int) {}

// A C++ host has no Rust start code to ignore SIGPIPE: the engine worker died of signal 13
// when the service side closed while a frame was being written (session.rs,
// ignore_sigpipe). Each case runs in a freshly executed process ("threadsafe" death tests
// re-run the binary), so the once-per-process setting is really made there.
TEST(ZenohDeathTest, OpeningASessionKeepsAWriteToAGoneLinkFromKillingTheProcess) {
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  EXPECT_EXIT(
      {
        std::signal(SIGPIPE, SIG_DFL);  // as in a process that never set it (exec keeps SIG_IGN)
        auto s = z::Session::open(z::peer_config({"tcp/127.0.0.1:" + std::to_string(frazil::test::free_tcp_port())}, {}));
        std::exit(write_to_closed_pipe() == 0 ? 0 : 1);
      },
      testing::ExitedWithCode(0), "");
}

TEST(ZenohDeathTest, AHandlerTheHostInstalledStaysInPlace) {
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  EXPECT_EXIT(
      {
        std::signal(SIGPIPE, on_pipe);
        auto s = z::Session::open(z::peer_config({"tcp/127.0.0.1:" + std::to_string(frazil::test::free_tcp_port())}, {}));
        std::exit(std::signal(SIGPIPE, SIG_DFL) == on_pipe ? 0 : 1);
      },
      testing::ExitedWithCode(0), "");
}

}  // namespace
