#include "fdtune/server/app.h"

#include "fdtune/engine/codecs.h"
#include "fdtune/engine/synthesis/design.h"
#include "fdtune/engine/synthesis/spec.h"
#include "fdtune/server/problem.h"
#include "fdtune/server/workflows.h"
#include "jobs.h"
#include "openapi.h"
#include "router.h"
#include "workspace.h"

#include <unistd.h>

#include <atomic>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <functional>
#include <iostream>
#include <set>
#include <sstream>
#include <stdexcept>

#ifndef FDTUNE_EXAMPLES_DIR
#define FDTUNE_EXAMPLES_DIR ""
#endif

namespace fdtune::server {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

constexpr const char* kApi = "/api/v1";

/// An error the router answers with a problem document.
struct ApiError {
  int status;
  std::string title;
  std::string detail;
  std::string field;  ///< JSON pointer ("" for none)
  std::vector<std::pair<std::string, std::string>> headers{};
};

const char* title_of(int status) {
  switch (status) {
    case 400: return "Bad request";
    case 404: return "Not found";
    case 405: return "Method not allowed";
    case 406: return "Not acceptable";
    case 409: return "Conflict";
    case 413: return "Payload too large";
    case 415: return "Unsupported media type";
    case 422: return "Unprocessable content";
    case 429: return "Too many requests";
    case 503: return "Service unavailable";
    default: return "Internal error";
  }
}

/// An engine field name ("objectives[1].weight.gain", "frf.sample_time") or a JSON pointer
/// ("/grid/3/r") as a JSON pointer under `prefix`.
std::string to_pointer(const std::string& prefix, const std::string& field) {
  if (field.empty() || field == "(root)" || field == "spec" || field == "body") return prefix;
  if (field.front() == '/') return prefix + field;
  std::string out = prefix + "/";
  for (const char c : field) {
    if (c == '.' || c == '[') {
      if (out.back() != '/') out += '/';
    } else if (c == ']') {
      continue;
    } else if (c == '~') {
      out += "~0";
    } else if (c == '/') {
      out += "~1";
    } else {
      out += c;
    }
  }
  if (out.size() > 1 && out.back() == '/') out.pop_back();
  return out;
}

/// Splits "field: reason" (the engine's std::invalid_argument messages).
std::pair<std::string, std::string> split_field(const std::string& message) {
  const auto colon = message.find(": ");
  if (colon != std::string::npos && colon > 0 && message.find(' ') >= colon) return {message.substr(0, colon), message};
  return {"", message};
}

[[noreturn]] void invalid(int status, const std::string& prefix, const std::invalid_argument& e) {
  const auto [field, detail] = split_field(e.what());
  throw ApiError{status, title_of(status), detail, to_pointer(prefix, field)};
}

/// Runs `f`; a std::invalid_argument becomes a 422 naming the field under `prefix`.
template <class F>
auto validated(const std::string& prefix, F&& f) -> decltype(f()) {
  try {
    return f();
  } catch (const std::invalid_argument& e) {
    invalid(422, prefix, e);
  }
}

[[noreturn]] void fail(int status, const std::string& field, const std::string& detail) {
  throw ApiError{status, title_of(status), detail, field};
}

/// The spec as the engine reads it: the FRF reference {"id": ...} replaced by the id string.
json engine_spec(const json& spec, const std::string& frf_id) {
  json copy = spec;
  copy["frf"] = frf_id;
  return copy;
}

Response json_response(int status, const json& body) {
  Response r;
  r.status = status;
  r.content_type = "application/json";
  r.body = body.dump(-1, ' ', false, json::error_handler_t::replace);
  return r;
}

Response problem_response(const ApiError& e, const std::string& instance) {
  Problem p;
  p.status = e.status;
  p.title = e.title;
  p.detail = e.detail;
  p.instance = instance;
  if (!e.field.empty()) p.extensions["field"] = e.field;
  Response r;
  r.status = e.status;
  r.content_type = kProblemContentType;
  r.headers = e.headers;
  r.body = to_problem_json(p);
  return r;
}

std::string media_type(const std::string& content_type) {
  std::string m = content_type.substr(0, content_type.find(';'));
  while (!m.empty() && std::isspace(static_cast<unsigned char>(m.back()))) m.pop_back();
  while (!m.empty() && std::isspace(static_cast<unsigned char>(m.front()))) m.erase(m.begin());
  for (auto& c : m) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return m;
}

bool is_json_type(const std::string& media) {
  return media == "application/json" || (media.rfind("application/", 0) == 0 && media.size() > 5 &&
                                         media.compare(media.size() - 5, 5, "+json") == 0);
}

/// Rejects members of `object` not in `allowed` (422 naming the first one).
void check_members(const json& object, const std::string& prefix, const std::set<std::string>& allowed) {
  for (auto it = object.begin(); it != object.end(); ++it)
    if (!allowed.count(it.key())) fail(422, prefix + "/" + it.key(), prefix + "/" + it.key() + ": unknown field");
}

const json& require_member(const json& object, const std::string& key, const std::string& prefix) {
  const auto it = object.find(key);
  if (it == object.end()) fail(422, prefix + "/" + key, prefix + "/" + key + ": missing");
  return *it;
}

std::string string_member(const json& object, const std::string& key, const std::string& prefix, bool required,
                          const std::string& fallback = "") {
  const auto it = object.find(key);
  if (it == object.end()) {
    if (required) fail(422, prefix + "/" + key, prefix + "/" + key + ": missing");
    return fallback;
  }
  if (!it->is_string()) fail(422, prefix + "/" + key, prefix + "/" + key + ": expected a string, got " + it->type_name());
  return it->get<std::string>();
}

json frf_summary(const std::string& id, const json& record) {
  const json& f = record.at("frf");
  // json::value() returns a copy: read the (large) arrays through references.
  static const json kNone = json::array();
  const json& ops = f.contains("operating_points") ? f.at("operating_points") : kNone;
  const json& freq = f.contains("frequencies") ? f.at("frequencies") : kNone;
  json points = json::array();
  for (const auto& p : ops)
    points.push_back({{"name", p.value("name", "")}, {"scheduling", p.value("scheduling", json::object())}});
  json s = {{"id", id},
            {"name", record.value("name", id)},
            {"created", record.value("created", "")},
            {"source", record.value("source", "")},
            {"sample_time", f.value("sample_time", 0.0)},
            {"frequency_unit", f.value("frequency_unit", "rad/s")},
            {"frequencies", freq.size()},
            {"inputs", f.value("inputs", json::array())},
            {"outputs", f.value("outputs", json::array())},
            {"operating_points", points}};
  s["frequency_range"] = freq.empty() ? json::array() : json::array({freq.front(), freq.back()});
  s["links"] = {{"self", std::string(kApi) + "/frfs/" + id}, {"bode", std::string(kApi) + "/frfs/" + id + "/bode"}};
  return s;
}

json design_summary(const std::string& id, const json& record) {
  const json& d = record.at("design");
  const std::string base = std::string(kApi) + "/designs/" + id;
  json s = {{"id", id},
            {"name", record.value("name", id)},
            {"created", record.value("created", "")},
            {"status", record.value("status", d.value("status", ""))},
            {"objective", d.contains("objective") ? d["objective"] : json(nullptr)},
            {"frf", record.value("frf", "")},
            {"spec", record.value("spec_id", "")},
            {"job", record.value("job", "")},
            {"parent", record.value("parent", "")}};
  s["links"] = {{"self", base},
                {"header", base + "/header"},
                {"controllers", base + "/controllers"},
                {"sigma", base + "/sigma"},
                {"bode", base + "/bode"},
                {"spec", base + "/spec"},
                {"retune", base + "/retune"}};
  return s;
}

json run_summary(const std::string& id, const json& record) {
  const std::string base = std::string(kApi) + "/runs/" + id;
  json s = {{"id", id},
            {"name", record.value("name", id)},
            {"created", record.value("created", "")},
            {"design", record.value("design", "")},
            {"job", record.value("job", "")}};
  const json& run = record.at("run");
  for (const char* key : {"deviation", "summary", "status"})
    if (run.is_object() && run.contains(key)) s[key] = run[key];
  s["links"] = {{"self", base}, {"trace", base + "/trace"}};
  return s;
}

json spec_summary(const std::string& id, const json& record) {
  json s = {{"id", id},
            {"name", record.value("name", id)},
            {"created", record.value("created", "")},
            {"updated", record.value("updated", "")},
            {"frf", record.value("frf", "")}};
  s["links"] = {{"self", std::string(kApi) + "/specs/" + id}};
  return s;
}

/// Margins per operating point of a fdtune.design/1 document.
json design_margins(const json& design) {
  json out = json::array();
  if (design.contains("operating_points") && design["operating_points"].is_array())
    for (const auto& p : design["operating_points"])
      out.push_back({{"name", p.value("name", "")},
                     {"stable", p.value("stable", false)},
                     {"max_sensitivity", p.contains("max_sensitivity") ? p["max_sensitivity"] : json(nullptr)},
                     {"margins", p.value("margins", json::array())}});
  return out;
}

struct Ctx {
  const Request& request;
  Target target;
  std::map<std::string, std::string> params;
  const std::string& param(const std::string& name) const { return params.at(name); }
  std::string query(const std::string& key, const std::string& fallback = "") const {
    const auto it = target.query.find(key);
    return it == target.query.end() ? fallback : it->second;
  }
};

}  // namespace

