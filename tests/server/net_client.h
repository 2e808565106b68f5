#pragma once
// Blocking HTTP and WebSocket clients for the network tests (Boost.Beast). Every operation has a
// deadline: it runs asynchronously on the client's own io_context with the tcp_stream's timeout,
// so a test can never hang on the server.

#include <boost/asio/connect.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/write.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>

#include <chrono>
#include <functional>
#include <optional>
#include <string>
#include <utility>

namespace fdtune::server::test {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
using tcp = asio::ip::tcp;
using namespace std::chrono_literals;

using HttpRequest = http::request<http::string_body>;
using HttpResponse = http::response<http::string_body>;

/// "127.0.0.1:PORT", the Host a loopback client sends.
inline std::string loopback_host(unsigned short port) { return "127.0.0.1:" + std::to_string(port); }

/// A request with Host set to the loopback address.
inline HttpRequest make_request(http::verb method, const std::string& target, unsigned short port,
                                std::string body = "") {
  HttpRequest req{method, target, 11};
  req.set(http::field::host, loopback_host(port));
  if (!body.empty() || method == http::verb::post || method == http::verb::put) {
    req.body() = std::move(body);
    req.prepare_payload();
  }
  return req;
}

/// Starts one asynchronous operation (start(handler)) and runs `ioc` until it completes (the
/// stream's expiry bounds the wait); returns its error code.
template <class Start>
beast::error_code run_to_completion(asio::io_context& ioc, Start& start) {
  beast::error_code result;
  start([&](beast::error_code ec, auto&&...) { result = ec; });
  ioc.restart();
  ioc.run();
  return result;
}

/// The clients' own io_context, which every blocking operation runs.
class Runner {
 protected:
  template <class Start>
  beast::error_code run(Start start) {
    return run_to_completion(ioc_, start);
  }
  asio::io_context ioc_;
};

/// One TCP connection to 127.0.0.1:port.
class Connection : private Runner {
 public:
  explicit Connection(unsigned short port, std::chrono::milliseconds timeout = 5000ms) : stream_(ioc_), timeout_(timeout) {
    stream_.expires_after(timeout_);
    error = run([&](auto done) { stream_.async_connect(tcp::endpoint(asio::ip::make_address("127.0.0.1"), port), done); });
  }

  /// Writes raw bytes.
  beast::error_code write(const std::string& bytes) {
    stream_.expires_after(timeout_);
    return run([&](auto done) { asio::async_write(stream_, asio::buffer(bytes), done); });
  }
  beast::error_code write(HttpRequest& req) {
    stream_.expires_after(timeout_);
    return run([&](auto done) { http::async_write(stream_, req, done); });
  }
  /// Reads one response; nullopt on error (see `error`).
  std::optional<HttpResponse> read() {
    HttpResponse res;
    http::response_parser<http::string_body> parser;
    parser.body_limit(1u << 30);
    stream_.expires_after(timeout_);
    error = run([&](auto done) { http::async_read(stream_, buffer_, parser, done); });
    if (error) return std::nullopt;
    return parser.release();
  }
  /// Reads one message into `parser` (e.g. a response_parser with skip(true) for HEAD).
  template <class Parser>
  beast::error_code read_into(Parser& parser) {
    stream_.expires_after(timeout_);
    return error = run([&](auto done) { http::async_read(stream_, buffer_, parser, done); });
  }
  std::optional<HttpResponse> request(HttpRequest req) {
    if ((error = write(req))) return std::nullopt;
    return read();
  }
  /// Waits up to `wait` for the server to end the connection: true on EOF or reset, false if the
  /// connection is still open (timeout) or data arrived.
  bool closed_by_peer(std::chrono::milliseconds wait) {
    char byte;
    stream_.expires_after(wait);
    error = run([&](auto done) { stream_.async_read_some(asio::buffer(&byte, 1), done); });
    return error && error != beast::error::timeout;
  }
  beast::tcp_stream& stream() { return stream_; }

  beast::error_code error;

 private:
  beast::tcp_stream stream_;
  beast::flat_buffer buffer_;
  std::chrono::milliseconds timeout_;
};

/// One WebSocket client of ws://127.0.0.1:port/target.
class WsClient : private Runner {
 public:
  struct Options {
    std::string host = "";           ///< Host header ("" = 127.0.0.1:port)
    std::string origin = "";         ///< Origin header ("" = none)
    std::string authorization = "";  ///< Authorization header ("" = none)
    std::string cookie = "";         ///< Cookie header ("" = none)
    std::string target = "/api/v1/stream";
  };

  WsClient(unsigned short port, const Options& options, std::chrono::milliseconds timeout = 5000ms)
      : ws_(ioc_), timeout_(timeout) {
    auto& lowest = beast::get_lowest_layer(ws_);
    lowest.expires_after(timeout_);
    error = run([&](auto done) { lowest.async_connect(tcp::endpoint(asio::ip::make_address("127.0.0.1"), port), done); });
    if (error) return;
    ws_.set_option(websocket::stream_base::decorator([options](websocket::request_type& req) {
      if (!options.origin.empty()) req.set(http::field::origin, options.origin);
      if (!options.authorization.empty()) req.set(http::field::authorization, options.authorization);
      if (!options.cookie.empty()) req.set(http::field::cookie, options.cookie);
    }));
    lowest.expires_after(timeout_);
    const std::string host = options.host.empty() ? loopback_host(port) : options.host;
    error = run([&](auto done) { ws_.async_handshake(handshake, host, options.target, done); });
  }

  bool open() const { return !error && ws_.is_open(); }

  beast::error_code send(const std::string& text) {
    beast::get_lowest_layer(ws_).expires_after(timeout_);
    ws_.text(true);
    return error = run([&](auto done) { ws_.async_write(asio::buffer(text), done); });
  }
  /// The next message; nullopt on error or close (see `error`, close_code()).
  std::optional<std::string> receive() {
    beast::flat_buffer buffer;
    beast::get_lowest_layer(ws_).expires_after(timeout_);
    error = run([&](auto done) { ws_.async_read(buffer, done); });
    if (error) return std::nullopt;
    return beast::buffers_to_string(buffer.data());
  }
  /// The close code the server sent (after receive() failed with websocket::error::closed).
  int close_code() const { return static_cast<int>(ws_.reason().code); }
  void close() {
    if (!ws_.is_open()) return;
    beast::get_lowest_layer(ws_).expires_after(timeout_);
    error = run([&](auto done) { ws_.async_close(websocket::close_code::normal, done); });
  }

  websocket::response_type handshake;  ///< the server's handshake response (status 101, or the refusal)
  beast::error_code error;

 private:
  websocket::stream<beast::tcp_stream> ws_;
  std::chrono::milliseconds timeout_;
};

}  // namespace fdtune::server::test
