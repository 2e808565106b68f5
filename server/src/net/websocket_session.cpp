#include "websocket_session.h"

#include "http_session.h"

#include <boost/asio/dispatch.hpp>
#include <boost/asio/post.hpp>

namespace fdtune::server::net_detail {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;

WebSocketSession::WebSocketSession(asio::ip::tcp::socket&& socket, std::shared_ptr<SharedState> state)
    : ws_(std::move(socket)), state_(std::move(state)) {}

WebSocketSession::~WebSocketSession() {
  unsubscribe();
  state_->leave(this);
}

void WebSocketSession::run(http::request<http::string_body> request) {
  state_->join(shared_from_this());
  ws_.set_option(websocket::stream_base::timeout::suggested(beast::role_type::server));
  ws_.set_option(websocket::stream_base::decorator(
      [](websocket::response_type& response) { response.set(http::field::server, kServerName); }));
  // Boost 1.74's permessage-deflate lacks a later memory-safety fix: keep it off explicitly.
  websocket::permessage_deflate deflate;
  deflate.server_enable = false;
  deflate.client_enable = false;
  ws_.set_option(deflate);
  ws_.read_message_max(state_->config().ws_message_max);
  auto shared_request = std::make_shared<http::request<http::string_body>>(std::move(request));
  asio::dispatch(ws_.get_executor(), [self = shared_from_this(), shared_request] {
    self->ws_.async_accept(*shared_request, [self, shared_request](beast::error_code ec) { self->on_accept(ec); });
  });
}

void WebSocketSession::send(std::shared_ptr<const std::string> message) {
  asio::post(ws_.get_executor(),
             [self = shared_from_this(), message = std::move(message)]() mutable { self->queue(std::move(message)); });
}

void WebSocketSession::close() {
  asio::post(ws_.get_executor(), [self = shared_from_this()] {
    if (self->open_) {
      self->do_close(websocket::close_code::going_away);
    } else if (!self->accepting_) {
      beast::error_code ignored;
      beast::get_lowest_layer(self->ws_).socket().close(ignored);
    }
    // While the handshake is in flight the client may already hold the 101: on_accept sees
    // `stopping` and closes with 1001 (the handshake timeout and stop_grace bound the wait).
  });
}

void WebSocketSession::on_accept(beast::error_code ec) {
  accepting_ = false;
  if (ec) return;  // the handshake failed; the session ends
  open_ = true;
  std::weak_ptr<WebSocketSession> weak = shared_from_this();
  subscriber_ = state_->service().events().subscribe([weak](std::shared_ptr<const std::string> message) {
    if (const auto self = weak.lock()) self->send(std::move(message));
  });
  if (state_->stopping) {
    do_close(websocket::close_code::going_away);
    return;
  }
  do_read();
}

void WebSocketSession::do_read() {
  ws_.async_read(buffer_, [self = shared_from_this()](beast::error_code ec, std::size_t) { self->on_read(ec); });
}

void WebSocketSession::on_read(beast::error_code ec) {
  if (ec) {
    // Closed by the peer or by us, a timeout, or too big a message (Beast has then sent 1009).
    open_ = false;
    unsubscribe();
    return;
  }
  std::string reply;
  if (ws_.got_text()) {
    const std::string text = beast::buffers_to_string(buffer_.data());
    buffer_.consume(buffer_.size());
    try {
      reply = state_->service().handle_stream_message(subscriber_, text);
    } catch (const std::exception&) {
      reply = R"({"type":"error","status":500,"detail":"the message could not be handled; the stream stays open"})";
    }
  } else {
    buffer_.consume(buffer_.size());
    reply = R"({"type":"error","status":415,"detail":"binary messages are not accepted: send JSON text"})";
  }
  if (!reply.empty()) queue(std::make_shared<const std::string>(std::move(reply)));
  do_read();
}

void WebSocketSession::queue(std::shared_ptr<const std::string> message) {
  if (!open_ || closing_) return;
  if (queued_bytes_ + message->size() > state_->config().ws_queue_max) {
    do_close({websocket::close_code::policy_error, "client too slow: send queue full"});
    return;
  }
  queued_bytes_ += message->size();
  queue_.push_back(std::move(message));
  if (queue_.size() == 1) do_write();
}

void WebSocketSession::do_write() {
  ws_.text(true);
  ws_.async_write(asio::buffer(*queue_.front()),
                  [self = shared_from_this()](beast::error_code ec, std::size_t) { self->on_write(ec); });
}

void WebSocketSession::on_write(beast::error_code ec) {
  if (ec) {
    open_ = false;
    queue_.clear();
    queued_bytes_ = 0;
    unsubscribe();
    return;
  }
  queued_bytes_ -= queue_.front()->size();
  queue_.pop_front();
  if (!queue_.empty() && !closing_) do_write();
}

void WebSocketSession::do_close(websocket::close_reason reason) {
  if (closing_) return;
  closing_ = true;
  unsubscribe();
  ws_.async_close(reason, [self = shared_from_this()](beast::error_code) {});
}

void WebSocketSession::unsubscribe() {
  if (subscriber_ == 0) return;
  state_->service().events().unsubscribe(subscriber_);
  subscriber_ = 0;
}

}  // namespace fdtune::server::net_detail