struct App::Impl {
  using Handler = Response (Impl::*)(Ctx&);
  struct Route {
    const char* method;
    const char* pattern;
    Handler handler;
  };
  static const std::vector<Route>& routes();

  AppConfig config;
  EventHub hub;
  std::unique_ptr<Workspace> ws;
  std::unique_ptr<JobManager> jobs;
  std::atomic<bool> shut{false};
  fs::path examples_dir;
  /// The engine's last result per design (its solver state), the warm start of the next re-tune.
  std::mutex warm_mutex;
  std::map<std::string, std::shared_ptr<const synthesis::DesignResult>> warm_results;

  void keep_warm(const std::string& design_id, std::shared_ptr<const synthesis::DesignResult> result) {
    if (!result) return;
    std::lock_guard lock(warm_mutex);
    warm_results[design_id] = std::move(result);
  }
  std::shared_ptr<const synthesis::DesignResult> warm_of(const std::string& design_id) {
    std::lock_guard lock(warm_mutex);
    const auto it = warm_results.find(design_id);
    return it == warm_results.end() ? nullptr : it->second;
  }
  json design_record(const DesignOutput& out, const std::string& name, const std::string& job_id, const std::string& spec_id,
                     const json& spec, const std::string& frf_id, const std::string& parent) {
    json names = json::array();
    for (std::size_t i = 0; i < out.point_controllers.size(); ++i)
      names.push_back(i < out.point_controller_names.size() ? out.point_controller_names[i] : std::to_string(i));
    return {{"name", name}, {"created", utc_now()}, {"job", job_id}, {"spec_id", spec_id}, {"parent", parent},
            {"spec", spec}, {"frf", frf_id}, {"status", out.status}, {"design", out.design}, {"c_header", out.c_header},
            {"controllers", out.point_controllers}, {"controller_names", names}};
  }
  /// Runs a workflow's parameter checks before queueing: the workflow is called with its cancel flag
  /// already set, so it validates and stops; a bad parameter answers 422 at once.
  template <class F>
  void probe(F&& workflow) {
    std::atomic<bool> stop{true};
    JobContext ctx;
    ctx.cancel = &stop;
    try {
      workflow(ctx);
    } catch (const Cancelled&) {
    } catch (const std::invalid_argument& e) {
      invalid(422, "", e);
    }
  }

  explicit Impl(AppConfig c);

  // -- helpers
  void publish(const std::string& topic, const json& event) {
    hub.publish(topic, event.dump(-1, ' ', false, json::error_handler_t::replace));
  }
  void resource_event(const std::string& action, const std::string& kind, const std::string& id) {
    publish("resources", {{"type", "resource"}, {"action", action}, {"kind", kind}, {"id", id},
                          {"href", std::string(kApi) + "/" + kind + "/" + id}});
  }
  json record_or_404(const std::string& kind, const std::string& id) {
    if (!Workspace::valid_id(id)) fail(404, "", kind + "/" + id + ": no such resource (not a valid id)");
    const Workspace::Shared r = ws->get(kind, id);
    if (!r) fail(404, "", kind + "/" + id + ": no such resource");
    return *r;
  }
  json parse_body(const Request& request) {
    if (request.body.size() > config.max_body_bytes)
      fail(413, "", "body: " + std::to_string(request.body.size()) + " bytes exceed the limit of " +
                        std::to_string(config.max_body_bytes));
    const std::string media = media_type(request.header("content-type"));
    if (!is_json_type(media))
      fail(415, "", "content-type: expected application/json, got \"" + (media.empty() ? std::string("(none)") : media) + "\"");
    try {
      return parse_json(request.body, "body", static_cast<int>(config.max_json_depth));
    } catch (const std::invalid_argument& e) {
      fail(400, "", e.what());
    }
  }
  json object_body(const Request& request) {
    json body = parse_body(request);
    if (!body.is_object()) fail(422, "", "body: expected a JSON object, got " + std::string(body.type_name()));
    return body;
  }
  FrequencyResponseSet load_frf(const std::string& id) {
    const json record = record_or_404("frfs", id);
    return frf_set_from_json(record.at("frf"));
  }
  std::string store_frf(const FrequencyResponseSet& set, const std::string& name, const std::string& source,
                        const std::string& id_hint = "") {
    const std::string id = id_hint.empty() ? ws->new_id("frfs") : id_hint;
    ws->put("frfs", id, {{"name", name.empty() ? id : name}, {"created", utc_now()}, {"source", source}, {"frf", to_json(set)}});
    resource_event("created", "frfs", id);
    return id;
  }
  /// Resolves a spec document's FRF reference ({"id": ...}) and validates the spec with the
  /// engine's parser; errors as 422 under `prefix`. Returns the FRF id.
  std::string validate_spec(const json& spec, const std::string& prefix);
  json resolve_spec(const json& body_spec, const std::string& prefix, std::string& spec_id);
  json submit_job(const std::string& kind, json params, JobManager::Work work, bool persistent = true,
                  const std::string& lane = "");
  Response accepted(const json& job) {
    Response r = json_response(202, job);
    r.headers.emplace_back("Location", std::string(kApi) + "/jobs/" + job.at("id").get<std::string>());
    return r;
  }
  json retune(const std::string& design_id, const json& change, const json& request_no, bool save, const std::string& prefix);
  void create_demo();

