#pragma once
// RFC 9457 (formerly 7807) problem details: every 4xx/5xx the server sends is
// `application/problem+json` built here, so that clients get one error shape.

#include <nlohmann/json.hpp>

#include <exception>
#include <string>

namespace fdtune::server {

inline constexpr const char* kProblemContentType = "application/problem+json";

struct Problem {
  int status = 500;        ///< HTTP status code
  std::string title;       ///< short, human-readable summary of the problem type
  std::string detail;      ///< this occurrence, e.g. "operating_points[2].response[14]: entry (0,1) is not finite"
  std::string type = "about:blank";
  std::string instance;    ///< request path
  nlohmann::json extensions = nlohmann::json::object();  ///< extra members, e.g. {"field": "..."}
};

/// Serialises a problem (all strings; never fails on non-finite numbers).
std::string to_problem_json(const Problem& problem);

/// Maps an exception thrown while handling a request to a problem: std::invalid_argument (bad
/// input, message "field: reason") → 400 with the field extracted into "field"; anything else → 500
/// with a generic detail (internal messages are not leaked).
Problem problem_from_exception(const std::exception& error, const std::string& instance);

}  // namespace fdtune::server
