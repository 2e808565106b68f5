#pragma once
// One HTTP/1.1 connection: keep-alive, pipelined requests answered in order (reading pauses while
// pipeline_limit responses wait), the header/body limits and the idle/request/write timeouts of
// NetConfig. A WebSocket upgrade of /api/v1/stream hands the socket to a WebSocketSession.

#include "shared_state.h"

#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>

#include <deque>
#include <memory>
#include <optional>
#include <string>

namespace fdtune::server::net_detail {

/// Path of the event stream (WebSocket).
inline constexpr const char* kStreamPath = "/api/v1/stream";
/// The Server header of every response and handshake.
inline constexpr const char* kServerName = "fdtune";

class HttpSession : public Session, public std::enable_shared_from_this<HttpSession> {
 public:
  using Body = boost::beast::http::string_body;
  using BeastRequest = boost::beast::http::request<Body>;
  using BeastResponse = boost::beast::http::response<Body>;

  HttpSession(boost::asio::ip::tcp::socket&& socket, std::shared_ptr<SharedState> state);
  ~HttpSession() override;
  void run();
  void close() override;

 private:
  void do_read();
  void on_first_bytes(boost::beast::error_code ec, std::size_t bytes);
  void read_request();
  void on_header(boost::beast::error_code ec);
  void on_read(boost::beast::error_code ec);
  /// A read that failed: the answer for a limit or a malformed request, else the connection ends.
  void on_read_error(boost::beast::error_code ec);
  /// After a header or request read: true if the session is closing or the read failed (handled).
  bool read_ended(boost::beast::error_code ec);
  void answer(BeastRequest&& request);
  void upgrade(BeastRequest&& request);
  /// Queues an error response and closes the connection after it.
  void refuse(int status, const std::string& title, const std::string& detail);
  void queue(BeastResponse&& response);
  void do_write();
  void on_write(boost::beast::error_code ec, bool keep_alive);
  /// Graceful close: FIN, then read and discard what the client still sends for a moment, so that
  /// a client still uploading a refused body reads the answer instead of a reset.
  void shutdown();
  void drain();
  /// A read that completes after shutdown() began: drains (or ends on error). True if so.
  bool read_after_close(boost::beast::error_code ec);
  void abort();

  boost::beast::tcp_stream stream_;
  boost::beast::flat_buffer buffer_;
  std::shared_ptr<SharedState> state_;
  std::optional<boost::beast::http::request_parser<Body>> parser_;
  std::deque<std::shared_ptr<BeastResponse>> queue_;
  std::optional<BeastRequest> pending_upgrade_;  ///< waits for the queued responses
  std::string remote_;
  bool reading_ = false;
  bool writing_ = false;
  bool read_closed_ = false;  ///< the client sent FIN (or will be sent no more requests)
  bool closing_ = false;
};

}  // namespace fdtune::server::net_detail
