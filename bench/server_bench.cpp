// The server end to end on loopback: the real Server + App on a temporary workspace, driven over
// HTTP and WebSocket like a browser or a script would.
//   bode:   GET /frfs/{id}/bode (JSON and ?format=float32) of a 15 points x 500 frequencies x 3x3
//           FRF set with variances, request to last byte, 10 requests on one keep-alive connection.
//   retune: the demo design (the demo spec designed by a job first), re-tuned at 20 Hz for 10 s
//           over POST /designs/{id}/retune with a changing T_yv bound gain; latency from sending a
//           request to the last byte of its finished re-tune event on the stream.
//   load:   a paper-size design job (15 x 500, 3x3, order 18 with feedforward) while 50 WebSocket
//           clients follow every event and an HTTP load runs on GET PATH (wrk when it is on PATH,
//           and a Beast client loop).
// Usage: bench_server [bode] [retune] [load [PATH]]   (default: all three; PATH /api/v1/frfs). Build in Release.
#include "net_client.h"
#include "load_average.h"

#include "fdtune/engine/codecs.h"
#include "fdtune/server/app.h"
#include "fdtune/server/net.h"
#include "fdtune/testing/plant_family.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <unistd.h>
#include <vector>

namespace {

using fdtune::bench::load_average;

namespace fs = std::filesystem;
using nlohmann::json;
using Clock = std::chrono::steady_clock;
using fdtune::server::test::Connection;
using fdtune::server::test::HttpRequest;
using fdtune::server::test::HttpResponse;
using fdtune::server::test::make_request;
using fdtune::server::test::WsClient;
namespace http = fdtune::server::test::http;

double ms_between(Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double, std::milli>(b - a).count(); }

/// The q-quantile (0..1) of `v` by the nearest rank.
double quantile(std::vector<double> v, double q) {
  if (v.empty()) return NAN;
  std::sort(v.begin(), v.end());
  const std::size_t k = static_cast<std::size_t>(std::ceil(q * static_cast<double>(v.size())));
  return v[std::min(v.size() - 1, k == 0 ? 0 : k - 1)];
}

std::string read_text(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  if (!in) throw std::runtime_error("cannot read " + p.string());
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

/// The seeded synthetic measured grid: the parametric 3x3 plant family (damping 0.05) at 15
/// scheduling values in [-1, 1], 500 frequencies, a seeded relative variance of about 1e-4.
fdtune::FrequencyResponseSet synthetic_grid() {
  std::vector<double> sigmas;
  for (int p = 0; p < 15; ++p) sigmas.push_back(-1.0 + 2.0 * p / 14.0);
  fdtune::synthesis::PlantFamilyOptions fam;
  fam.damping = 0.05;
  fdtune::FrequencyResponseSet set = fdtune::synthesis::plant_family_frf(fam, sigmas, 500);
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(0.5, 1.5);
  for (auto& op : set.operating_points) {
    op.variance.clear();
    for (const auto& g : op.response) op.variance.push_back(1e-4 * g.cwiseAbs2().unaryExpr([&](double x) { return x * u(rng); }));
  }
  return set;
}

/// The bench_design "paper" spec (order 6 per output = 18, 5 feedback steps, feedforward) on FRF `frf_id`.
json paper_spec(const std::string& frf_id) {
  const json bound = {{"type", "product"},
                      {"factors",
                       {{{"type", "lowpass1"}, {"cutoff_rad_s", 125.66}, {"gain", 2.0}, {"inverse", true}},
                        {{"type", "lowpass1"}, {"cutoff_rad_s", 1256.6}}}}};
  return {{"schema", "fdtune.design_spec/1"},
          {"frf", {{"id", frf_id}}},
          {"grid", {{"type", "measured"}}},
          {"scheduling", {{"variable", "r"}, {"degree", 1}}},
          {"controller", {{"order_per_output", 6}}},
          {"objectives",
           {{{"channel", "T_yd"}, {"norm", "H2"}, {"weight", {{"type", "integrator"}}}},
            {{"channel", "T_yv"}, {"norm", "Hinf"}, {"weight", bound}}}},
          {"initial_controller", {{"type", "pid"}, {"bandwidth_rad_s", 30.0}, {"phase_margin_deg", 60.0}}},
          {"iterations", {{"max", 5}, {"relative_tolerance", 0.0}}},
          {"solver", {{"threads", 2}}},
          {"feedforward",
           {{"controller", {{"order_per_output", 6}}},
            {"objectives",
             {{{"channel", "T_eyd"}, {"norm", "H2"}, {"weight", {{"type", "double_integrator"}}}},
              {{"channel", "T_yyd"}, {"norm", "Hinf"}, {"weight", {{"type", "constant"}, {"gain", 0.5}}}}}}}}};
}

/// The server under test: App + Server on a fresh temporary workspace, 127.0.0.1, a free port.
struct Fixture {
  fs::path dir;
  std::unique_ptr<fdtune::server::App> app;
  std::unique_ptr<fdtune::server::Server> server;
  unsigned short port = 0;

  Fixture() {
    char tmpl[] = "/tmp/fdtune-bench-server-XXXXXX";
    if (!mkdtemp(tmpl)) throw std::runtime_error("mkdtemp failed");
    dir = tmpl;
    fdtune::server::AppConfig config;
    config.workspace = dir / "workspace";
    config.web_root = fs::path(FDTUNE_SOURCE_DIR) / "web";
    config.examples_dir = fs::path(FDTUNE_SOURCE_DIR) / "models" / "examples";
    config.workers = 2;
    config.create_demo = false;  // the demo design is made explicitly below (no measurement job)
    app = std::make_unique<fdtune::server::App>(config);
    fdtune::server::NetConfig net;
    net.port = 0;
    net.io_threads = 2;
    server = std::make_unique<fdtune::server::Server>(*app, net);
    server->start();
    port = server->port();
  }
  ~Fixture() {
    server->stop();
    app->shutdown();
    std::error_code ec;
    fs::remove_all(dir, ec);
  }

  /// One request on a fresh connection; throws unless the status is `expect`.
  json call(http::verb method, const std::string& target, const std::string& body, int expect,
            const std::string& content_type = "application/json") {
    Connection c(port, std::chrono::milliseconds(60000));
    HttpRequest req = make_request(method, target, port, body);
    if (!body.empty()) req.set(http::field::content_type, content_type);
    const auto res = c.request(req);
    if (!res) throw std::runtime_error(target + ": " + c.error.message());
    if (static_cast<int>(res->result_int()) != expect)
      throw std::runtime_error(target + ": status " + std::to_string(res->result_int()) + ": " + res->body());
    return res->body().empty() ? json() : json::parse(res->body());
  }

  std::string upload_frf(const fdtune::FrequencyResponseSet& set, const std::string& name) {
    return call(http::verb::post, "/api/v1/frfs?name=" + name, fdtune::dump_json_checked(fdtune::to_json(set)), 201).at("id");
  }
  std::string post_spec(const json& spec, const std::string& name) {
    return call(http::verb::post, "/api/v1/specs?name=" + name, spec.dump(), 201).at("id");
  }
  std::string post_design_job(const std::string& spec_id) {
    return call(http::verb::post, "/api/v1/jobs", json{{"kind", "design"}, {"spec", spec_id}}.dump(), 202).at("id");
  }
  json job(const std::string& id) { return call(http::verb::get, "/api/v1/jobs/" + id, "", 200); }
  bool finished(const json& job) {
    const std::string s = job.at("state");
    return s != "queued" && s != "running";
  }
  /// Polls the job every 200 ms until it is finished; returns its record.
  json wait(const std::string& id) {
    for (;;) {
      json j = job(id);
      if (finished(j)) return j;
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
    }
  }
};

/// Request-to-last-byte times (ms) of `n` GETs of `target` on one keep-alive connection.
std::vector<double> timed_gets(unsigned short port, const std::string& target, int n, std::size_t& bytes) {
  Connection c(port, std::chrono::milliseconds(60000));
  std::vector<double> t;
  for (int i = 0; i < n; ++i) {
    const auto t0 = Clock::now();
    const auto res = c.request(make_request(http::verb::get, target, port));
    const auto t1 = Clock::now();
    if (!res || res->result_int() != 200) throw std::runtime_error(target + ": request failed");
    bytes = res->body().size();
    t.push_back(ms_between(t0, t1));
  }
  return t;
}

void bench_bode(Fixture& f) {
  const std::string frf = f.upload_frf(synthetic_grid(), "bench-grid");
  std::printf("### Bode payload over HTTP: 15 points x 500 frequencies x 3x3 channels with variances, loopback, 10 requests on one keep-alive connection\n\n");
  std::printf("load average before: %s\n\n| request | bytes | median (ms) | max (ms) |\n|---|---|---|---|\n", load_average().c_str());
  for (const std::string& target : {"/api/v1/frfs/" + frf + "/bode", "/api/v1/frfs/" + frf + "/bode?format=float32"}) {
    std::size_t bytes = 0;
    const std::vector<double> t = timed_gets(f.port, target, 10, bytes);
    std::printf("| GET %s | %zu | %.1f | %.1f |\n", target.c_str(), bytes, quantile(t, 0.5), *std::max_element(t.begin(), t.end()));
  }
  std::printf("\nThe WebSocket stream carries no Bode payloads (docs/API.md: job, progress, iteration, step, history, resource and retune events); "
              "the page fetches them over HTTP.\nload average after: %s\n\n", load_average().c_str());
}

std::string demo_design(Fixture& f) {
  const fs::path examples = fs::path(FDTUNE_SOURCE_DIR) / "models" / "examples";
  const std::string frf = f.call(http::verb::post, "/api/v1/frfs?name=demo", read_text(examples / "demo_frf.json"), 201).at("id");
  json spec = json::parse(read_text(examples / "demo_design_spec.json"));
  spec["frf"] = {{"id", frf}};
  const std::string job = f.post_design_job(f.post_spec(spec, "demo"));
  const auto t0 = Clock::now();
  const json done = f.wait(job);
  if (done.at("state") != "succeeded") throw std::runtime_error("demo design job " + done.dump());
  std::printf("demo design job: %s in %.1f s (design %s)\n", std::string(done.at("state")).c_str(), ms_between(t0, Clock::now()) / 1000,
              std::string(done.at("result").at("design")).c_str());
  return done.at("result").at("design");
}

/// The re-tune change of tick i (20 Hz): the T_yv bound's gain 2.0 + 0.3 sin(2 pi t / 4 s).
json retune_body(int i) {
  const double gain = 2.0 + 0.3 * std::sin(2 * M_PI * 0.05 * i / 4.0);
  const json bound = {{"type", "product"},
                      {"factors",
                       {{{"type", "lowpass1"}, {"cutoff_rad_s", 125.66}, {"gain", gain}, {"inverse", true}},
                        {{"type", "lowpass1"}, {"cutoff_rad_s", 1256.6}}}}};
  return {{"change", {{"bounds", {{"T_yv", bound}}}}}, {"request", i}};
}

/// The stream client of one re-tune run: records when each finished re-tune's event arrived.
struct RetuneListener {
  WsClient ws;
  std::mutex mutex;
  std::condition_variable cv;
  std::map<int, std::pair<Clock::time_point, std::string>> done;  // request -> (last byte, design status)
  std::thread reader;

  RetuneListener(unsigned short port, const std::string& design, int last) : ws(port, {}, std::chrono::milliseconds(120000)) {
    if (!ws.open()) throw std::runtime_error("stream: " + ws.error.message());
    ws.send(json{{"type", "subscribe"}, {"topics", {"design:" + design}}}.dump());
    ws.receive();  // "subscribed"
    reader = std::thread([this, last] {
      while (const auto msg = ws.receive()) {
        const auto t = Clock::now();
        const json e = json::parse(*msg);
        if (e.value("type", "") != "retune") continue;
        const int r = e.at("request").get<int>();
        {
          std::lock_guard<std::mutex> lock(mutex);
          done[r] = {t, e.value("status", "")};
        }
        cv.notify_all();
        if (r == last) return;
      }
    });
  }
  ~RetuneListener() {
    reader.join();
    ws.close();
  }
  bool finished(int r) {
    std::lock_guard<std::mutex> lock(mutex);
    return done.count(r) != 0;
  }
};

void print_retune(const char* what, int changes, int sent, int rejected, double seconds, const std::map<int, std::pair<Clock::time_point, std::string>>& done,
                  const std::map<int, Clock::time_point>& sent_at, const std::map<int, Clock::time_point>& oldest_change) {
  std::vector<double> lat, since_change;
  std::map<std::string, int> statuses;
  for (const auto& [r, v] : done) {
    lat.push_back(ms_between(sent_at.at(r), v.first));
    if (oldest_change.count(r)) since_change.push_back(ms_between(oldest_change.at(r), v.first));
    ++statuses[v.second];
  }
  std::printf("\n%s: %d changes, %d requests sent in %.1f s (%d not answered 202); finished re-tunes %zu, superseded %zu; design status:", what,
              changes, sent, seconds, rejected, done.size(), sent - done.size());
  for (const auto& [s, k] : statuses) std::printf(" %s %d", s.c_str(), k);
  std::printf("\n  request to last byte of the re-tune event: p50 %.0f ms, p95 %.0f ms, max %.0f ms\n", quantile(lat, 0.5), quantile(lat, 0.95),
              lat.empty() ? NAN : *std::max_element(lat.begin(), lat.end()));
  if (!since_change.empty())
    std::printf("  oldest change a request carries to last byte: p50 %.0f ms, p95 %.0f ms\n", quantile(since_change, 0.5), quantile(since_change, 0.95));
}

void bench_retune(Fixture& f) {
  std::printf("### Live re-tune of the demo design: changes at 20 Hz for 10 s (T_yv bound gain 2.0 + 0.3 sin(2 pi t / 4 s)), POST /designs/{id}/retune\n\n");
  std::printf("load average before: %s\n", load_average().c_str());
  const std::string design = demo_design(f);
  const int n = 200;
  const std::string target = "/api/v1/designs/" + design + "/retune";
  auto post = [&](Connection& c, int i) {
    HttpRequest req = make_request(http::verb::post, target, f.port, retune_body(i).dump());
    req.set(http::field::content_type, "application/json");
    const auto res = c.request(req);
    return res && res->result_int() == 202;
  };
  {  // every change posted at once: the newest wins, a running older one is cancelled
    RetuneListener listener(f.port, design, n - 1);
    Connection c(f.port, std::chrono::milliseconds(60000));
    std::map<int, Clock::time_point> sent;
    int rejected = 0;
    const auto start = Clock::now();
    for (int i = 0; i < n; ++i) {
      std::this_thread::sleep_until(start + std::chrono::milliseconds(50 * i));
      sent[i] = Clock::now();
      if (!post(c, i)) ++rejected;
    }
    const double seconds = ms_between(start, Clock::now()) / 1000;
    std::unique_lock<std::mutex> lock(listener.mutex);
    listener.cv.wait_for(lock, std::chrono::seconds(60), [&] { return listener.done.count(n - 1) != 0; });
    print_retune("every change posted (20 Hz requests)", n, n, rejected, seconds, listener.done, sent, {});
  }
  {  // the web page's way: one re-tune in flight, the newest change sent when it is answered
    RetuneListener listener(f.port, design, n - 1);
    Connection c(f.port, std::chrono::milliseconds(60000));
    std::map<int, Clock::time_point> sent, oldest;
    int rejected = 0, in_flight = -1, latest = -1, oldest_unsent = -1;
    const auto start = Clock::now();
    for (;;) {
      const int tick = std::min(n - 1, static_cast<int>(ms_between(start, Clock::now()) / 50));
      if (tick > latest) {
        if (oldest_unsent < 0) oldest_unsent = latest + 1;
        latest = tick;
      }
      if (in_flight >= 0 && listener.finished(in_flight)) in_flight = -1;
      if (in_flight < 0 && oldest_unsent >= 0) {
        sent[latest] = Clock::now();
        oldest[latest] = start + std::chrono::milliseconds(50 * oldest_unsent);
        if (!post(c, latest)) ++rejected;
        in_flight = latest;
        oldest_unsent = -1;
      }
      if (in_flight == n - 1 || (in_flight >= 0 && ms_between(sent[in_flight], Clock::now()) > 60000)) break;  // (a re-tune that failed sends no event)
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
    const double seconds = ms_between(start, Clock::now()) / 1000;
    std::unique_lock<std::mutex> lock(listener.mutex);
    listener.cv.wait_for(lock, std::chrono::seconds(60), [&] { return listener.done.count(n - 1) != 0; });
    print_retune("one re-tune in flight, the newest change sent when it finishes (the web page)", n, static_cast<int>(sent.size()), rejected,
                 seconds, listener.done, sent, oldest);
  }
  std::printf("load average after: %s\n\n", load_average().c_str());
}

/// `clients` threads of keep-alive GETs of `target` until `stop`; latencies (ms) and errors.
struct LoadResult {
  std::vector<double> latency;
  long errors = 0;
  double seconds = 0;
};
LoadResult beast_load(unsigned short port, const std::string& target, int clients, const std::atomic<bool>& stop) {
  LoadResult out;
  std::mutex mutex;
  std::vector<std::thread> threads;
  const auto t0 = Clock::now();
  for (int k = 0; k < clients; ++k)
    threads.emplace_back([&] {
      std::vector<double> lat;
      long errors = 0;
      auto c = std::make_unique<Connection>(port, std::chrono::milliseconds(10000));
      while (!stop) {
        const auto a = Clock::now();
        const auto res = c->request(make_request(http::verb::get, target, port));
        const auto b = Clock::now();
        if (res && res->result_int() == 200) {
          lat.push_back(ms_between(a, b));
        } else {
          ++errors;
          c = std::make_unique<Connection>(port, std::chrono::milliseconds(10000));
        }
      }
      std::lock_guard<std::mutex> lock(mutex);
      out.latency.insert(out.latency.end(), lat.begin(), lat.end());
      out.errors += errors;
    });
  for (auto& t : threads) t.join();
  out.seconds = ms_between(t0, Clock::now()) / 1000;
  return out;
}

/// Runs `command`, returns its standard output.
std::string run(const std::string& command) {
  std::string out;
  FILE* p = popen(command.c_str(), "r");
  if (!p) return out;
  char buf[4096];
  std::size_t k;
  while ((k = fread(buf, 1, sizeof buf, p)) > 0) out.append(buf, k);
  pclose(p);
  return out;
}

void bench_load(Fixture& f, const std::string& endpoint) {
  std::printf("### 50 WebSocket clients on every event + HTTP load on GET %s while a paper-size design runs\n\n", endpoint.c_str());
  std::printf("design: the bench_design \"paper\" spec through the API (15 points x 500 frequencies with variances, 3x3, order 18, LPV degree 1, "
              "5 feedback steps + feedforward, solver threads 2)\nload average before: %s\n", load_average().c_str());
  const std::string frf = f.upload_frf(synthetic_grid(), "paper-grid");
  const std::string spec = f.post_spec(paper_spec(frf), "paper");

  const int ws_clients = 50;
  std::vector<std::unique_ptr<WsClient>> ws;
  std::vector<std::atomic<long>> events(ws_clients);
  std::vector<std::atomic<long>> event_bytes(ws_clients);
  for (int k = 0; k < ws_clients; ++k) {
    ws.push_back(std::make_unique<WsClient>(f.port, WsClient::Options{}, std::chrono::milliseconds(900000)));
    if (!ws.back()->open()) throw std::runtime_error("stream client " + std::to_string(k) + ": " + ws.back()->error.message());
    ws.back()->send(R"({"type":"subscribe","topics":["*"]})");
    ws.back()->receive();
  }
  std::vector<std::thread> readers;
  for (int k = 0; k < ws_clients; ++k)
    readers.emplace_back([&, k] {
      while (const auto msg = ws[k]->receive()) {
        ++events[k];
        event_bytes[k] += static_cast<long>(msg->size());
      }
    });

  const auto t0 = Clock::now();
  const std::string job = f.post_design_job(spec);
  std::atomic<bool> stop{false};
  LoadResult beast;
  std::thread loader([&] { beast = beast_load(f.port, endpoint, 4, stop); });
  const bool have_wrk = !run("command -v wrk").empty();
  std::vector<std::string> wrk_runs;
  json record;
  for (;;) {
    if (have_wrk)
      wrk_runs.push_back(run("wrk -t1 -c8 -d10s --latency http://127.0.0.1:" + std::to_string(f.port) + endpoint + " 2>&1"));
    else
      std::this_thread::sleep_for(std::chrono::milliseconds(500));
    record = f.job(job);
    if (f.finished(record)) break;
  }
  const double design_s = ms_between(t0, Clock::now()) / 1000;
  stop = true;
  loader.join();
  std::this_thread::sleep_for(std::chrono::milliseconds(500));  // the last events in flight

  long min_ev = 1L << 60, max_ev = 0, total_bytes = 0;
  for (int k = 0; k < ws_clients; ++k) {
    min_ev = std::min(min_ev, events[k].load());
    max_ev = std::max(max_ev, events[k].load());
    total_bytes += event_bytes[k].load();
  }
  std::printf("\ndesign job: %s (design status %s) after %.1f s\n", std::string(record.at("state")).c_str(),
              record.contains("result") && record["result"].is_object() ? record["result"].value("status", "?").c_str() : "?", design_s);
  std::printf("WebSocket: %d clients subscribed to \"*\", events received per client: min %ld, max %ld (%.1f MB in all)\n", ws_clients, min_ev,
              max_ev, total_bytes / 1e6);
  std::printf("Beast HTTP load (4 keep-alive connections, back to back): %zu requests in %.1f s = %.0f req/s, p50 %.2f ms, p99 %.2f ms, max %.2f ms, errors %ld\n",
              beast.latency.size(), beast.seconds, beast.latency.size() / beast.seconds, quantile(beast.latency, 0.5),
              quantile(beast.latency, 0.99), beast.latency.empty() ? NAN : *std::max_element(beast.latency.begin(), beast.latency.end()),
              beast.errors);
  for (std::size_t i = 0; i < wrk_runs.size(); ++i)
    std::printf("\nwrk -t1 -c8 -d10s --latency ...%s, run %zu of %zu during the design:\n```\n%s```\n", endpoint.c_str(), i + 1, wrk_runs.size(),
                wrk_runs[i].c_str());
  std::printf("load average after: %s\n\n", load_average().c_str());
  f.server->stop();  // closes the stream clients (1001), which ends the readers
  for (auto& t : readers) t.join();
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<std::string> a(argv + 1, argv + argc);
  if (a.empty()) a = {"bode", "retune", "load"};
  try {
    Fixture f;
    std::printf("server on 127.0.0.1:%u, %u hardware threads, load average %s\n\n", f.port, std::thread::hardware_concurrency(),
                load_average().c_str());
    for (std::size_t i = 0; i < a.size(); ++i) {
      const std::string& s = a[i];
      if (s == "bode") bench_bode(f);
      else if (s == "retune") bench_retune(f);
      else if (s == "load") bench_load(f, i + 1 < a.size() && a[i + 1][0] == '/' ? a[++i] : "/api/v1/frfs");
      else {
        std::fprintf(stderr, "usage: bench_server [bode] [retune] [load [PATH]]\n");
        return 2;
      }
      std::fflush(stdout);
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_server: %s\n", e.what());
    return 1;
  }
  return 0;
}