  // -- handlers
  Response api_index(Ctx&);
  Response health(Ctx&);
  Response openapi(Ctx&);
  Response workspace_info(Ctx&);
  Response list_models(Ctx&);
  Response get_model(Ctx&);
  Response list_frfs(Ctx&);
  Response post_frf(Ctx&);
  Response get_frf(Ctx&);
  Response delete_frf(Ctx&);
  Response frf_bode(Ctx&);
  Response design_bode(Ctx&);
  /// The Bode payload of `set()` in the request's unit and format (json | float32).
  Response bode_response(Ctx&, const std::function<FrequencyResponseSet()>& set);
  Response list_specs(Ctx&);
  Response post_spec(Ctx&);
  Response put_spec(Ctx&);
  Response get_spec(Ctx&);
  Response delete_spec(Ctx&);
  Response list_jobs(Ctx&);
  Response post_job(Ctx&);
  Response get_job(Ctx&);
  Response delete_job(Ctx&);
  Response list_designs(Ctx&);
  Response get_design(Ctx&);
  Response delete_design(Ctx&);
  Response design_header(Ctx&);
  Response design_controllers(Ctx&);
  Response design_controller(Ctx&);
  Response design_sigma(Ctx&);
  Response design_spec(Ctx&);
  Response design_retune(Ctx&);
  Response list_runs(Ctx&);
  Response get_run(Ctx&);
  Response delete_run(Ctx&);
  Response run_trace(Ctx&);

  Response list_of(const std::string& kind, json (*summary)(const std::string&, const json&));
  Response delete_resource(const std::string& kind, const std::string& id);
  Response route(const Request& request);
  Response serve_static(const Request& request, const Target& target);
  std::string stream_message(int subscriber, const std::string& text);
};

const std::vector<App::Impl::Route>& App::Impl::routes() {
  static const std::vector<Route> table{
      {"GET", "/api/v1", &Impl::api_index},
      {"GET", "/api/v1/health", &Impl::health},
      {"GET", "/api/v1/openapi.json", &Impl::openapi},
      {"GET", "/api/v1/workspace", &Impl::workspace_info},
      {"GET", "/api/v1/models", &Impl::list_models},
      {"GET", "/api/v1/models/{id}", &Impl::get_model},
      {"GET", "/api/v1/frfs", &Impl::list_frfs},
      {"POST", "/api/v1/frfs", &Impl::post_frf},
      {"GET", "/api/v1/frfs/{id}", &Impl::get_frf},
      {"DELETE", "/api/v1/frfs/{id}", &Impl::delete_frf},
      {"GET", "/api/v1/frfs/{id}/bode", &Impl::frf_bode},
      {"GET", "/api/v1/specs", &Impl::list_specs},
      {"POST", "/api/v1/specs", &Impl::post_spec},
      {"GET", "/api/v1/specs/{id}", &Impl::get_spec},
      {"PUT", "/api/v1/specs/{id}", &Impl::put_spec},
      {"DELETE", "/api/v1/specs/{id}", &Impl::delete_spec},
      {"GET", "/api/v1/jobs", &Impl::list_jobs},
      {"POST", "/api/v1/jobs", &Impl::post_job},
      {"GET", "/api/v1/jobs/{id}", &Impl::get_job},
      {"DELETE", "/api/v1/jobs/{id}", &Impl::delete_job},
      {"GET", "/api/v1/designs", &Impl::list_designs},
      {"GET", "/api/v1/designs/{id}", &Impl::get_design},
      {"DELETE", "/api/v1/designs/{id}", &Impl::delete_design},
      {"GET", "/api/v1/designs/{id}/header", &Impl::design_header},
      {"GET", "/api/v1/designs/{id}/controllers", &Impl::design_controllers},
      {"GET", "/api/v1/designs/{id}/controllers/{point}", &Impl::design_controller},
      {"GET", "/api/v1/designs/{id}/sigma", &Impl::design_sigma},
      {"GET", "/api/v1/designs/{id}/bode", &Impl::design_bode},
      {"GET", "/api/v1/designs/{id}/spec", &Impl::design_spec},
      {"POST", "/api/v1/designs/{id}/retune", &Impl::design_retune},
      {"GET", "/api/v1/runs", &Impl::list_runs},
      {"GET", "/api/v1/runs/{id}", &Impl::get_run},
      {"DELETE", "/api/v1/runs/{id}", &Impl::delete_run},
      {"GET", "/api/v1/runs/{id}/trace", &Impl::run_trace},
  };
  return table;
}

std::vector<std::pair<std::string, std::string>> App::routes() {
  std::vector<std::pair<std::string, std::string>> out;
  for (const auto& r : Impl::routes()) out.emplace_back(r.method, r.pattern);
  return out;
}

App::Impl::Impl(AppConfig c) : config(std::move(c)) {
  examples_dir = config.examples_dir.empty() ? fs::path(FDTUNE_EXAMPLES_DIR) : config.examples_dir;
  ws = std::make_unique<Workspace>(config.workspace);
  {  // MAT uploads and downloads pass through files here; leftovers of a crash are removed.
    std::error_code ec;
    fs::remove_all(ws->root() / "tmp", ec);
    fs::create_directories(ws->root() / "tmp");
  }
  for (const auto& d : ws->damaged()) std::cerr << "fdtune serve: workspace: " << d.file << ": " << d.reason << "\n";
  JobManager::Hooks hooks;
  hooks.persist = [this](const json& job) { ws->put("jobs", job.at("id").get<std::string>(), job); };
  hooks.publish = [this](const std::string& topic, const json& event) { publish(topic, event); };
  jobs = std::make_unique<JobManager>(config.workers, config.queue_capacity, config.job_time_limit, hooks);
  for (const auto& [id, record] : ws->list("jobs")) jobs->restore(*record);
  if (config.create_demo && ws->was_empty()) {
    try {
      create_demo();
    } catch (const std::exception& e) {
      std::cerr << "fdtune serve: demo workspace not created: " << e.what() << "\n";
    }
  }
}

// ---------------------------------------------------------------------------------------------
// Jobs

json App::Impl::submit_job(const std::string& kind, json params, JobManager::Work work, bool persistent,
                           const std::string& lane) {
  try {
    return jobs->submit(ws->new_id("jobs"), kind, params, std::move(work), persistent, lane);
  } catch (const QueueFull& e) {
    throw ApiError{429, title_of(429),
                   "jobs: the queue is full (" + std::to_string(config.queue_capacity) + " queued jobs); retry later", "",
                   {{"Retry-After", std::to_string(e.retry_after)}}};
  }
}

