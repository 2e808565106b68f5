#include "fdtune/server/events.h"

#include <nlohmann/json.hpp>

#include <string_view>
#include <vector>

namespace fdtune::server {

namespace {

// A subscription `wanted` covers `topic` when equal, "*", or the topic's family: "job:7" is in
// "job" and "jobs", "design:3" in "design" and "designs".
bool covers(const std::string& wanted, const std::string& topic) {
  if (wanted == "*" || wanted == topic) return true;
  const auto colon = topic.find(':');
  if (colon == std::string::npos) return false;
  const std::string_view family(topic.data(), colon);
  return wanted == family || (wanted.size() == colon + 1 && wanted.back() == 's' &&
                              std::string_view(wanted.data(), colon) == family);
}

}  // namespace

int EventHub::subscribe(Sink sink) {
  std::lock_guard lock(mutex_);
  const int id = next_id_++;
  subscribers_.emplace(id, Subscriber{std::move(sink), {}});
  return id;
}

void EventHub::unsubscribe(int id) {
  std::lock_guard lock(mutex_);
  subscribers_.erase(id);
}

void EventHub::set_topics(int id, std::set<std::string> topics) {
  std::lock_guard lock(mutex_);
  if (auto it = subscribers_.find(id); it != subscribers_.end()) it->second.topics = std::move(topics);
}

void EventHub::add_topic(int id, const std::string& topic) {
  std::lock_guard lock(mutex_);
  if (auto it = subscribers_.find(id); it != subscribers_.end()) it->second.topics.insert(topic);
}

std::set<std::string> EventHub::topics(int id) {
  std::lock_guard lock(mutex_);
  if (auto it = subscribers_.find(id); it != subscribers_.end()) return it->second.topics;
  return {};
}

void EventHub::publish(const std::string& topic, const std::string& event_json) {
  std::vector<Sink> targets;
  {
    std::lock_guard lock(mutex_);
    for (const auto& [id, s] : subscribers_) {
      for (const auto& wanted : s.topics)
        if (covers(wanted, topic)) {
          targets.push_back(s.sink);
          break;
        }
    }
  }
  if (targets.empty()) return;
  // {"topic":"...", then the event's own members (event_json is an object serialised by the App).
  std::string text = "{\"topic\":" + nlohmann::json(topic).dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
  const auto open = event_json.find('{');
  if (open != std::string::npos) {
    const auto rest = event_json.find_first_not_of(" \t\r\n", open + 1);
    if (rest != std::string::npos && event_json[rest] != '}') text += ",";
    text.append(event_json, open + 1, std::string::npos);
  } else {
    text += "}";
  }
  const auto payload = std::make_shared<const std::string>(std::move(text));
  for (const auto& sink : targets) {
    try {
      sink(payload);
    } catch (...) {
      // A failing sink (closed session) must not stop delivery to the others.
    }
  }
}

}  // namespace fdtune::server
