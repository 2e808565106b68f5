#pragma once
// Socket-free HTTP messages: what the network layer (Beast) hands to the router and gets back.
// Keeping Beast out of these types lets tests and the fuzzer call the router without sockets.

#include <map>
#include <string>
#include <utility>
#include <vector>

namespace fdtune::server {

/// One parsed HTTP request, as received.
struct Request {
  std::string method;  ///< "GET", "POST", "PUT", "DELETE", ...
  std::string target;  ///< request target as received (path and query, not percent-decoded)
  std::map<std::string, std::string> headers;  ///< header names in lower case
  std::string body;
  std::string remote;  ///< peer address ("127.0.0.1:53412"), for logs only

  /// The header's value or "" (name in lower case).
  const std::string& header(const std::string& name) const;
};

/// One HTTP response. The network layer adds Date, Server, Content-Length and keep-alive.
struct Response {
  int status = 200;
  std::string content_type = "application/json";
  std::vector<std::pair<std::string, std::string>> headers;  ///< extra headers (Retry-After, Location, ...)
  std::string body;
};

}  // namespace fdtune::server