std::string App::Impl::validate_spec(const json& spec, const std::string& prefix) {
  if (!spec.is_object()) fail(422, prefix, prefix + ": expected a fdtune.design_spec/1 object, got " + spec.type_name());
  const auto frf = spec.find("frf");
  if (frf == spec.end()) fail(422, prefix + "/frf", prefix + "/frf: missing (reference an FRF set as {\"id\": \"...\"})");
  std::string frf_id;
  if (frf->is_object()) {
    check_members(*frf, prefix + "/frf", {"id"});
    frf_id = string_member(*frf, "id", prefix + "/frf", true);
  } else if (frf->is_string()) {
    fail(422, prefix + "/frf", prefix + "/frf: file paths are not read by the server; reference an FRF set as {\"id\": \"...\"}");
  } else {
    fail(422, prefix + "/frf", prefix + "/frf: expected {\"id\": \"...\"}, got " + std::string(frf->type_name()));
  }
  if (!Workspace::valid_id(frf_id) || !ws->get("frfs", frf_id))
    fail(422, prefix + "/frf/id", prefix + "/frf/id: no FRF set \"" + frf_id + "\" in the workspace");
  if (spec.contains("initial_controller") && spec["initial_controller"].is_object() &&
      spec["initial_controller"].contains("file"))
    fail(422, prefix + "/initial_controller/file",
         prefix + "/initial_controller/file: file paths are not read by the server; give the controller inline");
  const FrequencyResponseSet set = load_frf(frf_id);
  validated(prefix, [&] { return synthesis::parse_design_spec(engine_spec(spec, frf_id), set.sample_time); });
  return frf_id;
}

json App::Impl::resolve_spec(const json& body_spec, const std::string& prefix, std::string& spec_id) {
  if (body_spec.is_string()) {
    spec_id = body_spec.get<std::string>();
    if (!Workspace::valid_id(spec_id) || !ws->get("specs", spec_id))
      fail(422, prefix, prefix + ": no spec \"" + spec_id + "\" in the workspace");
    return ws->get("specs", spec_id)->at("spec");
  }
  if (!body_spec.is_object())
    fail(422, prefix, prefix + ": expected a spec id or a fdtune.design_spec/1 object, got " + std::string(body_spec.type_name()));
  return body_spec;
}

json App::Impl::retune(const std::string& design_id, const json& change, const json& request_no, bool save,
                       const std::string& prefix) {
  const json record = record_or_404("designs", design_id);
  if (!change.is_object()) fail(422, prefix, prefix + ": expected an object, got " + std::string(change.type_name()));
  const std::string base_frf = record.value("frf", "");
  const double ts = Workspace::valid_id(base_frf) && ws->get("frfs", base_frf)
                        ? ws->get("frfs", base_frf)->at("frf").value("sample_time", 0.0)
                        : 0.0;
  json spec = validated(prefix, [&] { return apply_retune(engine_spec(record.at("spec"), base_frf), change, ts); });
  spec["frf"] = {{"id", base_frf}};
  const std::string frf_id = validate_spec(spec, "/spec");
  auto design = std::make_shared<const json>(record.at("design"));
  const json params = {{"design", design_id}, {"change", change}, {"request", request_no}, {"save", save}};
  const std::string name = record.value("name", design_id);
  auto work = [this, spec, frf_id, design, design_id, request_no, save, name](const std::string& job_id, JobContext& ctx) {
    const FrequencyResponseSet set = load_frf(frf_id);
    if (ctx.cancelled()) throw Cancelled();
    const auto warm = warm_of(design_id);
    DesignOutput out = run_design(engine_spec(spec, frf_id), set, design.get(), ctx, warm.get());
    if (ctx.cancelled()) throw Cancelled();
    // An infeasible change leaves no controller: its result is the status and min_gamma, no σ, and
    // the next re-tune starts from the last controller.
    const bool has_controller = !out.design.value("operating_points", json::array()).empty();
    if (has_controller) keep_warm(design_id, out.result);
    json result = {{"design", design_id}, {"request", request_no}, {"status", out.status},
                   {"objective", out.design.contains("objective") ? out.design["objective"] : json(nullptr)},
                   {"min_gamma", out.design.contains("min_gamma") ? out.design["min_gamma"] : json(nullptr)},
                   {"margins", design_margins(out.design)}};
    if (save) {
      const std::string id = ws->new_id("designs");
      ws->put("designs", id, design_record(out, name + " (re-tuned)", job_id, "", spec, frf_id, design_id));
      keep_warm(id, out.result);
      resource_event("created", "designs", id);
      result["saved_design"] = id;
      result["links"] = {{"design", std::string(kApi) + "/designs/" + id}};
    }
    json event = result;
    event["type"] = "retune";
    event["job"] = job_id;
    if (has_controller) event["sigma"] = sigma_payload(out.design, set);
    publish("design:" + design_id, event);
    return result;
  };
  return submit_job("retune", params, work, false, "retune:" + design_id);
}

Response App::Impl::post_job(Ctx& c) {
  json body = object_body(c.request);
  const std::string kind = string_member(body, "kind", "", true);
  const std::string name = string_member(body, "name", "", false);
  json params = body;
  params.erase("kind");
  params.erase("name");
  if (kind == "measure") {
    probe([&](JobContext& ctx) { run_measure(params, ctx); });
    auto work = [this, params, name](const std::string& job_id, JobContext& ctx) {
      FrequencyResponseSet set = run_measure(params, ctx);
      if (ctx.cancelled()) throw Cancelled();
      const std::string id = store_frf(set, name.empty() ? "measured (" + params.value("model", std::string("cylindrical")) + ")" : name,
                                       "measure job " + job_id);
      return json{{"frf", id}, {"links", {{"frf", std::string(kApi) + "/frfs/" + id}}}};
    };
    return accepted(submit_job(kind, body, work));
  }
  if (kind == "reproduce") {
    probe([&](JobContext& ctx) { run_reproduce(params, ctx); });
    auto work = [params](const std::string&, JobContext& ctx) { return json{{"report", run_reproduce(params, ctx)}}; };
    return accepted(submit_job(kind, body, work));
  }
  if (kind == "design") {
    check_members(body, "", {"kind", "name", "spec"});
    std::string spec_id;
    const json spec = resolve_spec(require_member(body, "spec", ""), "/spec", spec_id);
    const std::string frf_id = validate_spec(spec, "/spec");
    auto work = [this, spec, spec_id, frf_id, name](const std::string& job_id, JobContext& ctx) {
      const FrequencyResponseSet set = load_frf(frf_id);
      DesignOutput out = run_design(engine_spec(spec, frf_id), set, nullptr, ctx);
      if (ctx.cancelled()) throw Cancelled();
      const std::string id = ws->new_id("designs");
      ws->put("designs", id, design_record(out, name.empty() ? (spec_id.empty() ? id : spec_id) : name, job_id, spec_id, spec, frf_id, ""));
      keep_warm(id, out.result);
      resource_event("created", "designs", id);
      return json{{"design", id}, {"status", out.status}, {"links", {{"design", std::string(kApi) + "/designs/" + id}}}};
    };
    return accepted(submit_job(kind, body, work));
  }
  if (kind == "simulate" || kind == "analyze") {
    std::string design_id, frf_id;
    std::shared_ptr<const json> design;
    if (params.contains("design")) {
      design_id = string_member(params, "design", "", true);
      if (!Workspace::valid_id(design_id) || !ws->get("designs", design_id))
        fail(422, "/design", "/design: no design \"" + design_id + "\" in the workspace");
      const json record = *ws->get("designs", design_id);
      design = std::make_shared<const json>(record.at("design"));
      frf_id = record.value("frf", "");
      params.erase("design");
    }
    if (params.contains("frf")) {
      frf_id = string_member(params, "frf", "", true);
      if (!Workspace::valid_id(frf_id) || !ws->get("frfs", frf_id))
        fail(422, "/frf", "/frf: no FRF set \"" + frf_id + "\" in the workspace");
      params.erase("frf");
    }
    if (kind == "simulate") {
      std::optional<FrequencyResponseSet> probe_set;
      if (!frf_id.empty()) probe_set = load_frf(frf_id);
      probe([&](JobContext& ctx) { run_simulate(params, design.get(), probe_set ? &*probe_set : nullptr, ctx); });
      auto work = [this, params, design, design_id, frf_id, name](const std::string& job_id, JobContext& ctx) {
        std::optional<FrequencyResponseSet> set;
        if (!frf_id.empty()) set = load_frf(frf_id);
        json run = run_simulate(params, design.get(), set ? &*set : nullptr, ctx);
        if (ctx.cancelled()) throw Cancelled();
        const std::string id = ws->new_id("runs");
        ws->put("runs", id, {{"name", name.empty() ? id : name}, {"created", utc_now()}, {"job", job_id},
                             {"design", design_id}, {"run", run}});
        resource_event("created", "runs", id);
        return json{{"run", id}, {"links", {{"run", std::string(kApi) + "/runs/" + id}, {"trace", std::string(kApi) + "/runs/" + id + "/trace"}}}};
      };
      return accepted(submit_job(kind, body, work));
    }
    json controller;
    if (params.contains("controller")) {
      controller = params["controller"];
      params.erase("controller");
    } else if (design) {
      controller = *design;
    } else {
      fail(422, "/controller", "/controller: missing (give \"design\": id or an inline fdtune.ss/1 \"controller\")");
    }
    if (frf_id.empty()) fail(422, "/frf", "/frf: missing (the FRF set to analyse on)");
    auto work = [this, params, controller, frf_id](const std::string&, JobContext& ctx) {
      const FrequencyResponseSet set = load_frf(frf_id);
      json analysis = run_analyze(params, set, controller, ctx);
      if (ctx.cancelled()) throw Cancelled();
      return json{{"analysis", analysis}};
    };
    return accepted(submit_job(kind, body, work));
  }
  fail(422, "/kind", "/kind: expected \"measure\", \"design\", \"simulate\", \"analyze\" or \"reproduce\", got \"" + kind + "\"");
}

