#include "router.h"

#include "fdtune/server/http.h"

#include <algorithm>
#include <cctype>
#include <stdexcept>
#include <system_error>

namespace fdtune::server {

namespace fs = std::filesystem;

namespace {

int hex_value(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

std::vector<std::string> split(const std::string& path) {
  std::vector<std::string> out;
  std::size_t start = 1;
  while (start <= path.size()) {
    const auto slash = path.find('/', start);
    const auto end = slash == std::string::npos ? path.size() : slash;
    out.push_back(path.substr(start, end - start));
    if (slash == std::string::npos) break;
    start = slash + 1;
  }
  return out;
}

}  // namespace

const std::string& Request::header(const std::string& name) const {
  static const std::string empty;
  const auto it = headers.find(name);
  return it == headers.end() ? empty : it->second;
}

std::string percent_decode(const std::string& text, bool plus_is_space, const std::string& field) {
  std::string out;
  out.reserve(text.size());
  for (std::size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    if (c == '%') {
      const int hi = i + 1 < text.size() ? hex_value(text[i + 1]) : -1;
      const int lo = i + 2 < text.size() ? hex_value(text[i + 2]) : -1;
      if (hi < 0 || lo < 0) throw std::invalid_argument(field + ": malformed percent-escape at byte " + std::to_string(i));
      out.push_back(static_cast<char>(hi * 16 + lo));
      i += 2;
    } else if (c == '+' && plus_is_space) {
      out.push_back(' ');
    } else {
      out.push_back(c);
    }
  }
  return out;
}

Target parse_target(const std::string& target) {
  if (target.empty() || target.front() != '/')
    throw std::invalid_argument("path: the request target must be an absolute path starting with '/'");
  Target t;
  const auto q = target.find('?');
  const std::string raw_path = target.substr(0, q);
  if (raw_path.find('\0') != std::string::npos) throw std::invalid_argument("path: contains a NUL byte");
  t.path = percent_decode(raw_path, false, "path");
  if (t.path.find('\0') != std::string::npos) throw std::invalid_argument("path: contains a NUL byte (%00)");
  if (q != std::string::npos) {
    const std::string query = target.substr(q + 1);
    std::size_t start = 0;
    while (start <= query.size()) {
      auto amp = query.find('&', start);
      if (amp == std::string::npos) amp = query.size();
      const std::string part = query.substr(start, amp - start);
      if (!part.empty()) {
        const auto eq = part.find('=');
        const std::string key = percent_decode(part.substr(0, eq), true, "query");
        const std::string value = eq == std::string::npos ? "" : percent_decode(part.substr(eq + 1), true, "query." + key);
        if (key.find('\0') != std::string::npos || value.find('\0') != std::string::npos)
          throw std::invalid_argument("query: contains a NUL byte");
        t.query[key] = value;
      }
      start = amp + 1;
    }
  }
  return t;
}

bool match_pattern(const std::string& pattern, const std::string& path, std::map<std::string, std::string>& params) {
  const auto ps = split(pattern);
  auto xs = split(path);
  if (xs.size() == ps.size() + 1 && xs.back().empty()) xs.pop_back();  // one trailing slash
  if (ps.size() != xs.size()) return false;
  std::map<std::string, std::string> found;
  for (std::size_t i = 0; i < ps.size(); ++i) {
    const auto& p = ps[i];
    if (p.size() > 2 && p.front() == '{' && p.back() == '}') {
      if (xs[i].empty()) return false;
      found[p.substr(1, p.size() - 2)] = xs[i];
    } else if (p != xs[i]) {
      return false;
    }
  }
  params = std::move(found);
  return true;
}

std::optional<fs::path> static_file(const fs::path& root, const std::string& path) {
  if (path.empty() || path.front() != '/') throw std::invalid_argument("path: must start with '/'");
  if (path.find('\\') != std::string::npos) throw std::invalid_argument("path: backslashes are not allowed");
  if (path.find('\0') != std::string::npos) throw std::invalid_argument("path: contains a NUL byte");
  fs::path rel;
  const auto segments = split(path);
  for (std::size_t i = 0; i < segments.size(); ++i) {
    const auto& s = segments[i];
    if (s == ".." || s == ".") throw std::invalid_argument("path: '" + s + "' segments are not allowed");
    if (s.empty()) {
      if (i + 1 == segments.size()) continue;  // trailing slash: the directory's index
      throw std::invalid_argument("path: empty segments ('//') are not allowed");
    }
    rel /= s;
  }
  if (root.empty()) return std::nullopt;
  std::error_code ec;
  const fs::path base = fs::canonical(root, ec);
  if (ec) return std::nullopt;
  fs::path file = base / rel;
  if (fs::is_directory(file, ec)) file /= "index.html";
  if (!fs::is_regular_file(file, ec)) return std::nullopt;
  const fs::path real = fs::canonical(file, ec);
  if (ec) return std::nullopt;
  const auto [root_end, unused] = std::mismatch(base.begin(), base.end(), real.begin(), real.end());
  if (root_end != base.end()) throw std::invalid_argument("path: resolves outside the web root");
  return real;
}

std::string content_type_for(const fs::path& file) {
  static const std::map<std::string, std::string> types{
      {".html", "text/html; charset=utf-8"},   {".htm", "text/html; charset=utf-8"},
      {".js", "text/javascript; charset=utf-8"}, {".mjs", "text/javascript; charset=utf-8"},
      {".css", "text/css; charset=utf-8"},     {".json", "application/json"},
      {".svg", "image/svg+xml"},               {".png", "image/png"},
      {".jpg", "image/jpeg"},                  {".jpeg", "image/jpeg"},
      {".gif", "image/gif"},                   {".ico", "image/x-icon"},
      {".txt", "text/plain; charset=utf-8"},   {".md", "text/markdown; charset=utf-8"},
      {".wasm", "application/wasm"},           {".map", "application/json"},
      {".woff2", "font/woff2"},                {".woff", "font/woff"}};
  std::string ext = file.extension().string();
  for (auto& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  const auto it = types.find(ext);
  return it == types.end() ? "application/octet-stream" : it->second;
}

}  // namespace fdtune::server
