#include "fdtune/server/access.h"

#include "fdtune/server/problem.h"

#include <sys/random.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cstdint>
#include <stdexcept>
#include <system_error>

namespace fdtune::server {
namespace {

std::string lower(std::string_view s) {
  std::string out(s);
  for (char& c : out) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return out;
}

std::string_view trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t')) s.remove_suffix(1);
  return s;
}

int hex_value(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

/// application/x-www-form-urlencoded value: "+" is a space, %XX a byte (malformed escapes kept).
std::string form_decode(std::string_view s) {
  std::string out;
  out.reserve(s.size());
  for (std::size_t i = 0; i < s.size(); ++i) {
    if (s[i] == '+') {
      out += ' ';
    } else if (s[i] == '%' && i + 2 < s.size() && hex_value(s[i + 1]) >= 0 &&
               hex_value(s[i + 2]) >= 0) {
      out += static_cast<char>(hex_value(s[i + 1]) * 16 + hex_value(s[i + 2]));
      i += 2;
    } else {
      out += s[i];
    }
  }
  return out;
}

/// The value of `name` in the query of `target` ("/login?token=abc" → "abc"), nullopt if absent.
std::optional<std::string> query_value(std::string_view target, std::string_view name) {
  const auto q = target.find('?');
  if (q == std::string_view::npos) return std::nullopt;
  std::string_view query = target.substr(q + 1);
  while (!query.empty()) {
    const auto amp = query.find('&');
    const std::string_view pair = query.substr(0, amp);
    const auto eq = pair.find('=');
    if (pair.substr(0, eq) == name) return form_decode(eq == std::string_view::npos ? "" : pair.substr(eq + 1));
    if (amp == std::string_view::npos) break;
    query.remove_prefix(amp + 1);
  }
  return std::nullopt;
}

/// The value of cookie `name` in a Cookie header ("a=1; fdtune-token-8080=xyz").
std::optional<std::string_view> cookie_value(std::string_view header, std::string_view name) {
  while (!header.empty()) {
    const auto semi = header.find(';');
    const std::string_view pair = trim(header.substr(0, semi));
    const auto eq = pair.find('=');
    if (eq != std::string_view::npos && pair.substr(0, eq) == name) return pair.substr(eq + 1);
    if (semi == std::string_view::npos) break;
    header.remove_prefix(semi + 1);
  }
  return std::nullopt;
}

Response problem_response(int status, std::string title, std::string detail, const Request& request) {
  Problem p;
  p.status = status;
  p.title = std::move(title);
  p.detail = std::move(detail);
  p.instance = request.target.substr(0, request.target.find('?'));
  Response r;
  r.status = status;
  r.content_type = kProblemContentType;
  r.body = to_problem_json(p);
  return r;
}

constexpr const char* kLoginPage = R"(<!doctype html>
<html lang="en">
<head><meta charset="utf-8"><title>fdtune: log in</title>
<meta name="viewport" content="width=device-width, initial-scale=1"></head>
<body style="font-family: sans-serif; max-width: 32em; margin: 4em auto">
<h1>fdtune</h1>
<p>This server requires its access token. Open the URL it printed when it started
(<code>.../login?token=...</code>) or enter the token:</p>
<form method="get" action="/login">
<input name="token" type="password" autocomplete="current-password" size="40" autofocus>
<button type="submit">Log in</button>
</form>
</body>
</html>
)";

Response login_page(int status) {
  Response r;
  r.status = status;
  r.content_type = "text/html; charset=utf-8";
  r.headers.emplace_back("Cache-Control", "no-store");
  r.body = kLoginPage;
  return r;
}

bool is_api_path(std::string_view path) { return path == "/api" || path.rfind("/api/", 0) == 0; }

}  // namespace

bool is_loopback_host(std::string_view host) {
  const std::string h = host_name(host);
  if (h == "localhost" || h == "::1") return true;
  // 127.0.0.0/8 as a dotted quad.
  if (h.rfind("127.", 0) != 0) return false;
  int parts = 0;
  std::size_t i = 0;
  while (i <= h.size()) {
    const auto dot = std::min(h.find('.', i), h.size());
    const std::string_view part(h.data() + i, dot - i);
    if (part.empty() || part.size() > 3 || !std::all_of(part.begin(), part.end(), ::isdigit) || std::stoi(std::string(part)) > 255)
      return false;
    ++parts;
    i = dot + 1;
  }
  return parts == 4;
}

std::string generate_token() {
  unsigned char bytes[32];
  std::size_t got = 0;
  while (got < sizeof bytes) {
    const ssize_t n = getrandom(bytes + got, sizeof bytes - got, 0);
    if (n < 0) {
      if (errno == EINTR) continue;
      throw std::system_error(errno, std::generic_category(), "getrandom");
    }
    got += static_cast<std::size_t>(n);
  }
  static constexpr char kHex[] = "0123456789abcdef";
  std::string token;
  for (const unsigned char b : bytes) {
    token += kHex[b >> 4];
    token += kHex[b & 15];
  }
  return token;
}