Response App::Impl::list_jobs(Ctx& c) {
  const std::string state = c.query("state");
  json items = json::array();
  for (auto& j : jobs->list())
    if (state.empty() || j.value("state", "") == state) items.push_back(std::move(j));
  json damaged = json::array();
  for (const auto& d : ws->damaged("jobs")) damaged.push_back({{"file", fs::path(d.file).filename().string()}, {"reason", d.reason}});
  return json_response(200, {{"items", items}, {"damaged", damaged}});
}

Response App::Impl::get_job(Ctx& c) {
  const auto j = jobs->get(c.param("id"));
  if (!j) fail(404, "", "jobs/" + c.param("id") + ": no such job");
  return json_response(200, *j);
}

Response App::Impl::delete_job(Ctx& c) {
  const std::string id = c.param("id");
  const auto before = jobs->get(id);
  if (!before) fail(404, "", "jobs/" + id + ": no such job");
  const std::string state = before->value("state", "");
  if (state != "queued" && state != "running")
    fail(409, "/state", "jobs/" + id + ": already " + state + "; only queued or running jobs can be cancelled");
  return json_response(202, *jobs->cancel(id, "cancelled by request"));
}

// ---------------------------------------------------------------------------------------------
// Resources

Response App::Impl::api_index(Ctx&) {
  json links = json::object();
  for (const char* k : {"models", "frfs", "specs", "jobs", "designs", "runs", "workspace", "health", "openapi.json"})
    links[k] = std::string(kApi) + "/" + k;
  links["stream"] = std::string(kApi) + "/stream";
  return json_response(200, {{"name", "fdtune"}, {"api", "v1"}, {"links", links}});
}

Response App::Impl::health(Ctx&) {
  return json_response(200, {{"status", "ok"}, {"queued", jobs->queued()}});
}

Response App::Impl::openapi(Ctx&) { return json_response(200, openapi_document()); }

Response App::Impl::workspace_info(Ctx&) {
  json counts = json::object(), damaged = json::array();
  for (const auto& kind : Workspace::kinds()) counts[kind] = ws->count(kind);
  for (const auto& d : ws->damaged())
    damaged.push_back({{"kind", d.kind}, {"file", fs::path(d.file).filename().string()}, {"reason", d.reason}});
  return json_response(200, {{"counts", counts}, {"damaged", damaged}});
}

Response App::Impl::list_models(Ctx&) {
  json catalogue = model_catalogue();
  return json_response(200, {{"items", catalogue}});
}

Response App::Impl::get_model(Ctx& c) {
  for (const auto& m : model_catalogue())
    if (m.value("id", "") == c.param("id")) return json_response(200, m);
  fail(404, "", "models/" + c.param("id") + ": no such model");
}

Response App::Impl::list_of(const std::string& kind, json (*summary)(const std::string&, const json&)) {
  json items = json::array(), damaged = json::array();
  for (const auto& [id, record] : ws->list(kind)) {
    try {
      items.push_back(summary(id, *record));
    } catch (const std::exception& e) {
      damaged.push_back({{"file", id + ".json"}, {"reason", std::string("damaged: ") + e.what()}});
    }
  }
  for (const auto& d : ws->damaged(kind)) damaged.push_back({{"file", fs::path(d.file).filename().string()}, {"reason", d.reason}});
  return json_response(200, {{"items", items}, {"damaged", damaged}});
}

Response App::Impl::delete_resource(const std::string& kind, const std::string& id) {
  record_or_404(kind, id);
  ws->remove(kind, id);
  resource_event("deleted", kind, id);
  Response r;
  r.status = 204;
  r.content_type = "";
  return r;
}

Response App::Impl::list_frfs(Ctx&) { return list_of("frfs", &frf_summary); }

