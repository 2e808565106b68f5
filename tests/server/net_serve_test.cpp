// `fdtune serve` as a process around the real App, on a free loopback port: the printed URL, the
// health check, the web page, events of the demo jobs over the WebSocket, the token, and a clean
// stop by SIGTERM/SIGINT (exit 0, running jobs recorded as cancelled, listed so after a restart).
#include "net_client.h"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <map>
#include <regex>
#include <thread>
#include <vector>

extern char** environ;

namespace fdtune::server::test {
namespace {

using nlohmann::json;
namespace fs = std::filesystem;

const std::string kFdtune = std::string(FDTUNE_BINARY_DIR) + "/bin/fdtune";

/// A child process running the fdtune binary with stdout and stderr on a pipe.
class Process {
 public:
  Process(const std::vector<std::string>& args, const std::map<std::string, std::string>& env = {}) {
    int fds[2];
    if (pipe2(fds, O_CLOEXEC) != 0) return;
    std::vector<std::string> environment;
    for (char** e = environ; *e != nullptr; ++e)
      if (std::string(*e).rfind("FDTUNE_", 0) != 0) environment.emplace_back(*e);
    for (const auto& [k, v] : env) environment.push_back(k + "=" + v);
    std::vector<char*> argv{const_cast<char*>(kFdtune.c_str())}, envp;
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    for (auto& e : environment) envp.push_back(e.data());
    envp.push_back(nullptr);
    pid_ = fork();
    if (pid_ == 0) {
      dup2(fds[1], 1);
      dup2(fds[1], 2);
      execve(kFdtune.c_str(), argv.data(), envp.data());
      _exit(127);
    }
    close(fds[1]);
    out_ = fds[0];
  }
  ~Process() {
    if (pid_ > 0 && status_ < 0) {
      kill(pid_, SIGKILL);
      waitpid(pid_, nullptr, 0);
    }
    if (out_ >= 0) close(out_);
  }

  /// Reads output until `pattern` matches (returns the first group) or the timeout.
  std::string wait_for(const std::regex& pattern, std::chrono::milliseconds timeout) {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    std::smatch m;
    while (!std::regex_search(output, m, pattern)) {
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
      if (left.count() <= 0 || !read_some(left)) return "";
    }
    return m[1];
  }
  /// Waits for the exit; the exit status, or -1 (killed) after the timeout.
  int wait(std::chrono::milliseconds timeout) {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    while (std::chrono::steady_clock::now() < deadline) {
      int status = 0;
      if (waitpid(pid_, &status, WNOHANG) == pid_) {
        while (read_some(100ms)) {
        }
        return status_ = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
      }
      read_some(50ms);
    }
    return -1;
  }
  void signal(int sig) { kill(pid_, sig); }

  std::string output;

 private:
  bool read_some(std::chrono::milliseconds timeout) {
    pollfd p{out_, POLLIN, 0};
    if (poll(&p, 1, static_cast<int>(timeout.count())) <= 0) return false;
    char buffer[4096];
    const ssize_t n = read(out_, buffer, sizeof buffer);
    if (n <= 0) return false;
    output.append(buffer, static_cast<std::size_t>(n));
    return true;
  }

