#pragma once
// The network layer on a free loopback port around the EchoService test double.

#include "net_test_double.h"

#include "fdtune/server/net.h"

#include <memory>

namespace fdtune::server::test {

/// Test limits: small enough that each limit is reached with a few kilobytes.
inline NetConfig small_limits() {
  NetConfig c;
  c.host = "127.0.0.1";
  c.port = 0;
  c.io_threads = 2;
  c.header_limit = 4096;
  c.body_limit = 8192;
  c.pipeline_limit = 2;
  c.request_timeout = std::chrono::milliseconds(2000);
  c.idle_timeout = std::chrono::milliseconds(3000);
  c.write_timeout = std::chrono::milliseconds(3000);
  c.ws_message_max = 1024;
  c.stop_grace = std::chrono::milliseconds(2000);
  return c;
}

struct RunningServer {
  explicit RunningServer(NetConfig config) : server(service, std::move(config)) { server.start(); }
  unsigned short port() const { return server.port(); }
  EchoService service;
  Server server;
};

}  // namespace fdtune::server::test
