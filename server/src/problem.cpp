#include "fdtune/server/problem.h"

#include <stdexcept>

namespace fdtune::server {

std::string to_problem_json(const Problem& problem) {
  nlohmann::json j = problem.extensions.is_object() ? problem.extensions : nlohmann::json::object();
  j["type"] = problem.type;
  j["title"] = problem.title;
  j["status"] = problem.status;
  if (!problem.detail.empty()) j["detail"] = problem.detail;
  if (!problem.instance.empty()) j["instance"] = problem.instance;
  // Replace invalid UTF-8 (e.g. bytes echoed from a request) instead of throwing.
  return j.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
}

Problem problem_from_exception(const std::exception& error, const std::string& instance) {
  Problem p;
  p.instance = instance;
  if (dynamic_cast<const std::invalid_argument*>(&error) != nullptr) {
    p.status = 400;
    p.title = "Invalid input";
    p.detail = error.what();
    const auto colon = p.detail.find(": ");
    if (colon != std::string::npos && colon > 0 && p.detail.find(' ') >= colon)
      p.extensions["field"] = p.detail.substr(0, colon);
  } else {
    p.status = 500;
    p.title = "Internal error";
    p.detail = "the server could not complete the request; it keeps serving";
  }
  return p;
}

}  // namespace fdtune::server