  pid_t pid_ = -1;
  int out_ = -1;
  int status_ = -1;
};

struct TempDir {
  TempDir() {
    std::string pattern = (fs::temp_directory_path() / "fdtune-serve-XXXXXX").string();
    path = mkdtemp(pattern.data());
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
  fs::path path;
};

const std::regex kUrl(R"(open (http://127\.0\.0\.1:\d+/\S*))");

unsigned short port_of(const std::string& url) {
  std::smatch m;
  std::regex_search(url, m, std::regex(R"(:(\d+)/)"));
  return static_cast<unsigned short>(std::stoi(m[1]));
}

json get_json(unsigned short port, const std::string& target, const std::string& token = "") {
  Connection c(port);
  auto req = make_request(http::verb::get, target, port);
  if (!token.empty()) req.set(http::field::authorization, "Bearer " + token);
  auto res = c.request(req);
  if (!res || res->result_int() != 200) return nullptr;
  return json::parse(res->body());
}

TEST(ServeBinary, ServesTheAppAndStopsCleanlyOnSigterm) {
  TempDir workspace;
  std::map<std::string, std::string> states;  // job id → state while serving
  {
    Process serve({"serve", "--port", "0", "--workspace", workspace.path.string()});
    const std::string url = serve.wait_for(kUrl, 60s);
    ASSERT_FALSE(url.empty()) << serve.output;
    EXPECT_EQ(url.find("token"), std::string::npos) << "no token on loopback: " << url;
    const unsigned short port = port_of(url);

    Connection c(port);
    auto health = c.request(make_request(http::verb::get, "/api/v1/health", port));
    ASSERT_TRUE(health) << c.error.message();
    EXPECT_EQ(health->result_int(), 200);
    auto page = c.request(make_request(http::verb::get, "/", port));
    ASSERT_TRUE(page);
    EXPECT_EQ(page->result_int(), 200);
    EXPECT_NE(page->body().find("<title>fdtune</title>"), std::string::npos);  // the page of web/
    EXPECT_NE(page->body().find("js/app.js"), std::string::npos);
    auto rebound = make_request(http::verb::get, "/api/v1/models", port);
    rebound.set(http::field::host, "attacker.example:" + std::to_string(port));
    auto refused = c.request(rebound);
    ASSERT_TRUE(refused);
    EXPECT_EQ(refused->result_int(), 403);

    // The demo's jobs stream their progress to a subscriber.
    WsClient ws(port, {.origin = "http://" + loopback_host(port)}, 30000ms);
    ASSERT_TRUE(ws.open()) << ws.error.message();
    ASSERT_FALSE(ws.send(R"({"type":"subscribe","topics":["jobs"]})"));
    const auto ack = ws.receive();
    ASSERT_TRUE(ack) << ws.error.message();
    EXPECT_EQ(json::parse(*ack).at("type"), "subscribed");
    const auto event = ws.receive();
    ASSERT_TRUE(event) << ws.error.message();
    EXPECT_EQ(json::parse(*event).at("topic").get<std::string>().rfind("job", 0), 0u) << *event;

    const json jobs = get_json(port, "/api/v1/jobs");
    ASSERT_TRUE(jobs.is_object()) << serve.output;
    ASSERT_FALSE(jobs.at("items").empty());
    for (const auto& j : jobs.at("items")) states[j.at("id")] = j.at("state");

    const auto t0 = std::chrono::steady_clock::now();
    serve.signal(SIGTERM);
    int queued_events = 0;  // events already on their way arrive first, then the close frame
    while (ws.receive() && queued_events < 100000) ++queued_events;
    EXPECT_EQ(ws.error, websocket::error::closed) << ws.error.message();
    EXPECT_EQ(ws.close_code(), 1001);
    EXPECT_EQ(serve.wait(20s), 0) << serve.output;
    EXPECT_LT(std::chrono::steady_clock::now() - t0, 10s);
    EXPECT_NE(serve.output.find("SIGTERM: stopping"), std::string::npos) << serve.output;
    Connection after(port, 1000ms);
    EXPECT_TRUE(after.error) << "still listening after exit";
  }
  // Restarted on the same workspace: every job that was queued or running is listed as
  // cancelled (or finished), never as interrupted.
  Process again({"serve", "--port", "0", "--workspace", workspace.path.string()});
  const std::string url = again.wait_for(kUrl, 60s);
  ASSERT_FALSE(url.empty()) << again.output;
  const json jobs = get_json(port_of(url), "/api/v1/jobs");
  ASSERT_TRUE(jobs.is_object());
  int was_active = 0;
  for (const auto& j : jobs.at("items")) {
    const std::string id = j.at("id");
    if (!states.count(id) || (states[id] != "running" && states[id] != "queued")) continue;
    ++was_active;
    EXPECT_TRUE(j.at("state") == "cancelled" || j.at("state") == "succeeded") << j.dump();
  }
  EXPECT_GT(was_active, 0) << "the demo jobs were still running at the SIGTERM";
  again.signal(SIGINT);
  EXPECT_EQ(again.wait(20s), 0) << again.output;
}

TEST(ServeBinary, TokenIsRequiredWhenGiven) {
  TempDir workspace;
  const std::string token = "t0ken-for-the-serve-test";
  Process serve({"serve", "--port", "0", "--no-demo", "--workspace", workspace.path.string()}, {{"FDTUNE_TOKEN", token}});
  const std::string url = serve.wait_for(kUrl, 60s);
  ASSERT_FALSE(url.empty()) << serve.output;
  EXPECT_NE(url.find("/login?token=" + token), std::string::npos) << url;
  const unsigned short port = port_of(url);
  EXPECT_TRUE(get_json(port, "/api/v1/models").is_null());
  EXPECT_TRUE(get_json(port, "/api/v1/models", token).is_object());
  WsClient refused(port, {});
  EXPECT_EQ(refused.handshake.result_int(), 401);

  Process ok({"healthcheck", "--url", "http://127.0.0.1:" + std::to_string(port) + "/api/v1/health"});
  EXPECT_EQ(ok.wait(10s), 0) << ok.output;
  serve.signal(SIGTERM);
  EXPECT_EQ(serve.wait(20s), 0) << serve.output;
  Process down({"healthcheck", "--url", "http://127.0.0.1:" + std::to_string(port) + "/api/v1/health"});
  EXPECT_EQ(down.wait(10s), 1) << down.output;
}

TEST(ServeBinary, DefaultWorkspaceFollowsXdgDataHome) {
  TempDir data;
  Process serve({"serve", "--port", "0", "--no-demo"}, {{"XDG_DATA_HOME", data.path.string()}});
  ASSERT_FALSE(serve.wait_for(kUrl, 60s).empty()) << serve.output;
  const fs::path expected = data.path / "fdtune";
  EXPECT_NE(serve.output.find("workspace " + expected.string() + "\n"), std::string::npos) << serve.output;
  EXPECT_TRUE(fs::is_directory(expected));
  serve.signal(SIGTERM);
  EXPECT_EQ(serve.wait(20s), 0) << serve.output;
}

TEST(ServeBinary, BadArgumentsAreUsageErrors) {
  TempDir workspace;
  const std::string w = (workspace.path / "never-created").string();
  for (const std::vector<std::string>& args :
       {std::vector<std::string>{"serve", "--workspace", w, "--port", "70000"},
        {"serve", "--workspace", w, "--workers", "0"},
        {"serve", "--workspace", w, "--host", "::not-an-ip"},
        {"serve", "--workspace", w, "--host", "192.0.2.1", "--allow-host", "*", "--token", ""},
        {"healthcheck", "--url", "ftp://x/"}}) {
    Process p(args);
    EXPECT_EQ(p.wait(10s), 2) << args[1] << " " << args.back() << ": " << p.output;
    EXPECT_NE(p.output.find("fdtune: " + args[0] + ": "), std::string::npos) << p.output;
  }
  EXPECT_FALSE(fs::exists(w));  // refused before the workspace is created
}

}  // namespace
}  // namespace fdtune::server::test
