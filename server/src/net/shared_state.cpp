#include "shared_state.h"

namespace fdtune::server::net_detail {

SharedState::SharedState(Service& service, NetConfig config, AccessPolicy access)
    : service_(service), config_(std::move(config)), access_(std::move(access)) {}

void SharedState::join(const std::shared_ptr<Session>& session) {
  std::lock_guard lock(mutex_);
  sessions_.emplace(session.get(), session);
}

void SharedState::leave(Session* session) {
  std::lock_guard lock(mutex_);
  sessions_.erase(session);
  if (sessions_.empty()) empty_.notify_all();
}

void SharedState::close_all() {
  std::vector<std::weak_ptr<Session>> copy;
  {
    std::lock_guard lock(mutex_);
    copy.reserve(sessions_.size());
    for (const auto& [raw, weak] : sessions_) copy.push_back(weak);
  }
  for (const auto& weak : copy)
    if (const auto session = weak.lock()) session->close();
}

bool SharedState::wait_empty(std::chrono::steady_clock::time_point deadline) {
  std::unique_lock lock(mutex_);
  return empty_.wait_until(lock, deadline, [this] { return sessions_.empty(); });
}

}  // namespace fdtune::server::net_detail
