#pragma once
// What the network layer serves: the App in production, a small test double in the network tests.

#include "fdtune/server/events.h"
#include "fdtune/server/http.h"

#include <string>

namespace fdtune::server {

class Service {
 public:
  virtual ~Service() = default;
  /// Routes one request; never throws; thread-safe.
  virtual Response handle(const Request& request) = 0;
  /// One text message of a WebSocket client (its hub subscriber id); the reply ("" for none).
  virtual std::string handle_stream_message(int subscriber, const std::string& text) = 0;
  virtual EventHub& events() = 0;
};

}  // namespace fdtune::server
