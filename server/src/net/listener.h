#pragma once
// Accepts TCP connections and starts one HttpSession per connection, each on its own strand.

#include "shared_state.h"

#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/steady_timer.hpp>

#include <memory>

namespace fdtune::server::net_detail {

class Listener : public std::enable_shared_from_this<Listener> {
 public:
  /// Opens, binds and listens; throws std::runtime_error naming the endpoint when that fails.
  Listener(boost::asio::io_context& ioc, boost::asio::ip::tcp::endpoint endpoint);
  unsigned short port() const { return port_; }
  /// Starts accepting; the sessions share `state`.
  void run(std::shared_ptr<SharedState> state);
  /// Thread-safe: closes the acceptor (pending accept ends).
  void stop();
  /// Closes the acceptor at once, for when no I/O thread runs any more (a stop() posted just
  /// before the I/O context stopped may never have run).
  void close_stopped();

 private:
  void do_accept();
  void on_accept(boost::system::error_code ec, boost::asio::ip::tcp::socket socket);

  boost::asio::io_context& ioc_;
  boost::asio::ip::tcp::acceptor acceptor_;
  boost::asio::steady_timer retry_;  ///< pause after a failed accept (e.g. out of descriptors)
  std::shared_ptr<SharedState> state_;
  unsigned short port_ = 0;
};

}  // namespace fdtune::server::net_detail
