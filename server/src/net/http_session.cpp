#include "http_session.h"

#include "websocket_session.h"

#include "fdtune/server/problem.h"

#include <boost/asio/dispatch.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/write.hpp>
#include <boost/beast/websocket/rfc6455.hpp>

#include <cctype>
#include <ctime>

namespace fdtune::server::net_detail {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
using tcp = asio::ip::tcp;

namespace {

constexpr std::size_t kDrainBytes = 4096;
constexpr std::chrono::seconds kDrainTime{2};

std::string lower(std::string_view s) {
  std::string out(s);
  for (char& c : out) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return out;
}

/// IMF-fixdate (RFC 9110 5.6.7) of now.
std::string http_date() {
  const std::time_t now = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&now, &tm);
  char text[64];
  std::strftime(text, sizeof text, "%a, %d %b %Y %H:%M:%S GMT", &tm);
  return text;
}

Request to_request(HttpSession::BeastRequest& beast_request, const std::string& remote) {
  Request request;
  request.method = std::string(beast_request.method_string());
  request.target = std::string(beast_request.target());
  for (const auto& field : beast_request) {
    auto [it, fresh] = request.headers.emplace(lower(std::string(field.name_string())), std::string(field.value()));
    if (!fresh) it->second += (it->first == "cookie" ? "; " : ", ") + std::string(field.value());
  }
  request.body = std::move(beast_request.body());
  request.remote = remote;
  return request;
}

HttpSession::BeastResponse to_beast(Response&& response, unsigned version, bool keep_alive, bool head) {
  HttpSession::BeastResponse res{static_cast<http::status>(response.status), version};
  res.set(http::field::server, kServerName);
  res.set(http::field::date, http_date());
  const bool bodiless = response.status / 100 == 1 || response.status == 204 || response.status == 304;
  if (!bodiless && (!response.body.empty() || head)) res.set(http::field::content_type, response.content_type);
  for (auto& [name, value] : response.headers) res.insert(name, value);
  res.keep_alive(keep_alive);
  if (bodiless) {
    res.prepare_payload();
  } else if (head) {
    res.content_length(response.body.size());
  } else {
    res.body() = std::move(response.body);
    res.prepare_payload();
  }
  return res;
}

Response problem(int status, const std::string& title, const std::string& detail, const std::string& instance) {
  Problem p;
  p.status = status;
  p.title = title;
  p.detail = detail;
  p.instance = instance;
  Response r;
  r.status = status;
  r.content_type = kProblemContentType;
  r.body = to_problem_json(p);
  return r;
}

}  // namespace

HttpSession::HttpSession(tcp::socket&& socket, std::shared_ptr<SharedState> state)
    : stream_(std::move(socket)), state_(std::move(state)) {
  beast::error_code ec;
  const auto peer = stream_.socket().remote_endpoint(ec);
  if (!ec) remote_ = peer.address().to_string() + ":" + std::to_string(peer.port());
}

HttpSession::~HttpSession() { state_->leave(this); }

void HttpSession::run() {
  state_->join(shared_from_this());
  asio::dispatch(stream_.get_executor(), [self = shared_from_this()] { self->do_read(); });
}

void HttpSession::close() {
  asio::post(stream_.get_executor(), [self = shared_from_this()] { self->abort(); });
}

void HttpSession::do_read() {
  if (reading_ || closing_ || read_closed_ || pending_upgrade_ || queue_.size() >= state_->config().pipeline_limit)
    return;
  reading_ = true;
  parser_.emplace();
  parser_->header_limit(static_cast<std::uint32_t>(state_->config().header_limit));
  parser_->body_limit(state_->config().body_limit);
  if (buffer_.size() > 0) {  // a pipelined request is already here
    read_request();
    return;
  }
  // Keep-alive: wait for the first bytes of the next request with the idle timeout.
  stream_.expires_after(state_->config().idle_timeout);
  stream_.async_read_some(buffer_.prepare(kDrainBytes),
                          [self = shared_from_this()](beast::error_code ec, std::size_t bytes) {
                            self->on_first_bytes(ec, bytes);
                          });
}

void HttpSession::on_first_bytes(beast::error_code ec, std::size_t bytes) {
  buffer_.commit(bytes);
  if (read_after_close(ec)) return;
  if (ec) {
    reading_ = false;
    if (ec == asio::error::eof) {
      read_closed_ = true;
      if (!writing_ && queue_.empty()) shutdown();
      return;
    }
    abort();  // idle timeout, reset, or closed by stop()
    return;
  }
  read_request();
}

void HttpSession::read_request() {
  // One deadline for the whole request, however slowly its bytes arrive.
  stream_.expires_after(state_->config().request_timeout);
  http::async_read_header(stream_, buffer_, *parser_,
                          [self = shared_from_this()](beast::error_code ec, std::size_t) { self->on_header(ec); });
}

void HttpSession::on_header(beast::error_code ec) {
  if (read_ended(ec)) return;
  // curl and others wait (1 s) for "100 Continue" before sending a body.
  const auto expect = parser_->get()[http::field::expect];
  if (beast::iequals(expect, "100-continue") && !writing_ && queue_.empty()) {
    static constexpr char kContinue[] = "HTTP/1.1 100 Continue\r\n\r\n";
    writing_ = true;
    asio::async_write(stream_, asio::buffer(kContinue, sizeof kContinue - 1),
                      [self = shared_from_this()](beast::error_code write_ec, std::size_t) {
                        self->writing_ = false;
                        if (write_ec) self->abort();
                        else self->do_write();
                      });
  }
  http::async_read(stream_, buffer_, *parser_,
                   [self = shared_from_this()](beast::error_code read_ec, std::size_t) { self->on_read(read_ec); });
}

