#pragma once
// Who may talk to the server (Jupyter's model). Bound to loopback, no token is needed; bound to any
// other address a token is required on every request except GET /api/v1/health, presented as
// `Authorization: Bearer <token>` or as the cookie that `GET /login?token=<token>` sets. Two
// browser attacks are refused whatever the token: DNS rebinding (the `Host` header must name the
// server: its bound host, localhost, 127.0.0.1, [::1] or an explicitly allowed name) and cross-site
// requests, WebSocket hijacking among them (an `Origin` header must match `Host`).

#include "fdtune/server/http.h"

#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace fdtune::server {

struct AccessConfig {
  std::string bind_host = "127.0.0.1";  ///< the address the listener binds
  unsigned short port = 0;              ///< the bound port (names the login cookie)
  std::string token;                    ///< "" = no token (allowed only on a loopback bind_host)
  /// Extra names accepted in `Host` (e.g. the machine's DNS name); "*" accepts any (token only).
  std::vector<std::string> allowed_hosts;
};

/// True for 127.0.0.0/8, ::1 and "localhost".
bool is_loopback_host(std::string_view host);

/// 32 bytes from the kernel's CSPRNG (getrandom), as 64 lower-case hex digits.
std::string generate_token();

/// Compares in time that depends only on the lengths, not on where the strings differ.
bool constant_time_equal(std::string_view a, std::string_view b);

/// The host name of a `Host` header value or URL authority, lower case, without port, brackets or
/// a trailing dot ("[::1]:8080" → "::1", "LocalHost.:80" → "localhost").
std::string host_name(std::string_view authority);

class AccessPolicy {
 public:
  /// Throws std::invalid_argument("token: ...") for a non-loopback bind_host without a token and
  /// ("allowed_hosts: ...") for "*" without a token.
  explicit AccessPolicy(AccessConfig config);

  /// nullopt when the request may go on to the service; otherwise the response that answers it:
  /// 400 (no Host), 403 (foreign Host or Origin; problem+json), 401 (no or wrong token:
  /// problem+json with `WWW-Authenticate: Bearer` for /api/ and WebSocket requests, the login page
  /// for others), or the /login answers (303 to "/" with the cookie set; the login page).
  std::optional<Response> check(const Request& request, bool websocket) const;

  bool token_required() const { return !config_.token.empty(); }
  /// Name of the login cookie: "fdtune-token-<port>" (cookies are not port-specific, so two
  /// servers on one host must not share the name).
  std::string cookie_name() const;

 private:
  bool host_allowed(const std::string& name) const;
  bool authenticated(const Request& request) const;
  AccessConfig config_;
};

}  // namespace fdtune::server
