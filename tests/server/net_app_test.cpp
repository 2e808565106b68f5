// The real App behind the real network layer on a free loopback port, driven only over HTTP and
// WebSocket connections: measure on a small grid, design on the measured set, analyze and simulate
// the design, cancel a long measurement (the engine stops within 1 s of the DELETE, the subscriber
// sees the state change), restart on the same workspace and list everything again.
#include "net_client.h"

#include "fdtune/server/app.h"
#include "fdtune/server/net.h"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <memory>
#include <set>
#include <sstream>
#include <thread>

namespace fdtune::server::test {
namespace {

using nlohmann::json;
namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

const fs::path kSource = FDTUNE_SOURCE_DIR;

/// An App on `workspace` (no demo, 1 worker) served on a free loopback port.
struct LiveServer {
  static AppConfig config(const fs::path& workspace) {
    AppConfig c;
    c.workspace = workspace;
    c.web_root = kSource / "web";
    c.workers = 1;
    c.queue_capacity = 4;
    c.create_demo = false;
    return c;
  }
  explicit LiveServer(const fs::path& workspace) : app(config(workspace)), server(app, net_config()) { server.start(); }
  static NetConfig net_config() {
    NetConfig c;
    c.host = "127.0.0.1";
    c.port = 0;
    return c;
  }
  unsigned short port() const { return server.port(); }