Response App::Impl::post_frf(Ctx& c) {
  const Request& req = c.request;
  if (req.body.size() > config.max_body_bytes)
    fail(413, "", "body: " + std::to_string(req.body.size()) + " bytes exceed the limit of " + std::to_string(config.max_body_bytes));
  const std::string media = media_type(req.header("content-type"));
  const std::string name = c.query("name");
  FrequencyResponseSet set;
  std::string source;
  if (is_json_type(media)) {
    const json doc = parse_body(req);
    set = validated("", [&] { return frf_set_from_json(doc); });
    source = "upload (fdtune.frf/1 JSON)";
  } else if (media == "text/csv") {
    set = validated("", [&] { return frf_set_from_csv(req.body); });
    source = "upload (CSV)";
  } else if (media == "application/x-matlab-data" || media == "application/x-mat") {
    // The MAT reader works on files: a private temp file in the workspace, removed at once.
    const fs::path temp = ws->root() / "tmp" / ("upload-" + std::to_string(::getpid()) + "-" + ws->new_id("tmp") + ".mat");
    {
      std::ofstream out(temp, std::ios::binary);
      out.write(req.body.data(), static_cast<std::streamsize>(req.body.size()));
      if (!out) fail(500, "", "upload: cannot write the temporary MAT file");
    }
    try {
      set = read_mat(temp.string());
    } catch (const std::exception& e) {
      std::error_code ec;
      fs::remove(temp, ec);
      std::string message = e.what();
      // Do not echo the temp path: name the upload instead.
      for (auto pos = message.find(temp.string()); pos != std::string::npos; pos = message.find(temp.string()))
        message.replace(pos, temp.string().size(), "upload.mat");
      const auto [field, detail] = split_field(message);
      fail(422, to_pointer("", field == "upload.mat" ? "" : field), detail);
    }
    std::error_code ec;
    fs::remove(temp, ec);
    source = "upload (MAT)";
  } else {
    fail(415, "", "content-type: expected application/json (fdtune.frf/1), text/csv or application/x-matlab-data, got \"" +
                      (media.empty() ? std::string("(none)") : media) + "\"");
  }
  const std::string id = store_frf(set, name, source);
  Response r = json_response(201, frf_summary(id, *ws->get("frfs", id)));
  r.headers.emplace_back("Location", std::string(kApi) + "/frfs/" + id);
  return r;
}

Response App::Impl::get_frf(Ctx& c) {
  const std::string id = c.param("id");
  const json record = record_or_404("frfs", id);
  std::string format = c.query("format");
  if (format.empty()) {
    const std::string accept = c.request.header("accept");
    if (accept.find("text/csv") != std::string::npos) format = "csv";
    else if (accept.find("application/x-matlab-data") != std::string::npos) format = "mat";
    else format = "json";
  }
  Response r;
  if (format == "json") {
    r.content_type = "application/json";
    r.body = record.at("frf").dump();
  } else if (format == "csv") {
    r.content_type = "text/csv; charset=utf-8";
    r.body = to_csv(frf_set_from_json(record.at("frf")));
  } else if (format == "mat") {
    const fs::path temp = ws->root() / "tmp" / ("download-" + std::to_string(::getpid()) + "-" + ws->new_id("tmp") + ".mat");
    try {
      write_mat(frf_set_from_json(record.at("frf")), temp.string());
      r.body = read_file(temp.string());
    } catch (...) {
      std::error_code ec;
      fs::remove(temp, ec);
      throw;
    }
    std::error_code ec;
    fs::remove(temp, ec);
    r.content_type = "application/x-matlab-data";
  } else {
    fail(400, "/query/format", "format: expected json, csv or mat, got \"" + format + "\"");
  }
  r.headers.emplace_back("Content-Disposition", "attachment; filename=\"" + id + "." + format + "\"");
  return r;
}

Response App::Impl::delete_frf(Ctx& c) {
  const std::string id = c.param("id");
  record_or_404("frfs", id);
  for (const auto& [sid, spec] : ws->list("specs"))
    if (spec->value("frf", "") == id) fail(409, "", "frfs/" + id + ": spec \"" + sid + "\" references it; delete or change the spec first");
  for (const auto& [did, design] : ws->list("designs"))
    if (design->value("frf", "") == id) fail(409, "", "frfs/" + id + ": design \"" + did + "\" was made on it; delete the design first");
  return delete_resource("frfs", id);
}

Response App::Impl::frf_bode(Ctx& c) {
  return bode_response(c, [&] { return load_frf(c.param("id")); });
}

Response App::Impl::design_bode(Ctx& c) {
  const std::string of = c.query("of", "loop");
  if (of != "controller" && of != "loop") fail(400, "/query/of", "of: expected controller or loop, got \"" + of + "\"");
  const json record = record_or_404("designs", c.param("id"));
  return bode_response(c, [&] { return design_response(record, load_frf(record.value("frf", "")), of); });
}

Response App::Impl::bode_response(Ctx& c, const std::function<FrequencyResponseSet()>& set) {
  const std::string unit = c.query("unit", "rad/s");
  if (unit != "rad/s" && unit != "Hz") fail(400, "/query/unit", "unit: expected rad/s or Hz, got \"" + unit + "\"");
  const std::string format = c.query("format", "json");
  if (format == "json") return json_response(200, bode_payload(set(), unit));
  if (format != "float32") fail(400, "/query/format", "format: expected json or float32, got \"" + format + "\"");
  // One buffer: header length (uint32, little-endian), the header JSON padded with spaces to a
  // multiple of 4 bytes, then the float32 data the header describes.
  const BinaryPayload payload = bode_payload_binary(set(), unit);
  std::string header = payload.header.dump();
  header.append((4 - header.size() % 4) % 4, ' ');
  const auto n = static_cast<std::uint32_t>(header.size());
  Response r;
  r.content_type = "application/octet-stream";
  r.body.reserve(4 + header.size() + payload.data.size());
  for (int shift = 0; shift < 32; shift += 8) r.body.push_back(static_cast<char>((n >> shift) & 0xffu));
  r.body += header;
  r.body += payload.data;
  return r;
}

Response App::Impl::list_specs(Ctx&) { return list_of("specs", &spec_summary); }

Response App::Impl::post_spec(Ctx& c) {
  const json spec = object_body(c.request);
  const std::string frf_id = validate_spec(spec, "");
  const std::string id = ws->new_id("specs");
  const std::string name = c.query("name", spec.value("description", id));
  ws->put("specs", id, {{"name", name}, {"created", utc_now()}, {"updated", utc_now()}, {"frf", frf_id}, {"spec", spec}});
  resource_event("created", "specs", id);
  Response r = json_response(201, spec_summary(id, *ws->get("specs", id)));
  r.headers.emplace_back("Location", std::string(kApi) + "/specs/" + id);
  return r;
}

Response App::Impl::put_spec(Ctx& c) {
  const std::string id = c.param("id");
  if (!Workspace::valid_id(id)) fail(400, "", "specs/" + id + ": not a valid id (letters, digits, '-', '_', '.')");
  const json spec = object_body(c.request);
  const std::string frf_id = validate_spec(spec, "");
  const auto old = ws->get("specs", id);
  const std::string created = old ? old->value("created", utc_now()) : utc_now();
  const std::string name = c.query("name", old ? old->value("name", id) : spec.value("description", id));
  ws->put("specs", id, {{"name", name}, {"created", created}, {"updated", utc_now()}, {"frf", frf_id}, {"spec", spec}});
  resource_event(old ? "updated" : "created", "specs", id);
  Response r = json_response(old ? 200 : 201, spec_summary(id, *ws->get("specs", id)));
  r.headers.emplace_back("Location", std::string(kApi) + "/specs/" + id);
  return r;
}

Response App::Impl::get_spec(Ctx& c) { return json_response(200, record_or_404("specs", c.param("id")).at("spec")); }
Response App::Impl::delete_spec(Ctx& c) { return delete_resource("specs", c.param("id")); }

Response App::Impl::list_designs(Ctx&) { return list_of("designs", &design_summary); }
Response App::Impl::get_design(Ctx& c) { return json_response(200, record_or_404("designs", c.param("id")).at("design")); }
Response App::Impl::delete_design(Ctx& c) {
  Response r = delete_resource("designs", c.param("id"));
  std::lock_guard lock(warm_mutex);
  warm_results.erase(c.param("id"));
  return r;
}

