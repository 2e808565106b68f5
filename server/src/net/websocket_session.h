#pragma once
// One WebSocket client of /api/v1/stream. It subscribes to the service's events with a sink that
// posts each payload to this WebSocket session's strand; text messages go to
// Service::handle_stream_message and the reply is queued. Writes go through a queue with one
// async_write in flight; a client that lets ws_queue_max bytes pile up is closed (1008).
// Pings and timeouts: Beast's suggested server settings. permessage-deflate is off.

#include "shared_state.h"

#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>

#include <deque>
#include <memory>
#include <string>

namespace fdtune::server::net_detail {

class WebSocketSession : public Session, public std::enable_shared_from_this<WebSocketSession> {
 public:
  WebSocketSession(boost::asio::ip::tcp::socket&& socket, std::shared_ptr<SharedState> state);
  ~WebSocketSession() override;
  /// Answers the upgrade request (already checked by the access policy) and starts reading.
  void run(boost::beast::http::request<boost::beast::http::string_body> request);
  /// Thread-safe: queues one text message.
  void send(std::shared_ptr<const std::string> message);
  /// Thread-safe: closes with 1001 (going away).
  void close() override;

 private:
  void on_accept(boost::beast::error_code ec);
  void do_read();
  void on_read(boost::beast::error_code ec);
  void queue(std::shared_ptr<const std::string> message);
  void do_write();
  void on_write(boost::beast::error_code ec);
  void do_close(boost::beast::websocket::close_reason reason);
  void unsubscribe();

  boost::beast::websocket::stream<boost::beast::tcp_stream> ws_;
  boost::beast::flat_buffer buffer_;
  std::shared_ptr<SharedState> state_;
  std::deque<std::shared_ptr<const std::string>> queue_;
  std::size_t queued_bytes_ = 0;
  int subscriber_ = 0;
  bool accepting_ = true;  ///< the handshake's response is being written
  bool open_ = false;
  bool closing_ = false;
};

}  // namespace fdtune::server::net_detail