  App app;  // declared first: the server refers to it and is destroyed before it
  Server server;
};

/// One request over a fresh connection; the status and the body parsed as JSON (null if not JSON).
struct Reply {
  int status = 0;
  json body;
};

Reply call(unsigned short port, http::verb method, const std::string& target, const json& body = nullptr) {
  Connection c(port, 10000ms);
  auto req = make_request(method, target, port, body.is_null() ? "" : body.dump());
  if (!body.is_null()) req.set(http::field::content_type, "application/json");
  auto res = c.request(req);
  if (!res) return {0, json(c.error.message())};
  return {static_cast<int>(res->result_int()), json::parse(res->body(), nullptr, false)};
}

/// Polls the job over HTTP until it has finished (or the timeout passes); returns its record.
json wait_job(unsigned short port, const std::string& id, std::chrono::seconds timeout = 300s) {
  const auto deadline = Clock::now() + timeout;
  for (;;) {
    const Reply r = call(port, http::verb::get, "/api/v1/jobs/" + id);
    if (r.status != 200 || !r.body["finished"].is_null() || Clock::now() > deadline) return r.body;
    std::this_thread::sleep_for(100ms);
  }
}

/// Posts a job and waits for it; its final record ({} when the POST was refused).
json run_job(unsigned short port, const json& body) {
  const Reply posted = call(port, http::verb::post, "/api/v1/jobs", body);
  if (posted.status != 202) {
    ADD_FAILURE() << "POST /api/v1/jobs " << body.value("kind", "") << ": " << posted.status << " " << posted.body.dump();
    return json::object();
  }
  return wait_job(port, posted.body.at("id"));
}

std::set<std::string> ids_of(unsigned short port, const std::string& kind) {
  const Reply r = call(port, http::verb::get, "/api/v1/" + kind);
  std::set<std::string> ids;
  if (r.status != 200) return ids;
  for (const auto& item : r.body.at("items")) ids.insert(item.at("id").get<std::string>());
  return ids;
}

struct Workspace {
  Workspace() : path(fs::temp_directory_path() / ("fdtune_net_app_" + std::to_string(::getpid()))) { fs::remove_all(path); }
  ~Workspace() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
  fs::path path;
};

json robust_spec(const std::string& frf_id) {
  std::ifstream in(kSource / "models/examples/arm_design_spec_robust.json");
  std::stringstream text;
  text << in.rdbuf();
  json spec = json::parse(text.str());
  spec["frf"] = {{"id", frf_id}};
  return spec;
}

TEST(NetApp, MeasureDesignSimulateCancelRestartListAgainOverRealSockets) {
  Workspace workspace;
  std::string frf, spec = "net-spec", design, run, cancelled;
  std::set<std::string> succeeded;
  {
    LiveServer live(workspace.path);
    const unsigned short port = live.port();

    // Measure on a two-point grid of the simulated arm.
    const json measure = {{"kind", "measure"},
                          {"name", "two points"},
                          {"model", "cylindrical"},
                          {"compensation", false},
                          {"grid", {{{"name", "near"}, {"r_m", 0.30}, {"h_m", 0.3}}, {{"name", "far"}, {"r_m", 0.45}, {"h_m", 0.3}}}}};
    json done = run_job(port, measure);
    ASSERT_EQ(done.value("state", ""), "succeeded") << done.dump();
    succeeded.insert(done.at("id").get<std::string>());
    frf = done.at("result").at("frf");
    const Reply set = call(port, http::verb::get, "/api/v1/frfs/" + frf);
    ASSERT_EQ(set.status, 200);
    ASSERT_EQ(set.body.at("operating_points").size(), 2u);

    // Design on the measured set (the spec references it by id), then simulate the design.
    const Reply put = call(port, http::verb::put, "/api/v1/specs/" + spec, robust_spec(frf));
    ASSERT_EQ(put.status / 100, 2) << put.body.dump();
    done = run_job(port, {{"kind", "design"}, {"name", "net design"}, {"spec", spec}});
    ASSERT_EQ(done.value("state", ""), "succeeded") << done.dump();
    succeeded.insert(done.at("id").get<std::string>());
    design = done.at("result").at("design");
    EXPECT_EQ(call(port, http::verb::get, "/api/v1/designs/" + design + "/sigma").status, 200);
    // Analyze the design on its FRF set: the loop verdict per point is the design's own.
    done = run_job(port, {{"kind", "analyze"}, {"design", design}});
    ASSERT_EQ(done.value("state", ""), "succeeded") << done.dump();
    succeeded.insert(done.at("id").get<std::string>());
    const json analysis = done.at("result").at("analysis");
    const json designed = call(port, http::verb::get, "/api/v1/designs/" + design).body;
    ASSERT_EQ(analysis.at("operating_points").size(), 2u) << analysis.dump();
    ASSERT_EQ(designed.at("operating_points").size(), 2u);
    for (std::size_t i = 0; i < 2; ++i) {
      EXPECT_EQ(analysis["operating_points"][i].at("name"), designed["operating_points"][i].at("name"));
      EXPECT_EQ(analysis["operating_points"][i].at("stable"), designed["operating_points"][i].at("stable"));
    }
    done = run_job(port, {{"kind", "simulate"}, {"design", design}, {"hilbert_order", 1}, {"compensation", false}});
    ASSERT_EQ(done.value("state", ""), "succeeded") << done.dump();
    succeeded.insert(done.at("id").get<std::string>());
    run = done.at("result").at("run");
    EXPECT_EQ(call(port, http::verb::get, "/api/v1/runs/" + run + "/trace?max_points=50").status, 200);

    // Cancel: the 15-point default grid runs for minutes. A WebSocket client subscribed to the
    // job sees it running, then cancelled within 1 s of the DELETE.
    const Reply posted = call(port, http::verb::post, "/api/v1/jobs", {{"kind", "measure"}, {"model", "cylindrical"}, {"grid", "default"}});
    ASSERT_EQ(posted.status, 202) << posted.body.dump();
    cancelled = posted.body.at("id");
    WsClient ws(port, {.origin = "http://" + loopback_host(port)}, 60000ms);
    ASSERT_TRUE(ws.open()) << ws.error.message();
    ASSERT_FALSE(ws.send(json{{"type", "subscribe"}, {"topics", {"job:" + cancelled}}}.dump()));
    const auto ack = ws.receive();
    ASSERT_TRUE(ack) << ws.error.message();
    ASSERT_EQ(json::parse(*ack).at("type"), "subscribed") << *ack;
    // Inside the campaign: a progress event with a stage has arrived (the job had already
    // started, or its "running" event comes first).
    bool in_campaign = false;
    for (int i = 0; i < 10000 && !in_campaign; ++i) {
      const auto message = ws.receive();
      ASSERT_TRUE(message) << ws.error.message();
      const json e = json::parse(*message);
      in_campaign = e.at("type") == "progress" && e.at("progress").get<double>() > 0;
    }
    ASSERT_TRUE(in_campaign);
    std::this_thread::sleep_for(500ms);
    const json running = call(port, http::verb::get, "/api/v1/jobs/" + cancelled).body;
    EXPECT_EQ(running.value("state", ""), "running") << running.dump();
    EXPECT_LT(running.value("progress", 1.0), 0.5) << "the campaign has most of its points ahead";

    const auto t0 = Clock::now();
    const Reply del = call(port, http::verb::delete_, "/api/v1/jobs/" + cancelled);
    EXPECT_EQ(del.status, 202) << del.body.dump();
    json final_event;
    while (final_event.is_null() && Clock::now() - t0 < 10s) {
      const auto message = ws.receive();
      ASSERT_TRUE(message) << ws.error.message();
      const json e = json::parse(*message);
      if (e.at("type") == "job" && !e.at("job").at("finished").is_null()) final_event = e.at("job");
    }
    const double stop_s = std::chrono::duration<double>(Clock::now() - t0).count();
    ASSERT_FALSE(final_event.is_null()) << "no final job event within 10 s of the DELETE";
    EXPECT_EQ(final_event.at("state"), "cancelled") << final_event.dump();
    EXPECT_EQ(final_event.at("error"), "cancelled by request");
    EXPECT_LT(stop_s, 1.0) << "the engine stops within 1 s of the DELETE";
    std::cout << "DELETE to the cancelled event over the stream: " << stop_s << " s\n";
    const json after = call(port, http::verb::get, "/api/v1/jobs/" + cancelled).body;
    EXPECT_EQ(after.value("state", ""), "cancelled") << after.dump();
    EXPECT_FALSE(after.at("finished").is_null());
    EXPECT_EQ(call(port, http::verb::delete_, "/api/v1/jobs/" + cancelled).status, 409) << "already finished";

    // The server still serves: the health check, and a new job runs to its end.
    EXPECT_EQ(call(port, http::verb::get, "/api/v1/health").status, 200);
    ASSERT_FALSE(ws.send(R"({"type":"ping"})"));
    bool pong = false;
    for (int i = 0; i < 1000 && !pong; ++i) {
      const auto message = ws.receive();
      ASSERT_TRUE(message) << ws.error.message();
      pong = json::parse(*message).at("type") == "pong";
    }
    EXPECT_TRUE(pong);
    ws.close();
    live.server.stop();
    live.app.shutdown();
  }

  // Restarted on the same workspace: every resource and job is listed again, the cancelled job
  // as cancelled, and the restarted server serves the stored results.
  LiveServer again(workspace.path);
  const unsigned short port = again.port();
  EXPECT_TRUE(ids_of(port, "frfs").count(frf));
  EXPECT_TRUE(ids_of(port, "specs").count(spec));
  EXPECT_TRUE(ids_of(port, "designs").count(design));
  EXPECT_TRUE(ids_of(port, "runs").count(run));
  const Reply jobs = call(port, http::verb::get, "/api/v1/jobs");
  ASSERT_EQ(jobs.status, 200);
  std::size_t listed = 0;
  for (const auto& j : jobs.body.at("items")) {
    const std::string id = j.at("id");
    if (succeeded.count(id)) {
      ++listed;
      EXPECT_EQ(j.at("state"), "succeeded") << j.dump();
    } else if (id == cancelled) {
      ++listed;
      EXPECT_EQ(j.at("state"), "cancelled") << j.dump();
      EXPECT_EQ(j.at("error"), "cancelled by request") << j.dump();
    }
  }
  EXPECT_EQ(listed, succeeded.size() + 1) << jobs.body.dump();
  EXPECT_EQ(call(port, http::verb::get, "/api/v1/designs/" + design + "/header").status, 200);
  EXPECT_EQ(call(port, http::verb::get, "/api/v1/frfs/" + frf + "?format=csv").status, 200);
  EXPECT_EQ(call(port, http::verb::get, "/api/v1/runs/" + run + "/trace?max_points=50").status, 200);
}

}  // namespace
}  // namespace fdtune::server::test