Response App::Impl::design_header(Ctx& c) {
  const std::string id = c.param("id");
  const json record = record_or_404("designs", id);
  Response r;
  r.content_type = "text/x-c; charset=utf-8";
  r.body = record.value("c_header", "");
  r.headers.emplace_back("Content-Disposition", "attachment; filename=\"fdtune_" + id + ".h\"");
  return r;
}

Response App::Impl::design_controllers(Ctx& c) {
  const std::string id = c.param("id");
  const json record = record_or_404("designs", id);
  json items = json::array();
  const json names = record.value("controller_names", json::array());
  for (std::size_t i = 0; i < names.size(); ++i) {
    const std::string name = names[i];  // "K/<point>" or "F/<point>"
    const auto slash = name.find('/');
    const std::string part = slash == std::string::npos ? "K" : name.substr(0, slash);
    const std::string point = slash == std::string::npos ? name : name.substr(slash + 1);
    items.push_back({{"name", name}, {"controller", part}, {"point", point},
                     {"href", std::string(kApi) + "/designs/" + id + "/controllers/" + point + (part == "K" ? "" : "?controller=" + part)}});
  }
  return json_response(200, {{"items", items}});
}

Response App::Impl::design_controller(Ctx& c) {
  const std::string id = c.param("id"), point = c.param("point");
  const std::string part = c.query("controller", "K");
  if (part != "K" && part != "F") fail(400, "/query/controller", "controller: expected K (feedback) or F (feedforward), got \"" + part + "\"");
  const json record = record_or_404("designs", id);
  const json controllers = record.value("controllers", json::array());
  const json names = record.value("controller_names", json::array());
  for (std::size_t i = 0; i < controllers.size() && i < names.size(); ++i)
    if (names[i] == part + "/" + point) return json_response(200, controllers[i]);
  fail(404, "", "designs/" + id + "/controllers/" + point + ": no " + part + " controller at this operating point");
}

Response App::Impl::design_sigma(Ctx& c) {
  const json record = record_or_404("designs", c.param("id"));
  return json_response(200, sigma_payload(record.at("design"), load_frf(record.value("frf", ""))));
}

Response App::Impl::design_spec(Ctx& c) {
  const json record = record_or_404("designs", c.param("id"));
  if (!record.contains("spec") || !record.at("spec").is_object())
    fail(404, "", "designs/" + c.param("id") + "/spec: the design record holds no spec");
  return json_response(200, record.at("spec"));
}

Response App::Impl::design_retune(Ctx& c) {
  const json body = object_body(c.request);
  check_members(body, "", {"change", "request", "save"});
  const json& change = require_member(body, "change", "");
  const json request_no = body.value("request", json(nullptr));
  if (!request_no.is_null() && !request_no.is_number_integer()) fail(422, "/request", "/request: expected an integer");
  const auto save = body.find("save");
  if (save != body.end() && !save->is_boolean()) fail(422, "/save", "/save: expected true or false");
  return accepted(retune(c.param("id"), change, request_no, save != body.end() && save->get<bool>(), "/change"));
}

Response App::Impl::list_runs(Ctx&) { return list_of("runs", &run_summary); }
Response App::Impl::get_run(Ctx& c) { return json_response(200, record_or_404("runs", c.param("id")).at("run")); }
Response App::Impl::delete_run(Ctx& c) { return delete_resource("runs", c.param("id")); }

Response App::Impl::run_trace(Ctx& c) {
  const json record = record_or_404("runs", c.param("id"));
  int max_points = 2000;
  const std::string text = c.query("max_points");
  if (!text.empty()) {
    char* end = nullptr;
    const long v = std::strtol(text.c_str(), &end, 10);
    if (end == text.c_str() || *end != '\0' || v < 2 || v > 1000000)
      fail(400, "/query/max_points", "max_points: expected an integer in [2, 1000000], got \"" + text + "\"");
    max_points = static_cast<int>(v);
  }
  return json_response(200, trace_payload(record.at("run"), max_points));
}

// ---------------------------------------------------------------------------------------------
// Demo workspace

void App::Impl::create_demo() {
  const fs::path frf_file = examples_dir / "demo_frf.json";
  const FrequencyResponseSet demo = frf_set_from_json(parse_json(read_file(frf_file.string()), frf_file.string()));
  const std::string frf_id = store_frf(demo, "Demo arm FRF (example set)", "demo workspace", "demo-frf");
  // The demo design first: it is ready in seconds, while the measurement takes minutes.
  const fs::path spec_file = examples_dir / "demo_design_spec.json";
  json spec = parse_json(read_file(spec_file.string()), spec_file.string());
  spec["frf"] = {{"id", frf_id}};
  validate_spec(spec, "");
  ws->put("specs", "demo-spec", {{"name", "Demo LPV design spec"}, {"created", utc_now()}, {"updated", utc_now()}, {"frf", frf_id}, {"spec", spec}});
  resource_event("created", "specs", "demo-spec");
  Request request;
  request.method = "POST";
  request.target = "/api/v1/jobs";
  request.headers["content-type"] = "application/json";
  request.body = json{{"kind", "design"}, {"name", "Demo LPV design"}, {"spec", "demo-spec"}}.dump();
  Ctx design{request, parse_target(request.target), {}};
  post_job(design);
  request.body = json{{"kind", "measure"}, {"name", "Cylindrical arm, 15-point grid"}, {"model", "cylindrical"}, {"grid", "default"}}.dump();
  Ctx measure{request, parse_target(request.target), {}};
  post_job(measure);
}

// ---------------------------------------------------------------------------------------------
// Routing

Response App::Impl::serve_static(const Request& request, const Target& target) {
  if (request.method != "GET" && request.method != "HEAD") {
    ApiError e{405, title_of(405), "method " + request.method + " is not allowed here (GET, HEAD)", "", {{"Allow", "GET, HEAD"}}};
    return problem_response(e, target.path);
  }
  std::optional<fs::path> file;
  try {
    file = static_file(config.web_root, target.path);
  } catch (const std::invalid_argument& e) {
    return problem_response({400, title_of(400), e.what(), ""}, "");
  }
  if (!file) return problem_response({404, title_of(404), "no such file", ""}, "");
  Response r;
  r.content_type = content_type_for(*file);
  if (request.method == "GET") r.body = read_file(file->string());
  r.headers.emplace_back("X-Content-Type-Options", "nosniff");
  return r;
}

Response App::Impl::route(const Request& request) {
  Target target;
  try {
    target = parse_target(request.target);
  } catch (const std::invalid_argument& e) {
    return problem_response({400, title_of(400), e.what(), ""}, "");
  }
  const std::string& path = target.path;
  const bool api = path == kApi || path.rfind(std::string(kApi) + "/", 0) == 0;
  if (!api) {
    if (path.rfind("/api/", 0) == 0 || path == "/api")
      return problem_response({404, title_of(404), "no such API version; use /api/v1", ""}, path);
    return serve_static(request, target);
  }
  if (path == std::string(kApi) + "/stream")
    return problem_response({400, title_of(400), "stream: this endpoint needs a WebSocket upgrade", ""}, path);
  std::string allow;
  for (const auto& r : routes()) {
    std::map<std::string, std::string> params;
    if (!match_pattern(r.pattern, path, params)) continue;
    if (request.method == r.method || (request.method == "HEAD" && std::string(r.method) == "GET")) {
      Ctx c{request, target, std::move(params)};
      Response response = (this->*r.handler)(c);
      if (request.method == "HEAD") response.body.clear();
      return response;
    }
    if (allow.find(r.method) == std::string::npos) allow += (allow.empty() ? "" : ", ") + std::string(r.method);
  }
  if (!allow.empty()) {
    if (allow.find("GET") != std::string::npos) allow += ", HEAD";
    return problem_response({405, title_of(405), "method " + request.method + " is not allowed on " + path + " (allowed: " + allow + ")", "",
                             {{"Allow", allow}}},
                            path);
  }
  return problem_response({404, title_of(404), "no such route: " + path, ""}, path);
}