bool constant_time_equal(std::string_view a, std::string_view b) {
  const std::size_t n = std::max(a.size(), b.size());
  unsigned diff = a.size() == b.size() ? 0u : 1u;
  for (std::size_t i = 0; i < n; ++i) {
    const auto x = static_cast<unsigned char>(i < a.size() ? a[i] : 0);
    const auto y = static_cast<unsigned char>(i < b.size() ? b[i] : 0);
    diff |= static_cast<unsigned>(x ^ y);
  }
  // Keep the compiler from turning the loop into an early-exit comparison.
  volatile unsigned result = diff;
  return result == 0;
}

std::string host_name(std::string_view authority) {
  authority = trim(authority);
  std::string_view name;
  if (!authority.empty() && authority.front() == '[') {
    const auto close = authority.find(']');
    name = authority.substr(1, close == std::string_view::npos ? std::string_view::npos : close - 1);
  } else {
    const auto colon = authority.find(':');
    // More than one colon without brackets: a bare IPv6 literal (bind addresses), no port.
    name = (colon != std::string_view::npos && authority.find(':', colon + 1) == std::string_view::npos)
               ? authority.substr(0, colon)
               : authority;
  }
  std::string out = lower(name);
  if (!out.empty() && out.back() == '.') out.pop_back();
  return out;
}

AccessPolicy::AccessPolicy(AccessConfig config) : config_(std::move(config)) {
  if (config_.token.empty() && !is_loopback_host(config_.bind_host))
    throw std::invalid_argument("token: required when binding " + config_.bind_host +
                                " (not a loopback address); give one or let the server generate it");
  if (config_.token.empty() &&
      std::find(config_.allowed_hosts.begin(), config_.allowed_hosts.end(), "*") != config_.allowed_hosts.end())
    throw std::invalid_argument("allowed_hosts: \"*\" (any Host) requires a token");
  for (auto& h : config_.allowed_hosts)
    if (h != "*") h = host_name(h);
}

std::string AccessPolicy::cookie_name() const { return "fdtune-token-" + std::to_string(config_.port); }

bool AccessPolicy::host_allowed(const std::string& name) const {
  if (name.empty()) return false;
  if (name == "localhost" || name == "127.0.0.1" || name == "::1") return true;
  const std::string bound = host_name(config_.bind_host);
  if (name == bound && bound != "0.0.0.0" && bound != "::") return true;
  for (const auto& h : config_.allowed_hosts)
    if (h == "*" || h == name) return true;
  return false;
}

bool AccessPolicy::authenticated(const Request& request) const {
  if (config_.token.empty()) return true;
  const std::string& auth = request.header("authorization");
  if (auth.size() > 7 && lower(auth.substr(0, 7)) == "bearer " &&
      constant_time_equal(trim(std::string_view(auth).substr(7)), config_.token))
    return true;
  if (const auto c = cookie_value(request.header("cookie"), cookie_name()))
    return constant_time_equal(*c, config_.token);
  return false;
}

std::optional<Response> AccessPolicy::check(const Request& request, bool websocket) const {
  const std::string& host = request.header("host");
  if (host.empty()) return problem_response(400, "Host header required", "the request has no Host header", request);
  if (!host_allowed(host_name(host)))
    return problem_response(403, "Host not allowed",
                            "Host \"" + host + "\" does not name this server (allowed: localhost, 127.0.0.1, [::1]" +
                                (config_.allowed_hosts.empty() ? "" : " and the configured names") + ")",
                            request);
  // A browser sends Origin on WebSocket handshakes and cross-origin requests: it must be this
  // server (cross-site WebSocket hijacking, cross-site form posts).
  const auto origin_it = request.headers.find("origin");
  if (origin_it != request.headers.end()) {
    const std::string origin = lower(trim(origin_it->second));
    const auto scheme = origin.find("://");
    const std::string authority = scheme == std::string::npos ? "" : origin.substr(scheme + 3);
    if (authority.empty() || authority != lower(trim(host)))
      return problem_response(403, "Origin not allowed",
                              "Origin \"" + origin_it->second + "\" does not match Host \"" + host + "\"", request);
  }

  const std::string path = request.target.substr(0, request.target.find('?'));
  if (path == "/login" && !websocket) {
    Response redirect;
    redirect.status = 303;
    redirect.content_type = "text/plain; charset=utf-8";
    redirect.headers.emplace_back("Location", "/");
    if (!token_required()) return redirect;
    const auto given = query_value(request.target, "token");
    if (given && constant_time_equal(*given, config_.token)) {
      redirect.headers.emplace_back("Set-Cookie", cookie_name() + "=" + config_.token + "; Path=/; HttpOnly; SameSite=Strict");
      return redirect;
    }
    if (given) return login_page(401);
    return authenticated(request) ? std::optional<Response>(redirect) : login_page(200);
  }
  if (authenticated(request)) return std::nullopt;
  if (path == "/api/v1/health" && (request.method == "GET" || request.method == "HEAD") && !websocket)
    return std::nullopt;
  if (websocket || is_api_path(path)) {
    Response r = problem_response(401, "Unauthorized",
                                  request.headers.count("authorization") || cookie_value(request.header("cookie"), cookie_name())
                                      ? "the token given does not match"
                                      : "this server requires a token: Authorization: Bearer <token>",
                                  request);
    r.headers.emplace_back("WWW-Authenticate", "Bearer realm=\"fdtune\"");
    return r;
  }
  return login_page(401);
}

}  // namespace fdtune::server
