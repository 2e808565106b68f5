// The WebSocket side of the network layer over real loopback connections: messages to the
// service and its replies, the message size limit (close 1009), event broadcast to 50 clients
// from several publishing threads, and closing every session on stop (1001).
#include "net_client.h"
#include "net_fixture.h"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <memory>
#include <thread>
#include <vector>

namespace fdtune::server::test {
namespace {

using nlohmann::json;

TEST(NetWebSocket, TextMessagesReachTheServiceAndRepliesComeBack) {
  RunningServer s(small_limits());
  WsClient ws(s.port(), {});
  ASSERT_TRUE(ws.open()) << ws.error.message();
  EXPECT_EQ(ws.handshake.result_int(), 101);
  EXPECT_EQ(ws.handshake[http::field::server], "fdtune");
  // permessage-deflate is never negotiated.
  EXPECT_TRUE(ws.handshake[http::field::sec_websocket_extensions].empty());
  for (int i = 0; i < 3; ++i) {
    ASSERT_FALSE(ws.send("message " + std::to_string(i)));
    const auto reply = ws.receive();
    ASSERT_TRUE(reply) << ws.error.message();
    EXPECT_EQ(json::parse(*reply), (json{{"type", "echo"}, {"text", "message " + std::to_string(i)}}));
  }
  ws.close();
}

TEST(NetWebSocket, UpgradeElsewhereIs404) {
  RunningServer s(small_limits());
  WsClient ws(s.port(), {.target = "/api/v1/other"});
  EXPECT_FALSE(ws.open());
  EXPECT_EQ(ws.handshake.result_int(), 404);
}

TEST(NetWebSocket, OversizeMessageIsClosedWith1009AndOthersGoOn) {
  RunningServer s(small_limits());  // ws_message_max 1024
  WsClient other(s.port(), {});
  ASSERT_TRUE(other.open());
  WsClient ws(s.port(), {});
  ASSERT_TRUE(ws.open()) << ws.error.message();
  ASSERT_FALSE(ws.send(std::string(1024, 'a')));  // at the limit: served
  ASSERT_TRUE(ws.receive()) << ws.error.message();
  // Just over the limit: the whole frame is read at once, so the close frame is not lost to a reset
  // (Boost 1.74's teardown reads one more chunk before it closes the socket).
  ws.send(std::string(1500, 'b'));
  const auto reply = ws.receive();
  EXPECT_FALSE(reply);
  EXPECT_EQ(ws.error, websocket::error::closed) << ws.error.message();
  EXPECT_EQ(ws.close_code(), 1009);
  ASSERT_FALSE(other.send("still here"));
  const auto still = other.receive();
  ASSERT_TRUE(still) << other.error.message();
  EXPECT_EQ(json::parse(*still).at("text"), "still here");
}

// 50 clients subscribe; 4 threads publish 25 events each at once. Every client receives all 100,
// each thread's events in the order published.
TEST(NetWebSocket, FiftyClientsReceiveEveryBroadcastEvent) {
  NetConfig config = small_limits();
  config.io_threads = 4;
  RunningServer s(config);
  constexpr int kClients = 50, kThreads = 4, kEvents = 25;
  std::vector<std::unique_ptr<WsClient>> clients;
  for (int i = 0; i < kClients; ++i) {
    clients.push_back(std::make_unique<WsClient>(s.port(), WsClient::Options{}));
    ASSERT_TRUE(clients.back()->open()) << i << ": " << clients.back()->error.message();
    ASSERT_FALSE(clients.back()->send("subscribe"));
    const auto ack = clients.back()->receive();
    ASSERT_TRUE(ack);
    ASSERT_EQ(json::parse(*ack).at("type"), "subscribed");
  }
  std::vector<std::thread> publishers;
  for (int t = 0; t < kThreads; ++t)
    publishers.emplace_back([&, t] {
      for (int e = 0; e < kEvents; ++e)
        s.service.events().publish("job:" + std::to_string(t), json{{"type", "progress"}, {"thread", t}, {"n", e}}.dump());
    });
  for (auto& p : publishers) p.join();
  for (int i = 0; i < kClients; ++i) {
    std::vector<int> next(kThreads, 0);
    for (int k = 0; k < kThreads * kEvents; ++k) {
      const auto message = clients[i]->receive();
      ASSERT_TRUE(message) << "client " << i << " event " << k << ": " << clients[i]->error.message();
      const json event = json::parse(*message);
      const int t = event.at("thread");
      EXPECT_EQ(event.at("topic"), "job:" + std::to_string(t));
      EXPECT_EQ(event.at("n"), next[t]) << "client " << i;
      ++next[t];
    }
    EXPECT_EQ(next, std::vector<int>(kThreads, kEvents)) << "client " << i;
  }
}

TEST(NetWebSocket, ClosedClientsAreUnsubscribed) {
  RunningServer s(small_limits());
  {
    WsClient ws(s.port(), {});
    ASSERT_TRUE(ws.open());
    ASSERT_FALSE(ws.send("subscribe"));
    ASSERT_TRUE(ws.receive());
    ws.close();
  }
  WsClient live(s.port(), {});
  ASSERT_TRUE(live.open());
  ASSERT_FALSE(live.send("subscribe"));
  ASSERT_TRUE(live.receive());
  // Publishing reaches the live client; the closed one is gone (no crash, nothing queued for it).
  for (int i = 0; i < 20; ++i) s.service.events().publish("jobs", json{{"n", i}}.dump());
  for (int i = 0; i < 20; ++i) {
    const auto m = live.receive();
    ASSERT_TRUE(m) << live.error.message();
    EXPECT_EQ(json::parse(*m).at("n"), i);
  }
}

TEST(NetWebSocket, StopClosesSessionsWith1001) {
  auto s = std::make_unique<RunningServer>(small_limits());
  WsClient ws(s->port(), {});
  ASSERT_TRUE(ws.open());
  Connection idle(s->port());
  ASSERT_TRUE(idle.request(make_request(http::verb::get, "/", s->port())));
  const auto t0 = std::chrono::steady_clock::now();
  std::thread stopper([&] { s->server.stop(); });
  const auto m = ws.receive();
  EXPECT_FALSE(m);
  EXPECT_EQ(ws.error, websocket::error::closed) << ws.error.message();
  EXPECT_EQ(ws.close_code(), 1001);
  EXPECT_TRUE(idle.closed_by_peer(3000ms));
  stopper.join();
  EXPECT_LT(std::chrono::steady_clock::now() - t0, 2500ms);
  Connection refused(s->port(), 1000ms);
  EXPECT_TRUE(refused.error);  // nothing listens any more
}

}  // namespace
}  // namespace fdtune::server::test
