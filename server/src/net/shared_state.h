#pragma once
// What every session of one server shares: the service, the limits, the access policy and the
// registry of live sessions (so that stop() can close them). The registry's lock is held only to
// copy or change the list; closing happens outside it.

#include "fdtune/server/access.h"
#include "fdtune/server/net.h"
#include "fdtune/server/service.h"

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <memory>
#include <mutex>
#include <unordered_map>
#include <vector>

namespace fdtune::server::net_detail {

/// A live connection: an HTTP session or, after the upgrade, a WebSocket session.
class Session {
 public:
  virtual ~Session() = default;
  /// Thread-safe: posts the close to the session's strand.
  virtual void close() = 0;
};

class SharedState {
 public:
  SharedState(Service& service, NetConfig config, AccessPolicy access);

  Service& service() { return service_; }
  const NetConfig& config() const { return config_; }
  const AccessPolicy& access() const { return access_; }

  void join(const std::shared_ptr<Session>& session);
  void leave(Session* session);
  /// Closes every live session (the list is copied under the lock, closed outside it).
  void close_all();
  /// Waits until no session is left or the deadline passes; true if none is left.
  bool wait_empty(std::chrono::steady_clock::time_point deadline);

  /// Set by stop(): sessions answer with `Connection: close` and new upgrades are refused.
  std::atomic<bool> stopping{false};

 private:
  Service& service_;
  const NetConfig config_;
  const AccessPolicy access_;
  std::mutex mutex_;
  std::condition_variable empty_;
  std::unordered_map<Session*, std::weak_ptr<Session>> sessions_;
};

}  // namespace fdtune::server::net_detail
