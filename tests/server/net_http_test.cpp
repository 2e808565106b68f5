// The HTTP side of the network layer over real loopback connections: keep-alive, pipelining,
// the header/body limits, malformed requests, idle and request timeouts (a slow client is dropped
// while others are served).
#include "net_client.h"
#include "net_fixture.h"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <poll.h>

#include <atomic>
#include <thread>

namespace fdtune::server::test {
namespace {

using nlohmann::json;

std::string target_of(const HttpResponse& res) { return json::parse(res.body()).at("target").get<std::string>(); }

TEST(NetHttp, KeepAliveServesSeveralRequestsOnOneConnection) {
  RunningServer s(small_limits());
  Connection c(s.port());
  ASSERT_FALSE(c.error) << c.error.message();
  std::string remote;
  for (int i = 0; i < 3; ++i) {
    auto res = c.request(make_request(http::verb::get, "/api/v1/echo/" + std::to_string(i), s.port()));
    ASSERT_TRUE(res) << c.error.message();
    EXPECT_EQ(res->result_int(), 200);
    EXPECT_TRUE(res->keep_alive());
    EXPECT_EQ((*res)[http::field::server], "fdtune");
    EXPECT_FALSE((*res)[http::field::date].empty());
    const json body = json::parse(res->body());
    EXPECT_EQ(body.at("target"), "/api/v1/echo/" + std::to_string(i));
    // The same peer (client port) every time: one connection.
    if (i == 0) remote = body.at("remote");
    EXPECT_EQ(body.at("remote"), remote);
  }
  EXPECT_EQ(s.service.requests.load(), 3);
}

TEST(NetHttp, ConnectionCloseAndHttp10EndTheConnection) {
  RunningServer s(small_limits());
  {
    Connection c(s.port());
    auto req = make_request(http::verb::get, "/a", s.port());
    req.keep_alive(false);
    auto res = c.request(req);
    ASSERT_TRUE(res);
    EXPECT_FALSE(res->keep_alive());
    EXPECT_TRUE(c.closed_by_peer(2000ms));
  }
  {
    Connection c(s.port());
    ASSERT_FALSE(c.write("GET /b HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n"));
    auto res = c.read();
    ASSERT_TRUE(res);
    EXPECT_EQ(res->result_int(), 200);
    EXPECT_TRUE(c.closed_by_peer(2000ms));
  }
}

TEST(NetHttp, PipelinedRequestsAreAnsweredInOrderBeyondThePipelineLimit) {
  RunningServer s(small_limits());  // pipeline_limit 2
  Connection c(s.port());
  std::string batch;
  const int n = 12;
  for (int i = 0; i < n; ++i) batch += "GET /p" + std::to_string(i) + " HTTP/1.1\r\nHost: " + loopback_host(s.port()) + "\r\n\r\n";
  ASSERT_FALSE(c.write(batch));
  for (int i = 0; i < n; ++i) {
    auto res = c.read();
    ASSERT_TRUE(res) << "response " << i << ": " << c.error.message();
    EXPECT_EQ(target_of(*res), "/p" + std::to_string(i));
  }
}

TEST(NetHttp, OversizeBodyIs413ProblemAndTheServerGoesOn) {
  RunningServer s(small_limits());  // body_limit 8192
  {
    Connection c(s.port());
    auto res = c.request(make_request(http::verb::post, "/api/v1/frfs", s.port(), std::string(20000, 'x')));
    ASSERT_TRUE(res) << c.error.message();
    EXPECT_EQ(res->result_int(), 413);
    EXPECT_EQ((*res)[http::field::content_type], "application/problem+json");
    const json p = json::parse(res->body());
    EXPECT_EQ(p.at("status"), 413);
    EXPECT_NE(p.at("detail").get<std::string>().find("8192"), std::string::npos) << p.dump();
    EXPECT_FALSE(res->keep_alive());
    EXPECT_TRUE(c.closed_by_peer(3000ms));
  }
  EXPECT_EQ(s.service.requests.load(), 0);  // never reached the service
  // A chunked body that grows past the limit is refused the same way.
  {
    Connection c(s.port());
    std::string chunked = "POST /api/v1/frfs HTTP/1.1\r\nHost: " + loopback_host(s.port()) +
                          "\r\nTransfer-Encoding: chunked\r\n\r\n";
    for (int i = 0; i < 5; ++i) chunked += "1000\r\n" + std::string(4096, 'y') + "\r\n";
    chunked += "0\r\n\r\n";
    ASSERT_FALSE(c.write(chunked));
    auto res = c.read();
    ASSERT_TRUE(res) << c.error.message();
    EXPECT_EQ(res->result_int(), 413);
  }
  Connection after(s.port());
  auto ok = after.request(make_request(http::verb::post, "/api/v1/frfs", s.port(), std::string(8192, 'x')));
  ASSERT_TRUE(ok);
  EXPECT_EQ(ok->result_int(), 200);
  EXPECT_EQ(json::parse(ok->body()).at("body_size"), 8192);
}

TEST(NetHttp, OversizeHeaderIs431AndMalformedRequestIs400) {
  RunningServer s(small_limits());  // header_limit 4096
  {
    Connection c(s.port());
    auto req = make_request(http::verb::get, "/", s.port());
    req.set("X-Filler", std::string(6000, 'h'));
    auto res = c.request(req);
    ASSERT_TRUE(res) << c.error.message();
    EXPECT_EQ(res->result_int(), 431);
    EXPECT_EQ((*res)[http::field::content_type], "application/problem+json");
    EXPECT_NE(json::parse(res->body()).at("detail").get<std::string>().find("4096"), std::string::npos);
  }
  {
    Connection c(s.port());
    ASSERT_FALSE(c.write("GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nBad Header\r\n\r\n"));
    auto res = c.read();
    ASSERT_TRUE(res) << c.error.message();
    EXPECT_EQ(res->result_int(), 400);
    EXPECT_NE(json::parse(res->body()).at("detail").get<std::string>().find("HTTP parse error"), std::string::npos);
  }
  Connection after(s.port());
  auto ok = after.request(make_request(http::verb::get, "/", s.port()));
  ASSERT_TRUE(ok);
  EXPECT_EQ(ok->result_int(), 200);
}

TEST(NetHttp, ExpectContinueGets100BeforeTheBody) {
  RunningServer s(small_limits());
  Connection c(s.port());
  ASSERT_FALSE(c.write("PUT /x HTTP/1.1\r\nHost: " + loopback_host(s.port()) +
                       "\r\nContent-Length: 5\r\nExpect: 100-continue\r\n\r\n"));
  auto cont = c.read();
  ASSERT_TRUE(cont) << c.error.message();
  EXPECT_EQ(cont->result_int(), 100);
  ASSERT_FALSE(c.write("hello"));
  auto res = c.read();
  ASSERT_TRUE(res) << c.error.message();
  EXPECT_EQ(res->result_int(), 200);
  EXPECT_EQ(json::parse(res->body()).at("body_size"), 5);
}

TEST(NetHttp, HeadGetsTheLengthWithoutTheBody) {
  RunningServer s(small_limits());
  Connection c(s.port());
  auto req = make_request(http::verb::head, "/api/v1/health", s.port());
  ASSERT_FALSE(c.write(req));
  http::response_parser<http::empty_body> parser;
  parser.skip(true);  // a HEAD response has no body whatever its Content-Length
  ASSERT_FALSE(c.read_into(parser)) << c.error.message();
  EXPECT_EQ(parser.get().result_int(), 200);
  EXPECT_EQ(parser.get()[http::field::content_length], std::to_string(std::string(R"({"status":"ok"})").size()));
  // The next request on the connection parses: no stray body bytes were sent.
  auto next = c.request(make_request(http::verb::get, "/after-head", s.port()));
  ASSERT_TRUE(next) << c.error.message();
  EXPECT_EQ(target_of(*next), "/after-head");
}

TEST(NetHttp, IdleKeepAliveConnectionIsClosedAfterTheIdleTimeout) {
  NetConfig config = small_limits();
  config.idle_timeout = std::chrono::milliseconds(500);
  RunningServer s(config);
  Connection c(s.port());
  ASSERT_TRUE(c.request(make_request(http::verb::get, "/", s.port())));
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_TRUE(c.closed_by_peer(3000ms));
  const auto waited = std::chrono::steady_clock::now() - t0;
  EXPECT_GT(waited, 300ms);
  EXPECT_LT(waited, 2500ms);
}

// One byte per second: the request timeout (2 s) drops the client; a second client is served
// promptly the whole time.
TEST(NetHttp, SlowClientIsDroppedWhileAnotherIsServed) {
  RunningServer s(small_limits());
  Connection slow(s.port());
  ASSERT_FALSE(slow.error);
  const std::string request = "GET /slow HTTP/1.1\r\nHost: " + loopback_host(s.port()) + "\r\n\r\n";
  const auto t0 = std::chrono::steady_clock::now();
  std::atomic<bool> dropped{false};
  std::atomic<long long> dropped_after_ms{-1};
  std::thread trickle([&] {
    const int fd = slow.stream().socket().native_handle();
    for (std::size_t i = 0; i < request.size() && i < 8; ++i) {
      if (::send(fd, &request[i], 1, MSG_NOSIGNAL) != 1) break;
      pollfd p{fd, POLLIN, 0};
      if (::poll(&p, 1, 1000) > 0) {  // readable: EOF or reset, the server dropped us
        char byte;
        if (::recv(fd, &byte, 1, 0) <= 0) {
          dropped = true;
          dropped_after_ms = std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::steady_clock::now() - t0).count();
        }
        break;
      }
    }
  });
  int served = 0;
  while (std::chrono::steady_clock::now() - t0 < 3500ms) {
    Connection other(s.port());
    const auto r0 = std::chrono::steady_clock::now();
    auto res = other.request(make_request(http::verb::get, "/fast", s.port()));
    ASSERT_TRUE(res) << other.error.message();
    EXPECT_EQ(res->result_int(), 200);
    EXPECT_LT(std::chrono::steady_clock::now() - r0, 1000ms);
    ++served;
    std::this_thread::sleep_for(200ms);
  }
  trickle.join();
  EXPECT_TRUE(dropped);
  EXPECT_GE(dropped_after_ms.load(), 1500);
  EXPECT_LE(dropped_after_ms.load(), 3500);
  EXPECT_GE(served, 5);
  EXPECT_EQ(s.service.requests.load(), served);  // the slow request never reached the service
}

TEST(NetHttp, StartRefusesBadConfigurations) {
  EchoService service;
  {
    NetConfig c = small_limits();
    c.host = "0.0.0.0";  // no token
    Server server(service, c);
    EXPECT_THROW(server.start(), std::invalid_argument);
  }
  {
    NetConfig c = small_limits();
    c.host = "not-an-address";
    Server server(service, c);
    EXPECT_THROW(server.start(), std::invalid_argument);
  }
  {
    RunningServer first(small_limits());
    NetConfig c = small_limits();
    c.port = first.port();  // taken
    Server second(service, c);
    EXPECT_THROW(second.start(), std::runtime_error);
  }
}

}  // namespace
}  // namespace fdtune::server::test
