// The runs resource: simulation results and their decimated traces.
#include "app_impl.h"

#include <cstdlib>

namespace fdtune::server {

namespace {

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

}  // namespace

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

}  // namespace fdtune::server
