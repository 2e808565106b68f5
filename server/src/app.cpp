// The App: the route table, construction on the workspace, the service resources (index, health,
// OpenAPI, workspace, models), the list and delete every resource shares, the demo workspace,
// routing and static files, and the public App methods.
#include "app_impl.h"

#include <iostream>

#ifndef FDTUNE_EXAMPLES_DIR
#define FDTUNE_EXAMPLES_DIR ""
#endif

namespace fdtune::server {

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
// Service resources and the handlers every resource shares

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
