#pragma once
// The server's application: the REST router over the workspace, the job pool and the event hub.
// Everything here is socket-free; the network layer (listener, sessions) only moves bytes.

#include "fdtune/server/service.h"

#include <chrono>
#include <filesystem>
#include <memory>
#include <string>
#include <utility>
#include <vector>

namespace fdtune::server {

struct AppConfig {
  std::filesystem::path workspace;   ///< persistent store (created if missing)
  std::filesystem::path web_root;    ///< static files served at "/" (the web/ directory)
  int workers = 1;                   ///< job worker threads (bounded pool)
  int queue_capacity = 16;           ///< queued jobs beyond which POST /jobs answers 429
  std::chrono::seconds job_time_limit{3600};  ///< a running job is cancelled after this
  std::size_t max_json_depth = 64;   ///< nesting depth cap of request bodies
  bool create_demo = true;           ///< on first start: demo FRF set, measured arm FRF, demo design
  std::filesystem::path examples_dir;  ///< demo inputs (demo_frf.json, demo_design_spec.json); empty: the source tree's models/examples
  std::size_t max_body_bytes = 64u << 20;  ///< request bodies beyond this answer 413
};

class App final : public Service {
 public:
  explicit App(AppConfig config);
  ~App();  ///< shutdown() if not done
  App(const App&) = delete;
  App& operator=(const App&) = delete;

  /// Routes one request: /api/v1/... (REST, problem+json errors) and static files. Never throws;
  /// thread-safe (called from every I/O thread).
  Response handle(const Request& request) override;

  /// One text message from a WebSocket client of /api/v1/stream (subscribe, unsubscribe, retune);
  /// returns the reply to send to that client ("" for none). Never throws.
  std::string handle_stream_message(int subscriber, const std::string& text) override;

  EventHub& events() override;

  /// Method and path pattern ("/api/v1/frfs/{id}") of every route the router serves.
  static std::vector<std::pair<std::string, std::string>> routes();

  /// Cancels queued and running jobs (recorded as cancelled), joins the workers. Idempotent.
  void shutdown();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fdtune::server
