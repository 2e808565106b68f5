#include "fdtune/server/net.h"

#include "listener.h"
#include "shared_state.h"

#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/address.hpp>

#include <iostream>
#include <mutex>
#include <stdexcept>
#include <thread>

namespace fdtune::server {

namespace asio = boost::asio;
using namespace net_detail;

struct Server::Impl {
  Impl(Service& s, NetConfig c) : service(s), config(std::move(c)) {}
  Service& service;
  NetConfig config;
  asio::io_context ioc;
  std::shared_ptr<SharedState> state;
  std::shared_ptr<Listener> listener;
  std::vector<std::thread> threads;
  std::mutex mutex;  // start/stop
  bool stopped = false;
};

Server::Server(Service& service, NetConfig config) : impl_(std::make_unique<Impl>(service, std::move(config))) {}

Server::~Server() { stop(); }

namespace {

asio::ip::address bind_address(const std::string& host) {
  boost::system::error_code ec;
  const auto address = asio::ip::make_address(host == "localhost" ? "127.0.0.1" : host, ec);
  if (ec) throw std::invalid_argument("host: expected an IP address or localhost, got \"" + host + "\"");
  return address;
}

}  // namespace

void Server::validate(const NetConfig& c) {
  if (c.io_threads < 1 || c.io_threads > 256)
    throw std::invalid_argument("io_threads: expected 1..256, got " + std::to_string(c.io_threads));
  bind_address(c.host);
  AccessPolicy{AccessConfig{c.host, c.port, c.token, c.allowed_hosts}};
}

void Server::start() {
  std::lock_guard lock(impl_->mutex);
  if (impl_->listener) throw std::logic_error("Server::start: already started");
  const NetConfig& c = impl_->config;
  validate(c);  // before anything binds
  AccessConfig access{c.host, c.port, c.token, c.allowed_hosts};
  impl_->listener = std::make_shared<Listener>(impl_->ioc, asio::ip::tcp::endpoint(bind_address(c.host), c.port));
  access.port = impl_->listener->port();
  impl_->state = std::make_shared<SharedState>(impl_->service, c, AccessPolicy(std::move(access)));
  impl_->listener->run(impl_->state);
  for (int i = 0; i < c.io_threads; ++i)
    impl_->threads.emplace_back([this] {
      for (;;) {
        try {
          impl_->ioc.run();
          return;
        } catch (const std::exception& error) {  // a handler threw: log it, keep serving
          std::cerr << "fdtune serve: I/O thread: " << error.what() << "\n";
        }
      }
    });
}

unsigned short Server::port() const { return impl_->listener ? impl_->listener->port() : 0; }

std::string Server::url() const {
  const std::string& host = impl_->config.host;
  std::string shown = host == "0.0.0.0" || host == "::" ? "127.0.0.1" : host;
  if (shown.find(':') != std::string::npos) shown = "[" + shown + "]";
  std::string url = "http://" + shown + ":" + std::to_string(port()) + "/";
  if (!impl_->config.token.empty()) url += "login?token=" + impl_->config.token;
  return url;
}

void Server::stop() {
  std::lock_guard lock(impl_->mutex);
  if (impl_->stopped || !impl_->listener) return;
  impl_->stopped = true;
  impl_->state->stopping = true;
  impl_->listener->stop();
  impl_->state->close_all();
  impl_->state->wait_empty(std::chrono::steady_clock::now() + impl_->config.stop_grace);
  impl_->ioc.stop();
  for (auto& t : impl_->threads) t.join();
  impl_->threads.clear();
  impl_->listener->close_stopped();
}

}  // namespace fdtune::server
