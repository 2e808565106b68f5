#pragma once
// A test double of Service for the network tests: it echoes requests as JSON and stream messages
// back, and owns a real EventHub. It is not the application (that is fdtune::server::App).

#include "fdtune/server/events.h"
#include "fdtune/server/service.h"

#include <nlohmann/json.hpp>

#include <atomic>
#include <string>

namespace fdtune::server::test {

class EchoService final : public Service {
 public:
  /// GET /api/v1/health → {"status":"ok"}; anything else → 200 {"method","target","body_size",
  /// "remote","headers"}.
  Response handle(const Request& request) override {
    ++requests;
    Response r;
    if (request.target == "/api/v1/health") {
      r.body = R"({"status":"ok"})";
      return r;
    }
    nlohmann::json j{{"method", request.method},
                     {"target", request.target},
                     {"body_size", request.body.size()},
                     {"remote", request.remote},
                     {"headers", request.headers}};
    r.body = j.dump();
    return r;
  }
  /// "subscribe" → all topics, reply {"type":"subscribed"}; other text → {"type":"echo","text"}.
  std::string handle_stream_message(int subscriber, const std::string& text) override {
    if (text == "subscribe") {
      hub.set_topics(subscriber, {"*"});
      return R"({"type":"subscribed"})";
    }
    return nlohmann::json{{"type", "echo"}, {"text", text}}.dump();
  }
  EventHub& events() override { return hub; }

  EventHub hub;
  std::atomic<int> requests{0};
};

}  // namespace fdtune::server::test
