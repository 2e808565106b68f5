// The access policy: token (Bearer header, login cookie), Host (DNS rebinding) and Origin
// (cross-site requests and WebSocket hijacking), as units and over real connections.
#include "net_client.h"
#include "net_fixture.h"

#include "fdtune/server/access.h"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <set>

namespace fdtune::server::test {
namespace {

using nlohmann::json;

const std::string kToken = "0123456789abcdef0123456789abcdef";

Request get(const std::string& target, const std::string& host = "127.0.0.1:8080") {
  Request r;
  r.method = "GET";
  r.target = target;
  r.headers["host"] = host;
  return r;
}

TEST(AccessPolicyUnit, LoopbackNamesAndHostParsing) {
  for (const char* h : {"127.0.0.1", "127.1.2.3", "localhost", "LOCALHOST", "::1", "[::1]", "localhost:8080", "[::1]:80"})
    EXPECT_TRUE(is_loopback_host(h)) << h;
  for (const char* h : {"0.0.0.0", "::", "192.168.1.4", "127.0.0.256", "127.0.0", "localhost.evil.example", "example.com"})
    EXPECT_FALSE(is_loopback_host(h)) << h;
  EXPECT_EQ(host_name("[::1]:8080"), "::1");
  EXPECT_EQ(host_name("LocalHost.:80"), "localhost");
  EXPECT_EQ(host_name("example.com"), "example.com");
  EXPECT_EQ(host_name("fe80::1"), "fe80::1");
}

TEST(AccessPolicyUnit, ConstantTimeEqualIsEquality) {
  EXPECT_TRUE(constant_time_equal("", ""));
  EXPECT_TRUE(constant_time_equal(kToken, kToken));
  EXPECT_FALSE(constant_time_equal(kToken, kToken.substr(0, kToken.size() - 1)));  // a prefix
  EXPECT_FALSE(constant_time_equal(kToken + "0", kToken));
  std::string flipped = kToken;
  flipped[17] ^= 1;
  EXPECT_FALSE(constant_time_equal(flipped, kToken));
  EXPECT_FALSE(constant_time_equal(std::string("a\0b", 3), std::string("a\0c", 3)));
}

TEST(AccessPolicyUnit, GeneratedTokensAre256BitHexAndDistinct) {
  std::set<std::string> seen;
  for (int i = 0; i < 64; ++i) {
    const std::string t = generate_token();
    ASSERT_EQ(t.size(), 64u);
    EXPECT_EQ(t.find_first_not_of("0123456789abcdef"), std::string::npos) << t;
    seen.insert(t);
  }
  EXPECT_EQ(seen.size(), 64u);
}

TEST(AccessPolicyUnit, NonLoopbackBindNeedsAToken) {
  EXPECT_THROW(AccessPolicy(AccessConfig{"0.0.0.0", 8080, "", {}}), std::invalid_argument);
  EXPECT_THROW(AccessPolicy(AccessConfig{"192.168.1.4", 8080, "", {}}), std::invalid_argument);
  EXPECT_THROW(AccessPolicy(AccessConfig{"127.0.0.1", 8080, "", {"*"}}), std::invalid_argument);
  EXPECT_NO_THROW(AccessPolicy(AccessConfig{"0.0.0.0", 8080, kToken, {}}));
  EXPECT_NO_THROW(AccessPolicy(AccessConfig{"127.0.0.1", 8080, "", {}}));
}

TEST(AccessPolicyUnit, HostMustNameTheServer) {
  const AccessPolicy open(AccessConfig{"127.0.0.1", 8080, "", {"fdtune.lab.example"}});
  for (const char* h : {"127.0.0.1:8080", "localhost:8080", "[::1]:8080", "localhost", "FDTUNE.lab.example:9000"})
    EXPECT_FALSE(open.check(get("/api/v1/models", h), false)) << h;
  for (const char* h : {"evil.example:8080", "127.0.0.1.evil.example", "192.168.1.4:8080"}) {
    const auto r = open.check(get("/api/v1/models", h), false);
    ASSERT_TRUE(r) << h;
    EXPECT_EQ(r->status, 403) << h;
    EXPECT_EQ(r->content_type, "application/problem+json");
  }
  const auto missing = open.check(get("/", ""), false);
  ASSERT_TRUE(missing);
  EXPECT_EQ(missing->status, 400);
  // Bound to a specific address, that address is a valid Host too; a wildcard bind names nothing.
  const AccessPolicy lan(AccessConfig{"192.168.1.4", 8080, kToken, {}});
  Request r = get("/api/v1/models", "192.168.1.4:8080");
  r.headers["authorization"] = "Bearer " + kToken;
  EXPECT_FALSE(lan.check(r, false));
  const AccessPolicy any(AccessConfig{"0.0.0.0", 8080, kToken, {}});
  r.headers["host"] = "0.0.0.0:8080";
  EXPECT_TRUE(any.check(r, false));
}

TEST(AccessPolicyUnit, OriginMustMatchHost) {
  const AccessPolicy open(AccessConfig{"127.0.0.1", 8080, "", {}});
  Request r = get("/api/v1/stream", "localhost:8080");
  r.headers["origin"] = "http://localhost:8080";
  EXPECT_FALSE(open.check(r, true));
  for (const char* o : {"http://evil.example", "http://localhost:8081", "null", "http://127.0.0.1:8080", ""}) {
    r.headers["origin"] = o;
    const auto refused = open.check(r, true);
    ASSERT_TRUE(refused) << o;
    EXPECT_EQ(refused->status, 403) << o;
  }
}

TEST(AccessPolicyUnit, LoginSetsAStrictHttpOnlyCookie) {
  const AccessPolicy policy(AccessConfig{"127.0.0.1", 8080, kToken, {}});
  EXPECT_EQ(policy.cookie_name(), "fdtune-token-8080");
  const auto login = policy.check(get("/login?token=" + kToken), false);
  ASSERT_TRUE(login);
  EXPECT_EQ(login->status, 303);
  std::string location, cookie;
  for (const auto& [name, value] : login->headers) {
    if (name == "Location") location = value;
    if (name == "Set-Cookie") cookie = value;
  }
  EXPECT_EQ(location, "/");
  EXPECT_EQ(cookie.rfind("fdtune-token-8080=" + kToken + ";", 0), 0u) << cookie;
  EXPECT_NE(cookie.find("HttpOnly"), std::string::npos);
  EXPECT_NE(cookie.find("SameSite=Strict"), std::string::npos);
  const auto wrong = policy.check(get("/login?token=nope"), false);
  ASSERT_TRUE(wrong);
  EXPECT_EQ(wrong->status, 401);
  EXPECT_EQ(wrong->content_type.rfind("text/html", 0), 0u);
  const auto page = policy.check(get("/login"), false);
  ASSERT_TRUE(page);
  EXPECT_EQ(page->status, 200);
  EXPECT_NE(page->body.find("<form"), std::string::npos);
}

// ------------------------------------------------------------------ over real connections

NetConfig with_token() {
  NetConfig c = small_limits();
  c.token = kToken;
  return c;
}

std::string header(const HttpResponse& res, http::field f) { return std::string(res[f]); }

TEST(NetAccess, ApiRequestsNeedTheToken) {
  RunningServer s(with_token());
  Connection c(s.port());
  auto none = c.request(make_request(http::verb::get, "/api/v1/models", s.port()));
  ASSERT_TRUE(none) << c.error.message();
  EXPECT_EQ(none->result_int(), 401);
  EXPECT_EQ(header(*none, http::field::content_type), "application/problem+json");
  EXPECT_EQ(header(*none, http::field::www_authenticate).rfind("Bearer", 0), 0u);

  auto req = make_request(http::verb::get, "/api/v1/models", s.port());
  req.set(http::field::authorization, "Bearer " + kToken.substr(0, 31) + "X");
  auto wrong = c.request(req);
  ASSERT_TRUE(wrong);
  EXPECT_EQ(wrong->result_int(), 401);
  EXPECT_NE(json::parse(wrong->body()).at("detail").get<std::string>().find("does not match"), std::string::npos);

  req.set(http::field::authorization, "Bearer " + kToken);
  auto right = c.request(req);
  ASSERT_TRUE(right);
  EXPECT_EQ(right->result_int(), 200);
  EXPECT_EQ(s.service.requests.load(), 1);  // only the authorised request reached the service

  // Static files too: the answer is the login page.
  auto page = c.request(make_request(http::verb::get, "/index.html", s.port()));
  ASSERT_TRUE(page);
  EXPECT_EQ(page->result_int(), 401);
  EXPECT_EQ(header(*page, http::field::content_type).rfind("text/html", 0), 0u);
  // The health check is open (Docker's HEALTHCHECK has no token).
  auto health = c.request(make_request(http::verb::get, "/api/v1/health", s.port()));
  ASSERT_TRUE(health);
  EXPECT_EQ(health->result_int(), 200);
}

TEST(NetAccess, LoginCookieAuthorisesLaterRequests) {
  RunningServer s(with_token());
  Connection c(s.port());
  auto login = c.request(make_request(http::verb::get, "/login?token=" + kToken, s.port()));
  ASSERT_TRUE(login) << c.error.message();
  EXPECT_EQ(login->result_int(), 303);
  EXPECT_EQ(header(*login, http::field::location), "/");
  const std::string set_cookie = header(*login, http::field::set_cookie);
  const std::string cookie = set_cookie.substr(0, set_cookie.find(';'));
  EXPECT_EQ(cookie, "fdtune-token-" + std::to_string(s.port()) + "=" + kToken);

  auto req = make_request(http::verb::get, "/api/v1/models", s.port());
  req.set(http::field::cookie, "other=1; " + cookie);
  auto ok = c.request(req);
  ASSERT_TRUE(ok);
  EXPECT_EQ(ok->result_int(), 200);
  req.set(http::field::cookie, "fdtune-token-" + std::to_string(s.port()) + "=bad");
  auto bad = c.request(req);
  ASSERT_TRUE(bad);
  EXPECT_EQ(bad->result_int(), 401);
}

TEST(NetAccess, WrongHostIs403EvenWithTheToken) {
  RunningServer s(with_token());
  Connection c(s.port());
  auto req = make_request(http::verb::get, "/api/v1/models", s.port());
  req.set(http::field::authorization, "Bearer " + kToken);
  req.set(http::field::host, "rebound.evil.example:" + std::to_string(s.port()));
  auto res = c.request(req);
  ASSERT_TRUE(res) << c.error.message();
  EXPECT_EQ(res->result_int(), 403);
  EXPECT_NE(json::parse(res->body()).at("detail").get<std::string>().find("rebound.evil.example"), std::string::npos);
  req.set(http::field::host, "localhost:" + std::to_string(s.port()));
  auto ok = c.request(req);
  ASSERT_TRUE(ok);
  EXPECT_EQ(ok->result_int(), 200);
}

TEST(NetAccess, CrossSitePostIs403) {
  RunningServer s(small_limits());  // no token: the Origin check is what stops a foreign page
  Connection c(s.port());
  auto req = make_request(http::verb::post, "/api/v1/jobs", s.port(), R"({"kind":"measure"})");
  req.set(http::field::origin, "http://evil.example");
  auto res = c.request(req);
  ASSERT_TRUE(res) << c.error.message();
  EXPECT_EQ(res->result_int(), 403);
  req.set(http::field::origin, "http://" + loopback_host(s.port()));
  auto ok = c.request(req);
  ASSERT_TRUE(ok);
  EXPECT_EQ(ok->result_int(), 200);
  EXPECT_EQ(s.service.requests.load(), 1);
}

TEST(NetAccess, WebSocketNeedsTokenAndMatchingOrigin) {
  RunningServer s(with_token());
  const std::string host = loopback_host(s.port());
  {
    WsClient ws(s.port(), {});
    EXPECT_FALSE(ws.open());
    EXPECT_EQ(ws.handshake.result_int(), 401);
  }
  {
    WsClient ws(s.port(), {.authorization = "Bearer wrong"});
    EXPECT_FALSE(ws.open());
    EXPECT_EQ(ws.handshake.result_int(), 401);
  }
  {
    WsClient ws(s.port(), {.origin = "http://evil.example", .authorization = "Bearer " + kToken});
    EXPECT_FALSE(ws.open());
    EXPECT_EQ(ws.handshake.result_int(), 403);
  }
  {
    WsClient ws(s.port(), {.host = "evil.example", .authorization = "Bearer " + kToken});
    EXPECT_FALSE(ws.open());
    EXPECT_EQ(ws.handshake.result_int(), 403);
  }
  {
    WsClient ws(s.port(), {.origin = "http://" + host, .authorization = "Bearer " + kToken});
    ASSERT_TRUE(ws.open()) << ws.error.message();
    EXPECT_EQ(ws.handshake.result_int(), 101);
    ASSERT_FALSE(ws.send("ping?"));
    const auto reply = ws.receive();
    ASSERT_TRUE(reply) << ws.error.message();
    EXPECT_EQ(json::parse(*reply).at("text"), "ping?");
  }
  {
    WsClient ws(s.port(), {.origin = "http://" + host, .cookie = "fdtune-token-" + std::to_string(s.port()) + "=" + kToken});
    EXPECT_TRUE(ws.open()) << ws.error.message();
  }
}

}  // namespace
}  // namespace fdtune::server::test
