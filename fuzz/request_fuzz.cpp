// libFuzzer target on the server's request/JSON path: the fuzz input becomes one HTTP Request for
// App::handle, or one WebSocket text message for App::handle_stream_message. The App runs on a
// fresh temporary workspace without the demo, one worker and a queue of two jobs, so the jobs a
// request queues stay few and short. An answer of status 500 (an exception escaped a handler) or a
// stream reply whose message starts with "internal error" aborts, so the fuzzer records it as a crash.
//
// Input format (see fuzz/corpus/):
//   "WS\n" + text                 → handle_stream_message(subscriber, text)
//   "METHOD TARGET\n"             → the request line
//   "name: value\n" ...           → headers (names lower-cased), up to an empty line
//   rest                          → body
#include "fdtune/server/app.h"

#include <nlohmann/json.hpp>

#include <cctype>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <string_view>
#include <unistd.h>

namespace {

using fdtune::server::App;
using fdtune::server::AppConfig;
using fdtune::server::Request;

struct Harness {
  std::filesystem::path dir;
  App* app = nullptr;  // never destroyed: worker threads may still run when the fuzzer exits
  int subscriber = 0;

  Harness() {
    char tmpl[] = "/tmp/fdtune-fuzz-XXXXXX";
    if (!mkdtemp(tmpl)) std::abort();
    dir = tmpl;
    AppConfig config;
    config.workspace = dir / "workspace";
    config.web_root = std::filesystem::path(FDTUNE_SOURCE_DIR) / "web";
    config.workers = 1;
    config.queue_capacity = 2;
    config.job_time_limit = std::chrono::seconds(5);
    config.create_demo = false;
    config.max_body_bytes = 1u << 20;
    app = new App(config);
    subscriber = app->events().subscribe([](std::shared_ptr<const std::string>) {});
  }
};

Harness& harness() {
  static Harness h;
  return h;
}

std::string_view take_line(std::string_view& rest) {
  const std::size_t nl = rest.find('\n');
  std::string_view line = rest.substr(0, nl);
  rest = nl == std::string_view::npos ? std::string_view{} : rest.substr(nl + 1);
  if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
  return line;
}

Request parse(std::string_view in) {
  Request r;
  r.remote = "127.0.0.1:1";
  const std::string_view start = take_line(in);
  const std::size_t sp = start.find(' ');
  r.method = std::string(start.substr(0, sp));
  r.target = sp == std::string_view::npos ? std::string("/") : std::string(start.substr(sp + 1));
  while (!in.empty()) {
    const std::string_view line = take_line(in);
    if (line.empty()) break;
    const std::size_t colon = line.find(':');
    std::string name(line.substr(0, colon));
    for (char& c : name) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    std::string_view value = colon == std::string_view::npos ? std::string_view{} : line.substr(colon + 1);
    while (!value.empty() && value.front() == ' ') value.remove_prefix(1);
    r.headers[name] = std::string(value);
  }
  r.body = std::string(in);
  return r;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  Harness& h = harness();
  const std::string_view in(reinterpret_cast<const char*>(data), size);
  if (in.substr(0, 3) == "WS\n") {
    const std::string reply = h.app->handle_stream_message(h.subscriber, std::string(in.substr(3)));
    const nlohmann::json j = nlohmann::json::parse(reply, nullptr, false);
    if (j.is_object() && j.value("type", "") == "error" && j.value("message", "").rfind("internal error", 0) == 0) {
      std::fprintf(stderr, "stream reply reports an internal error: %s\n", reply.c_str());
      std::abort();
    }
    return 0;
  }
  const Request request = parse(in);
  const fdtune::server::Response response = h.app->handle(request);
  if (response.status == 500) {
    std::fprintf(stderr, "status 500 for %s %s: %s\n", request.method.c_str(), request.target.c_str(),
                 response.body.c_str());
    std::abort();
  }
  return 0;
}
