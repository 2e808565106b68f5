#include "workspace.h"

#include "fdtune/engine/codecs.h"

#include <cctype>
#include <chrono>
#include <cstdio>
#include <ctime>
#include <random>
#include <stdexcept>
#include <system_error>

namespace fdtune::server {

namespace fs = std::filesystem;
using nlohmann::json;

const std::vector<std::string>& Workspace::kinds() {
  static const std::vector<std::string> k{"frfs", "specs", "designs", "runs", "jobs"};
  return k;
}

bool Workspace::valid_id(const std::string& id) {
  if (id.empty() || id.size() > 128 || id.front() == '.') return false;
  for (const char c : id)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_' || c == '.')) return false;
  return true;
}

fs::path Workspace::file_of(const std::string& kind, const std::string& id) const {
  return root_ / kind / (id + ".json");
}

std::string Workspace::encode(const std::string& kind, const std::string& id, const json& data) {
  const json envelope = {{"schema", kRecordSchema}, {"kind", kind}, {"id", id}, {"data", data}};
  return dump_json_checked(envelope) + "\n";
}

json Workspace::read_record(const fs::path& file, const std::string& kind, const std::string& id) {
  std::string text;
  try {
    text = read_file(file.string());
  } catch (const std::exception& e) {
    throw std::runtime_error(std::string("cannot read: ") + e.what());
  }
  if (text.empty()) throw std::runtime_error("damaged: the file is empty");
  json j;
  try {
    j = parse_json(text, file.filename().string(), 512);
  } catch (const std::exception& e) {
    throw std::runtime_error(std::string("damaged: ") + e.what());
  }
  if (!j.is_object() || !j.contains("schema") || !j["schema"].is_string())
    throw std::runtime_error("damaged: no \"schema\" string (expected \"" + std::string(kRecordSchema) + "\")");
  const std::string schema = j["schema"];
  const std::string family = "fdtune.workspace_record/";
  if (schema.rfind(family, 0) == 0 && schema != kRecordSchema) {
    int version = 0;
    try {
      version = std::stoi(schema.substr(family.size()));
    } catch (...) {
    }
    if (version > 1)
      throw std::runtime_error("refused: schema \"" + schema + "\" is newer than this server reads (\"" +
                               std::string(kRecordSchema) + "\"); upgrade fdtune to open it");
  }
  if (schema != kRecordSchema)
    throw std::runtime_error("damaged: schema \"" + schema + "\" is not \"" + std::string(kRecordSchema) + "\"");
  if (j.value("kind", "") != kind) throw std::runtime_error("damaged: \"kind\" is not \"" + kind + "\"");
  if (j.value("id", "") != id) throw std::runtime_error("damaged: \"id\" does not match the file name");
  if (!j.contains("data") || !j["data"].is_object()) throw std::runtime_error("damaged: no \"data\" object");
  return std::move(j["data"]);
}

Workspace::Workspace(fs::path root) : root_(std::move(root)) {
  for (const auto& kind : kinds()) {
    const fs::path dir = root_ / kind;
    fs::create_directories(dir);
    auto& records = records_[kind];
    for (const auto& entry : fs::directory_iterator(dir)) {
      const std::string name = entry.path().filename().string();
      if (name.find(".tmp-") != std::string::npos) {  // an interrupted atomic write
        std::error_code ec;
        fs::remove(entry.path(), ec);
        continue;
      }
      if (!entry.is_regular_file() || entry.path().extension() != ".json") continue;
      was_empty_ = false;
      const std::string id = entry.path().stem().string();
      if (!valid_id(id)) {
        damaged_.push_back({kind, entry.path().string(), "damaged: the file name is not a valid id"});
        continue;
      }
      try {
        records.emplace(id, std::make_shared<const json>(read_record(entry.path(), kind, id)));
      } catch (const std::exception& e) {
        damaged_.push_back({kind, entry.path().string(), e.what()});
      }
    }
  }
}

void Workspace::put(const std::string& kind, const std::string& id, const json& data) {
  if (!valid_id(id)) throw std::invalid_argument("id: not a valid record id");
  const std::string text = encode(kind, id, data);
  std::lock_guard lock(mutex_);
  write_file_atomic(file_of(kind, id).string(), text);  // std::system_error on I/O failure
  records_[kind][id] = std::make_shared<const json>(data);
}

Workspace::Shared Workspace::get(const std::string& kind, const std::string& id) const {
  std::lock_guard lock(mutex_);
  const auto k = records_.find(kind);
  if (k == records_.end()) return nullptr;
  const auto it = k->second.find(id);
  if (it == k->second.end()) return nullptr;
  return it->second;
}

std::vector<std::pair<std::string, Workspace::Shared>> Workspace::list(const std::string& kind) const {
  std::lock_guard lock(mutex_);
  std::vector<std::pair<std::string, Shared>> out;
  if (const auto k = records_.find(kind); k != records_.end())
    for (const auto& [id, data] : k->second) out.emplace_back(id, data);
  return out;
}

std::size_t Workspace::count(const std::string& kind) const {
  std::lock_guard lock(mutex_);
  const auto k = records_.find(kind);
  return k == records_.end() ? 0 : k->second.size();
}

bool Workspace::remove(const std::string& kind, const std::string& id) {
  std::lock_guard lock(mutex_);
  auto& records = records_[kind];
  const auto it = records.find(id);
  if (it == records.end()) return false;
  std::error_code ec;
  fs::remove(file_of(kind, id), ec);
  if (ec) throw std::runtime_error("remove " + kind + "/" + id + ": " + ec.message());
  records.erase(it);
  return true;
}

std::vector<DamagedRecord> Workspace::damaged(const std::string& kind) const {
  std::lock_guard lock(mutex_);
  std::vector<DamagedRecord> out;
  for (const auto& d : damaged_)
    if (kind.empty() || d.kind == kind) out.push_back(d);
  return out;
}

std::string Workspace::new_id(const std::string& kind) const {
  static std::mutex m;
  static std::mt19937_64 rng{std::random_device{}()};
  std::lock_guard lock(m);
  for (;;) {
    const std::time_t now = std::chrono::system_clock::to_time_t(std::chrono::system_clock::now());
    std::tm tm{};
    gmtime_r(&now, &tm);
    char stamp[32];
    std::strftime(stamp, sizeof stamp, "%Y%m%d-%H%M%S", &tm);
    char hex[8];
    std::snprintf(hex, sizeof hex, "%06x", static_cast<unsigned>(rng() & 0xffffffu));
    const std::string id = std::string(stamp) + "-" + hex;
    if (!get(kind, id)) return id;
  }
}

}  // namespace fdtune::server
