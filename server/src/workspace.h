#pragma once
// The persistent workspace: one schema-versioned JSON file per resource or job record,
// <root>/<kind>/<id>.json, written atomically (temp file, fsync, rename, fsync of the directory).
// Everything is loaded at open; damaged files and files of a newer schema are listed, not fatal.

#include <nlohmann/json.hpp>

#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

namespace fdtune::server {

/// Envelope schema of every workspace file: {"schema", "kind", "id", "data"}.
inline constexpr const char* kRecordSchema = "fdtune.workspace_record/1";

/// A file that could not be loaded: its kind directory, path, and why.
struct DamagedRecord {
  std::string kind;
  std::string file;
  std::string reason;
};

class Workspace {
 public:
  /// The record kinds (subdirectories).
  static const std::vector<std::string>& kinds();

  /// Opens (creating directories) and loads every record; leftover temp files are removed.
  explicit Workspace(std::filesystem::path root);

  /// True when the workspace had no record files when opened (first start).
  bool was_empty() const { return was_empty_; }
  const std::filesystem::path& root() const { return root_; }

  /// Writes the record atomically and caches it. Throws std::runtime_error on I/O failure.
  void put(const std::string& kind, const std::string& id, const nlohmann::json& data);
  /// A stored record, shared read-only (a put replaces the pointer, never the document).
  using Shared = std::shared_ptr<const nlohmann::json>;
  /// The record, or null when there is none (no copy of the document).
  Shared get(const std::string& kind, const std::string& id) const;
  /// All records of a kind in id order, without copying the documents.
  std::vector<std::pair<std::string, Shared>> list(const std::string& kind) const;
  /// How many records of a kind there are.
  std::size_t count(const std::string& kind) const;
  /// Removes the record file; false if there was none.
  bool remove(const std::string& kind, const std::string& id);
  std::vector<DamagedRecord> damaged(const std::string& kind = "") const;

  /// A fresh id: a time-ordered prefix and random hex ("20261223-223512-4f3a9c").
  std::string new_id(const std::string& kind) const;
  /// Reads one record file (used by open and by tests): the envelope's data, or throws
  /// std::runtime_error with the reason (damaged, wrong kind/id, newer schema).
  static nlohmann::json read_record(const std::filesystem::path& file, const std::string& kind, const std::string& id);
  /// The serialised envelope written for a record.
  static std::string encode(const std::string& kind, const std::string& id, const nlohmann::json& data);

  /// True if `id` can name a record file (letters, digits, '-', '_', '.', not starting with '.').
  static bool valid_id(const std::string& id);

 private:
  std::filesystem::path file_of(const std::string& kind, const std::string& id) const;

  std::filesystem::path root_;
  bool was_empty_ = true;
  mutable std::mutex mutex_;
  std::map<std::string, std::map<std::string, Shared>> records_;
  std::vector<DamagedRecord> damaged_;
};

}  // namespace fdtune::server