void HttpSession::on_read(beast::error_code ec) {
  if (read_ended(ec)) return;
  reading_ = false;
  answer(parser_->release());
  do_read();
}

bool HttpSession::read_ended(beast::error_code ec) {
  if (read_after_close(ec)) return true;
  if (ec) on_read_error(ec);
  return static_cast<bool>(ec);
}

void HttpSession::on_read_error(beast::error_code ec) {
  reading_ = false;
  const std::string instance = parser_ && parser_->is_header_done() ? std::string(parser_->get().target()) : "";
  if (ec == http::error::end_of_stream) {
    read_closed_ = true;
    if (!writing_ && queue_.empty()) shutdown();
  } else if (ec == http::error::header_limit) {
    refuse(431, "Request header fields too large",
           "the request line and headers exceed " + std::to_string(state_->config().header_limit) + " bytes");
  } else if (ec == http::error::body_limit) {
    refuse(413, "Content too large",
           "the request body exceeds " + std::to_string(state_->config().body_limit) + " bytes");
  } else if (ec.category() == http::make_error_code(http::error::bad_method).category()) {
    refuse(400, "Malformed request", "HTTP parse error: " + ec.message());
  } else {
    abort();  // request timeout (a slow client), reset, or closed by stop()
  }
}

void HttpSession::answer(BeastRequest&& beast_request) {
  const unsigned version = beast_request.version();
  const bool keep_alive = beast_request.keep_alive() && !state_->stopping;
  const bool head = beast_request.method() == http::verb::head;
  const bool is_upgrade = beast::websocket::is_upgrade(beast_request);
  const std::string path(beast_request.target().substr(0, beast_request.target().find('?')));
  if (is_upgrade && path == kStreamPath) {
    Request request = to_request(beast_request, remote_);
    if (auto refusal = state_->access().check(request, true)) {
      queue(to_beast(std::move(*refusal), version, false, false));
    } else if (state_->stopping) {
      queue(to_beast(problem(503, "Stopping", "the server is shutting down", path), version, false, false));
    } else if (queue_.empty() && !writing_) {
      upgrade(std::move(beast_request));
    } else {
      pending_upgrade_ = std::move(beast_request);  // after the responses before it
    }
    return;
  }
  Request request = to_request(beast_request, remote_);
  Response response;
  if (auto refusal = state_->access().check(request, false)) {
    response = std::move(*refusal);
  } else if (is_upgrade) {
    response = problem(404, "Not found", std::string("WebSocket upgrades are served at ") + kStreamPath, path);
  } else {
    try {
      response = state_->service().handle(request);
    } catch (const std::exception& error) {
      response = Response{};
      const Problem p = problem_from_exception(error, path);
      response.status = p.status;
      response.content_type = kProblemContentType;
      response.body = to_problem_json(p);
    }
  }
  queue(to_beast(std::move(response), version, keep_alive, head));
}

void HttpSession::upgrade(BeastRequest&& request) {
  // The socket leaves this HTTP session (which ends) for a WebSocket session.
  closing_ = true;
  std::make_shared<WebSocketSession>(stream_.release_socket(), state_)->run(std::move(request));
}

void HttpSession::refuse(int status, const std::string& title, const std::string& detail) {
  closing_ = true;  // read no more: the rest of the stream is not trustworthy
  queue(to_beast(problem(status, title, detail, ""), 11, false, false));
}

void HttpSession::queue(BeastResponse&& response) {
  queue_.push_back(std::make_shared<BeastResponse>(std::move(response)));
  if (!writing_) do_write();
}

void HttpSession::do_write() {
  if (writing_ || queue_.empty()) return;
  writing_ = true;
  stream_.expires_after(state_->config().write_timeout);
  const auto& response = queue_.front();
  http::async_write(stream_, *response,
                    [self = shared_from_this(), keep_alive = response->keep_alive()](beast::error_code ec, std::size_t) {
                      self->on_write(ec, keep_alive);
                    });
}

void HttpSession::on_write(beast::error_code ec, bool keep_alive) {
  writing_ = false;
  if (ec) {
    abort();
    return;
  }
  queue_.pop_front();
  if (!keep_alive) {
    queue_.clear();
    shutdown();
    return;
  }
  if (!queue_.empty()) {
    do_write();
  } else if (pending_upgrade_) {
    BeastRequest request = std::move(*pending_upgrade_);
    pending_upgrade_.reset();
    upgrade(std::move(request));
    return;
  } else if (read_closed_) {
    shutdown();
    return;
  }
  do_read();  // resumes reading if the pipeline queue was full
}

bool HttpSession::read_after_close(beast::error_code ec) {
  if (!closing_) return false;
  reading_ = false;
  if (ec) {
    abort();
  } else {
    stream_.expires_after(kDrainTime);
    drain();
  }
  return true;
}

void HttpSession::shutdown() {
  closing_ = true;
  beast::error_code ignored;
  stream_.socket().shutdown(tcp::socket::shutdown_send, ignored);
  if (reading_) return;  // a pending read ends the connection when it completes
  stream_.expires_after(kDrainTime);
  drain();
}

void HttpSession::drain() {
  buffer_.clear();
  stream_.async_read_some(buffer_.prepare(kDrainBytes), [self = shared_from_this()](beast::error_code ec, std::size_t) {
    if (ec) self->abort();
    else self->drain();
  });
}

void HttpSession::abort() {
  closing_ = true;
  beast::error_code ignored;
  stream_.socket().close(ignored);
}

}  // namespace fdtune::server::net_detail
