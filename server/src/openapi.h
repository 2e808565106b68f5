#pragma once
// The OpenAPI 3.1 description of /api/v1 served at /api/v1/openapi.json.

#include <nlohmann/json.hpp>

namespace fdtune::server {

nlohmann::json openapi_document();

}  // namespace fdtune::server
