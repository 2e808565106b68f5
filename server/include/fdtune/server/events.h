#pragma once
// The server's event hub: jobs and resource stores publish JSON events on topics; each WebSocket
// session subscribes with a sink and a topic filter. Publishing never blocks on a slow client:
// sinks only queue the shared payload (the WebSocket session owns its write queue).

#include <functional>
#include <memory>
#include <mutex>
#include <set>
#include <string>
#include <unordered_map>

namespace fdtune::server {

class EventHub {
 public:
  /// Receives the serialised event (one JSON text frame). Called outside the hub's lock.
  using Sink = std::function<void(std::shared_ptr<const std::string>)>;

  /// Registers a sink; it receives nothing until topics are set. Returns the subscriber id.
  int subscribe(Sink sink);
  void unsubscribe(int id);
  /// Replaces the subscriber's topics. A topic is "jobs", "job:<id>", "designs", "design:<id>",
  /// "resources", or "*" (all).
  void set_topics(int id, std::set<std::string> topics);
  /// Adds one topic to the subscriber's set (e.g. "design:<id>" after a re-tune request).
  void add_topic(int id, const std::string& topic);
  /// The subscriber's current topics (empty for an unknown id).
  std::set<std::string> topics(int id);
  /// Sends {"topic": topic, ...event} to every subscriber whose topics match (exact topic, its
  /// family before the ':' in the singular or plural — "job:7" is in "job" and "jobs" —, or "*").
  void publish(const std::string& topic, const std::string& event_json);

 private:
  struct Subscriber {
    Sink sink;
    std::set<std::string> topics;
  };
  std::mutex mutex_;
  int next_id_ = 1;
  std::unordered_map<int, Subscriber> subscribers_;
};

}  // namespace fdtune::server
