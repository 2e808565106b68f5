// fdtune serve: the HTTP/WebSocket server (server/: App behind the Beast network layer) until
// SIGINT/SIGTERM; fdtune healthcheck: GET of the health endpoint for Docker's HEALTHCHECK.
// See docs/CLI.md and docs/REMOTE.md.
#include "options.h"

#include "fdtune/server/access.h"
#include "fdtune/server/app.h"
#include "fdtune/server/net.h"

#include <boost/asio/connect.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>

#include <pthread.h>
#include <signal.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <ostream>
#include <string>
#include <vector>

namespace fdtune {
namespace {

namespace fs = std::filesystem;

constexpr const char* kServeHelp =
    "Usage: fdtune serve [--host 127.0.0.1] [--port 8080] [--workspace DIR] [--token TOKEN]\n"
    "                    [--workers N] [--io-threads N] [--web-root DIR] [--allow-host NAMES] [--no-demo]\n"
    "\n"
    "Serves the REST API (/api/v1), the event stream (WebSocket /api/v1/stream) and the web page\n"
    "until SIGINT (Ctrl-C) or SIGTERM; then stops accepting, closes the sessions, cancels running\n"
    "jobs (recorded as cancelled) and exits 0. Prints the URL to open.\n"
    "  --host ADDR        address to bind (default 127.0.0.1). Any non-loopback address needs a token.\n"
    "  --port N           port (default 8080); 0 picks a free port (printed)\n"
    "  --workspace DIR    persistent store (default $XDG_DATA_HOME/fdtune or ~/.local/share/fdtune);\n"
    "                     a new workspace gets the demo FRF sets and design unless --no-demo\n"
    "  --token TOKEN      access token (else $FDTUNE_TOKEN; generated and printed when the host is not\n"
    "                     loopback). Requests then need 'Authorization: Bearer TOKEN' or the cookie set\n"
    "                     by opening /login?token=TOKEN\n"
    "  --workers N        job worker threads (default 1)\n"
    "  --io-threads N     network threads (default 2)\n"
    "  --web-root DIR     static files served at / (default: web/ in the nearest directory above the\n"
    "                     executable that has one: the repository, or the install prefix)\n"
    "  --allow-host NAMES comma-separated extra names accepted in the Host header (else\n"
    "                     $FDTUNE_ALLOW_HOSTS); '*' accepts any (with a token only)\n"
    "glibc's malloc keeps its defaults here (no huge-page re-exec): a long-running server returns\n"
    "freed memory to the system.\n";

constexpr const char* kHealthcheckHelp =
    "Usage: fdtune healthcheck [--url URL]\n"
    "\n"
    "GET URL (default http://127.0.0.1:8080/api/v1/health) with a 5 s deadline: exit 0 on status\n"
    "200, 1 otherwise (Docker's HEALTHCHECK).\n";

int parse_int(const std::string& text, const std::string& option, int low, int high) {
  std::size_t used = 0;
  long v = 0;
  try {
    v = std::stol(text, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (text.empty() || used != text.size() || v < low || v > high)
    throw UsageError(option + ": expected an integer in " + std::to_string(low) + ".." + std::to_string(high) +
                     ", got \"" + text + "\"");
  return static_cast<int>(v);
}

std::string env(const char* name) {
  const char* v = std::getenv(name);
  return v ? v : "";
}

std::vector<std::string> split_names(const std::string& list) {
  std::vector<std::string> names;
  std::size_t start = 0;
  while (start <= list.size()) {
    const auto comma = std::min(list.find(',', start), list.size());
    if (comma > start) names.push_back(list.substr(start, comma - start));
    start = comma + 1;
  }
  return names;
}

fs::path default_workspace() {
  const std::string xdg = env("XDG_DATA_HOME");
  if (!xdg.empty() && fs::path(xdg).is_absolute()) return fs::path(xdg) / "fdtune";
  const std::string home = env("HOME");
  if (home.empty()) throw UsageError("--workspace: HOME is not set; give the workspace directory");
  return fs::path(home) / ".local" / "share" / "fdtune";
}

/// `<dir>/<relative>` for the nearest directory at or above the executable's that has it (the
/// repository for build/bin/fdtune, the prefix for <prefix>/bin/fdtune); empty if none.
fs::path find_beside_executable(const fs::path& relative) {
  std::error_code ec;
  fs::path dir = fs::read_symlink("/proc/self/exe", ec).parent_path();
  for (int up = 0; !ec && up < 4 && !dir.empty(); ++up, dir = dir.parent_path()) {
    std::error_code missing;
    if (fs::is_directory(dir / relative, missing)) return dir / relative;
    if (dir == dir.parent_path()) break;
  }
  return {};
}

/// Blocks SIGINT and SIGTERM in this thread and every thread it starts (they are taken by
/// sigwait); restores the previous mask when destroyed.
class BlockedStopSignals {
 public:
  BlockedStopSignals() {
    sigemptyset(&set_);
    sigaddset(&set_, SIGINT);
    sigaddset(&set_, SIGTERM);
    pthread_sigmask(SIG_BLOCK, &set_, &previous_);
  }
  ~BlockedStopSignals() { pthread_sigmask(SIG_SETMASK, &previous_, nullptr); }
  int wait() const {
    int signal = 0;
    while (sigwait(&set_, &signal) != 0) {
    }
    return signal;
  }

 private:
  sigset_t set_{};
  sigset_t previous_{};
};

int serve(const Parsed& p, std::ostream& out, std::ostream& err) {
  if (!p.positional.empty()) throw UsageError("unexpected argument \"" + p.positional[0] + "\"");
  const auto value = [&](const char* name, std::string fallback) {
    const auto it = p.values.find(name);
    return it == p.values.end() ? fallback : it->second;
  };
  server::NetConfig net;
  net.host = value("--host", "127.0.0.1");
  net.port = static_cast<unsigned short>(parse_int(value("--port", "8080"), "--port", 0, 65535));
  net.io_threads = parse_int(value("--io-threads", "2"), "--io-threads", 1, 64);
  if (p.values.count("--token") && p.values.at("--token").empty()) throw UsageError("--token: empty");
  net.token = value("--token", env("FDTUNE_TOKEN"));
  net.allowed_hosts = split_names(value("--allow-host", env("FDTUNE_ALLOW_HOSTS")));
  const bool generated = net.token.empty() && !server::is_loopback_host(net.host);
  if (generated) net.token = server::generate_token();

  server::AppConfig app_config;
  app_config.workspace = p.values.count("--workspace") ? fs::path(p.values.at("--workspace")) : default_workspace();
  app_config.workers = parse_int(value("--workers", "1"), "--workers", 1, 256);
  app_config.create_demo = !p.flags.count("--no-demo");
  app_config.max_body_bytes = net.body_limit;
  app_config.web_root = p.values.count("--web-root") ? fs::path(p.values.at("--web-root")) : find_beside_executable("web");
  if (app_config.web_root.empty()) throw UsageError("--web-root: no web/ directory found beside the executable; give one");
  app_config.examples_dir = find_beside_executable(fs::path("models") / "examples");

  server::Server::validate(net);  // before the App creates the workspace

  // Before any thread exists, so that every thread inherits the mask and only sigwait sees them.
  const BlockedStopSignals signals;
  server::App app(app_config);
  server::Server http(app, net);
  http.start();
  out << "fdtune serve: workspace " << app_config.workspace.string() << "\n";
  if (generated) out << "fdtune serve: generated an access token (give --token or FDTUNE_TOKEN to choose one)\n";
  out << "fdtune serve: open " << http.url() << "  (Ctrl-C stops)" << std::endl;
  const int signal = signals.wait();
  err << "fdtune serve: " << (signal == SIGINT ? "SIGINT" : "SIGTERM") << ": stopping" << std::endl;
  http.stop();
  app.shutdown();
  err << "fdtune serve: stopped" << std::endl;
  return 0;
}

struct Url {
  std::string host, port, target;
};

Url parse_url(const std::string& url) {
  const std::string scheme = "http://";
  if (url.rfind(scheme, 0) != 0) throw UsageError("--url: expected http://HOST[:PORT]/PATH, got \"" + url + "\"");
  const std::string rest = url.substr(scheme.size());
  const auto slash = rest.find('/');
  const std::string authority = rest.substr(0, slash);
  Url u;
  u.target = slash == std::string::npos ? "/" : rest.substr(slash);
  const auto bracket = authority.find(']');
  const auto colon = authority.rfind(':');
  if (colon != std::string::npos && (bracket == std::string::npos || colon > bracket)) {
    u.host = authority.substr(0, colon);
    u.port = authority.substr(colon + 1);
  } else {
    u.host = authority;
    u.port = "80";
  }
  if (u.host.size() > 1 && u.host.front() == '[' && u.host.back() == ']') u.host = u.host.substr(1, u.host.size() - 2);
  if (u.host.empty()) throw UsageError("--url: no host in \"" + url + "\"");
  parse_int(u.port, "--url port", 1, 65535);
  return u;
}

int healthcheck(const Parsed& p, std::ostream& out, std::ostream& err) {
  namespace asio = boost::asio;
  namespace beast = boost::beast;
  namespace http = beast::http;
  if (!p.positional.empty()) throw UsageError("unexpected argument \"" + p.positional[0] + "\"");
  const std::string url = p.values.count("--url") ? p.values.at("--url") : "http://127.0.0.1:8080/api/v1/health";
  const Url u = parse_url(url);
  asio::io_context ioc;
  beast::tcp_stream stream(ioc);
  http::request<http::empty_body> request{http::verb::get, u.target, 11};
  request.set(http::field::host, (u.host.find(':') != std::string::npos ? "[" + u.host + "]" : u.host) + ":" + u.port);
  request.keep_alive(false);
  http::response<http::string_body> response;
  beast::flat_buffer buffer;
  beast::error_code failure;
  // One 5 s deadline for connect, request and response, each step started by the one before.
  stream.expires_after(std::chrono::seconds(5));
  asio::ip::tcp::resolver resolver(ioc);
  beast::error_code ec;
  const auto endpoints = resolver.resolve(u.host, u.port, ec);
  if (ec) {
    err << "fdtune: healthcheck: " << url << ": " << ec.message() << "\n";
    return 1;
  }
  stream.async_connect(endpoints, [&](beast::error_code connect_ec, const auto&) {
    if ((failure = connect_ec)) return;
    http::async_write(stream, request, [&](beast::error_code write_ec, std::size_t) {
      if ((failure = write_ec)) return;
      http::async_read(stream, buffer, response, [&](beast::error_code read_ec, std::size_t) { failure = read_ec; });
    });
  });
  ioc.run();
  if (failure) {
    err << "fdtune: healthcheck: " << url << ": " << failure.message() << "\n";
    return 1;
  }
  if (response.result_int() != 200) {
    err << "fdtune: healthcheck: " << url << ": status " << response.result_int() << "\n";
    return 1;
  }
  out << "ok: " << url << "\n";
  return 0;
}

}  // namespace

/// Runs `fdtune serve <args...>`; see kServeHelp.
int run_serve_command(const std::vector<std::string>& args, std::ostream& out, std::ostream& err) {
  const Parsed p = parse_options(args, 0,
                                 {"--host", "--port", "--workspace", "--token", "--workers", "--io-threads", "--web-root",
                                  "--allow-host"},
                                 {"--no-demo"});
  if (p.help) {
    out << kServeHelp;
    return 0;
  }
  return serve(p, out, err);
}

/// Runs `fdtune healthcheck <args...>`; see kHealthcheckHelp.
int run_healthcheck_command(const std::vector<std::string>& args, std::ostream& out, std::ostream& err) {
  const Parsed p = parse_options(args, 0, {"--url"}, {});
  if (p.help) {
    out << kHealthcheckHelp;
    return 0;
  }
  return healthcheck(p, out, err);
}

}  // namespace fdtune
