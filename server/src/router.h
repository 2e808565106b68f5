#pragma once
// Request-target handling shared by the App's router and its tests: percent-decoding (once, before
// any traversal check), query parsing, path patterns with {parameters}, static-file resolution.

#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

namespace fdtune::server {

/// A request target split and decoded once: path (percent-decoded), query (decoded, '+' = space).
struct Target {
  std::string path;
  std::map<std::string, std::string> query;
};

/// Parses an origin-form target ("/a/b?x=1"). Throws std::invalid_argument("path: reason") for a
/// target that is not origin-form, a malformed %-escape, or a NUL byte.
Target parse_target(const std::string& target);

/// Decodes %XX escapes once ("%252e" becomes "%2e", not "."). `plus_is_space` for query parts.
/// Throws std::invalid_argument naming `field` for a malformed escape.
std::string percent_decode(const std::string& text, bool plus_is_space, const std::string& field);

/// Matches a decoded path against a pattern ("/api/v1/frfs/{id}"); fills the parameters.
bool match_pattern(const std::string& pattern, const std::string& path, std::map<std::string, std::string>& params);

/// The file under `root` a decoded path names, or throws std::invalid_argument("path: reason") for
/// '..' or '.' segments, backslashes, empty segments ("//"), or a resolved file outside `root`
/// (symlinks included). "/" and directories map to their index.html. nullopt: no such file.
std::optional<std::filesystem::path> static_file(const std::filesystem::path& root, const std::string& path);

/// Content type of a static file by extension ("application/octet-stream" when unknown).
std::string content_type_for(const std::filesystem::path& file);

}  // namespace fdtune::server
