#pragma once
// The network layer: a Boost.Beast HTTP/1.1 + WebSocket server around a Service (listener,
// HTTP sessions, WebSocket sessions and their shared state live in server/src/net/). It only
// moves bytes, enforces the limits below and the access policy, and hands requests to the
// Service; WebSocket clients of /api/v1/stream receive the Service's events.

#include "fdtune/server/access.h"
#include "fdtune/server/service.h"

#include <chrono>
#include <cstddef>
#include <memory>
#include <string>

namespace fdtune::server {

struct NetConfig {
  std::string host = "127.0.0.1";  ///< address to bind (IPv4 or IPv6 literal, or "localhost")
  unsigned short port = 8080;      ///< 0 picks a free port (see Server::port)
  int io_threads = 2;              ///< threads running the I/O context
  std::string token;               ///< access token ("" = none; required off loopback)
  std::vector<std::string> allowed_hosts;  ///< extra `Host` names (AccessConfig::allowed_hosts)

  std::size_t header_limit = 16 * 1024;         ///< request line + headers, bytes (431 beyond)
  std::size_t body_limit = 64 * 1024 * 1024;    ///< request body, bytes (413 beyond)
  std::size_t pipeline_limit = 8;               ///< responses queued per connection before reading pauses
  std::chrono::milliseconds request_timeout{10000};  ///< first byte to last byte of one request
  std::chrono::milliseconds idle_timeout{60000};     ///< keep-alive wait for the next request
  std::chrono::milliseconds write_timeout{30000};    ///< writing one response
  std::size_t ws_message_max = 1024 * 1024;     ///< WebSocket message, bytes (close 1009 beyond)
  std::size_t ws_queue_max = 64 * 1024 * 1024;  ///< bytes queued for one WebSocket client (close 1008 beyond)
  std::chrono::milliseconds stop_grace{3000};   ///< stop(): wait this long for sessions to close
};

class Server {
 public:
  /// The service must outlive the server.
  Server(Service& service, NetConfig config);
  ~Server();  ///< stop()
  Server(const Server&) = delete;
  Server& operator=(const Server&) = delete;

  /// Throws std::invalid_argument for a bad config: "host: ..." (not an IP address or
  /// localhost), "io_threads: ...", or the access policy's ("token: ...", "allowed_hosts: ...").
  static void validate(const NetConfig& config);
  /// Binds, listens and starts the I/O threads. Throws what validate() throws, and
  /// std::runtime_error when binding fails.
  void start();
  /// The bound port (the chosen one for port 0); valid after start().
  unsigned short port() const;
  /// "http://HOST:PORT/" (IPv6 in brackets), with "login?token=TOKEN" when a token is in use.
  std::string url() const;
  /// Stops accepting, closes every session (WebSocket clients get close code 1001), waits up to
  /// stop_grace for them, stops the I/O threads and joins them. Idempotent.
  void stop();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fdtune::server