// ---------------------------------------------------------------------------------------------
// WebSocket stream messages

std::string App::Impl::stream_message(int subscriber, const std::string& text) {
  json reply_request = nullptr;
  const auto error = [&](const std::string& field, const std::string& message) {
    json e = {{"type", "error"}, {"field", field}, {"message", message}};
    if (!reply_request.is_null()) e["request"] = reply_request;
    return e.dump(-1, ' ', false, json::error_handler_t::replace);
  };
  json m;
  try {
    m = parse_json(text, "message", static_cast<int>(config.max_json_depth));
  } catch (const std::invalid_argument& e) {
    return error("", e.what());
  }
  if (!m.is_object()) return error("", "message: expected a JSON object");
  if (m.contains("request")) {
    if (!m["request"].is_number_integer()) return error("/request", "/request: expected an integer");
    reply_request = m["request"];
  }
  if (!m.contains("type") || !m["type"].is_string()) return error("/type", "/type: missing or not a string (subscribe, unsubscribe, retune, ping)");
  const std::string type = m["type"];
  const auto topics_of = [&](std::set<std::string>& out) -> std::string {
    const auto it = m.find("topics");
    if (it == m.end() || !it->is_array()) return "/topics: expected an array of topic strings";
    for (std::size_t i = 0; i < it->size(); ++i) {
      const json& t = (*it)[i];
      const std::string field = "/topics/" + std::to_string(i);
      if (!t.is_string()) return field + ": expected a string";
      const std::string s = t;
      const auto colon = s.find(':');
      const std::string family = s.substr(0, colon);
      const bool plain = s == "*" || s == "jobs" || s == "resources" || s == "designs";
      const bool scoped = colon != std::string::npos && (family == "job" || family == "design") &&
                          Workspace::valid_id(s.substr(colon + 1));
      if (!plain && !scoped) return field + ": unknown topic \"" + s + "\" (jobs, job:<id>, designs, design:<id>, resources, *)";
      out.insert(s);
    }
    return "";
  };
  const auto with_request = [&](json j) {
    if (!reply_request.is_null()) j["request"] = reply_request;
    return j.dump(-1, ' ', false, json::error_handler_t::replace);
  };
  if (type == "ping") {
    for (auto it = m.begin(); it != m.end(); ++it)
      if (it.key() != "type" && it.key() != "request") return error("/" + it.key(), "/" + it.key() + ": unknown field");
    return with_request({{"type", "pong"}});
  }
  if (type == "subscribe" || type == "unsubscribe") {
    for (auto it = m.begin(); it != m.end(); ++it)
      if (it.key() != "type" && it.key() != "request" && it.key() != "topics")
        return error("/" + it.key(), "/" + it.key() + ": unknown field");
    std::set<std::string> topics;
    if (const std::string problem = topics_of(topics); !problem.empty()) return error(problem.substr(0, problem.find(':')), problem);
    std::set<std::string> now = hub.topics(subscriber);
    if (type == "subscribe") {
      now.insert(topics.begin(), topics.end());
    } else {
      for (const auto& t : topics) now.erase(t);
    }
    hub.set_topics(subscriber, now);
    return with_request({{"type", type == "subscribe" ? "subscribed" : "unsubscribed"}, {"topics", now}});
  }
  if (type == "retune") {
    for (auto it = m.begin(); it != m.end(); ++it)
      if (it.key() != "type" && it.key() != "request" && it.key() != "design" && it.key() != "change" && it.key() != "save")
        return error("/" + it.key(), "/" + it.key() + ": unknown field");
    if (!m.contains("design") || !m["design"].is_string()) return error("/design", "/design: missing or not a string (a design id)");
    if (!m.contains("change")) return error("/change", "/change: missing");
    if (m.contains("save") && !m["save"].is_boolean()) return error("/save", "/save: expected true or false");
    const std::string design = m["design"];
    try {
      const json job = retune(design, m["change"], reply_request, m.value("save", false), "/change");
      hub.add_topic(subscriber, "design:" + design);
      return with_request({{"type", "retune_accepted"}, {"design", design}, {"job", job.at("id")}});
    } catch (const ApiError& e) {
      json j = {{"type", "error"}, {"status", e.status}, {"field", e.field}, {"message", e.detail}};
      if (!reply_request.is_null()) j["request"] = reply_request;
      return j.dump(-1, ' ', false, json::error_handler_t::replace);
    } catch (const std::invalid_argument& e) {
      const auto [field, detail] = split_field(e.what());
      return error(to_pointer("/change", field), detail);
    }
  }
  return error("/type", "/type: unknown message type \"" + type + "\" (subscribe, unsubscribe, retune, ping)");
}

// ---------------------------------------------------------------------------------------------

App::App(AppConfig config) : impl_(std::make_unique<Impl>(std::move(config))) {}

App::~App() { shutdown(); }

Response App::handle(const Request& request) {
  std::string instance = request.target.substr(0, request.target.find('?'));
  try {
    if (impl_->shut.load())
      return problem_response({503, title_of(503), "the server is shutting down", ""}, instance);
    return impl_->route(request);
  } catch (const ApiError& e) {
    return problem_response(e, instance);
  } catch (const std::invalid_argument& e) {
    const auto [field, detail] = split_field(e.what());
    return problem_response({422, title_of(422), detail, to_pointer("", field)}, instance);
  } catch (const std::exception& e) {
    std::cerr << "fdtune serve: " << request.method << " " << instance << ": " << e.what() << "\n";
    Response r;
    r.status = 500;
    r.content_type = kProblemContentType;
    r.body = to_problem_json(problem_from_exception(e, instance));
    return r;
  } catch (...) {
    Response r;
    r.status = 500;
    r.content_type = kProblemContentType;
    r.body = R"({"type":"about:blank","title":"Internal error","status":500})";
    return r;
  }
}

std::string App::handle_stream_message(int subscriber, const std::string& text) {
  try {
    return impl_->stream_message(subscriber, text);
  } catch (const std::exception& e) {
    return json{{"type", "error"}, {"field", ""}, {"message", std::string("internal error: ") + e.what()}}.dump(
        -1, ' ', false, json::error_handler_t::replace);
  } catch (...) {
    return R"({"type":"error","field":"","message":"internal error"})";
  }
}

EventHub& App::events() { return impl_->hub; }

void App::shutdown() {
  if (impl_->shut.exchange(true)) return;
  impl_->jobs->shutdown();
}

}  // namespace fdtune::server
