// Atomic file writes, file reads and extension-based dispatch to the codecs.
#include "atomic_file.h"
#include "fdtune/engine/codecs.h"

#include <nlohmann/json.hpp>

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cctype>
#include <random>
#include <stdexcept>
#include <system_error>

namespace fdtune {
namespace detail {
namespace {

[[noreturn]] void throw_errno(int error, const std::string& what) {
  throw std::system_error(error, std::generic_category(), what);
}

std::string directory_of(const std::string& path) {
  const auto slash = path.find_last_of('/');
  if (slash == std::string::npos) return ".";
  if (slash == 0) return "/";
  return path.substr(0, slash);
}

void fsync_path(const std::string& path, int flags, const std::string& what) {
  const int fd = ::open(path.c_str(), flags | O_CLOEXEC);
  if (fd < 0) throw_errno(errno, what + ": cannot open \"" + path + "\"");
  if (::fsync(fd) != 0 && errno != EINVAL) {  // EINVAL: the file system does not support fsync here
    const int error = errno;
    ::close(fd);
    throw_errno(error, what + ": fsync \"" + path + "\"");
  }
  ::close(fd);
}

}  // namespace

std::string create_temp_file(const std::string& path) {
  static std::atomic<unsigned> counter{0};
  std::random_device rd;
  for (int attempt = 0; attempt < 100; ++attempt) {
    const std::string temp = path + ".tmp-" + std::to_string(::getpid()) + "-" + std::to_string(counter++) + "-" +
                             std::to_string(rd() % 1000000u);
    const int fd = ::open(temp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
    if (fd >= 0) {
      ::close(fd);
      return temp;
    }
    if (errno != EEXIST) throw_errno(errno, "write \"" + path + "\": cannot create temp file \"" + temp + "\"");
  }
  throw_errno(EEXIST, "write \"" + path + "\": cannot create a unique temp file");
}

void discard_temp_file(const std::string& temp) noexcept { ::unlink(temp.c_str()); }

void commit_temp_file(const std::string& temp, const std::string& path) {
  try {
    fsync_path(temp, O_RDONLY, "write \"" + path + "\"");
    if (::rename(temp.c_str(), path.c_str()) != 0)
      throw_errno(errno, "write \"" + path + "\": rename from \"" + temp + "\"");
  } catch (...) {
    discard_temp_file(temp);
    throw;
  }
  fsync_path(directory_of(path), O_RDONLY | O_DIRECTORY, "write \"" + path + "\"");
}

}  // namespace detail

void write_file_atomic(const std::string& path, const std::string& contents) {
  const std::string temp = detail::create_temp_file(path);
  try {
    const int fd = ::open(temp.c_str(), O_WRONLY | O_TRUNC | O_CLOEXEC);
    if (fd < 0) detail::throw_errno(errno, "write \"" + path + "\": cannot open temp file \"" + temp + "\"");
    std::size_t done = 0;
    while (done < contents.size()) {
      const ssize_t n = ::write(fd, contents.data() + done, contents.size() - done);
      if (n < 0 && errno == EINTR) continue;
      if (n < 0) {
        const int error = errno;
        ::close(fd);
        detail::throw_errno(error, "write \"" + path + "\"");
      }
      done += static_cast<std::size_t>(n);
    }
    if (::fsync(fd) != 0 && errno != EINVAL) {
      const int error = errno;
      ::close(fd);
      detail::throw_errno(error, "write \"" + path + "\": fsync");
    }
    if (::close(fd) != 0) detail::throw_errno(errno, "write \"" + path + "\": close");
  } catch (...) {
    detail::discard_temp_file(temp);
    throw;
  }
  detail::commit_temp_file(temp, path);
}

std::string read_file(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) detail::throw_errno(errno, "cannot read \"" + path + "\"");
  std::string out;
  char buffer[65536];
  for (;;) {
    const ssize_t n = ::read(fd, buffer, sizeof buffer);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) {
      const int error = errno;
      ::close(fd);
      detail::throw_errno(error, "cannot read \"" + path + "\"");
    }
    if (n == 0) break;
    out.append(buffer, static_cast<std::size_t>(n));
  }
  ::close(fd);
  return out;
}

namespace {

enum class Format { Json, Csv, Mat };

std::string extension_of(const std::string& path) {
  const auto slash = path.find_last_of('/');
  const auto dot = path.find_last_of('.');
  if (dot == std::string::npos || (slash != std::string::npos && dot < slash)) return "";
  std::string ext = path.substr(dot);
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  return ext;
}

Format frf_format(const std::string& path) {
  const std::string ext = extension_of(path);
  if (ext == ".json") return Format::Json;
  if (ext == ".csv") return Format::Csv;
  if (ext == ".mat") return Format::Mat;
  throw_invalid(path, "unsupported extension \"" + ext + "\" for an FRF file (supported: .json, .csv, .mat)");
}

/// Prefixes codec errors with the file they came from.
template <typename F>
auto with_path(const std::string& path, F f) {
  try {
    return f();
  } catch (const std::invalid_argument& e) {
    const std::string what = e.what();
    if (what.rfind(path, 0) == 0) throw;
    throw std::invalid_argument(path + ": " + what);
  }
}

}  // namespace

FrequencyResponseSet read_frf_file(const std::string& path) {
  switch (frf_format(path)) {
    case Format::Json: {
      const std::string text = read_file(path);
      return with_path(path, [&] { return frf_set_from_json(parse_json(text, path)); });
    }
    case Format::Csv: {
      const std::string text = read_file(path);
      return with_path(path, [&] { return frf_set_from_csv(text); });
    }
    case Format::Mat:
      return read_mat(path);
  }
  throw_invalid(path, "unreachable");
}

void write_frf_file(const FrequencyResponseSet& set, const std::string& path, MatVersion mat_version) {
  switch (frf_format(path)) {
    case Format::Json:
      write_file_atomic(path, dump_json_checked(to_json(set)) + "\n");
      return;
    case Format::Csv:
      write_file_atomic(path, to_csv(set));
      return;
    case Format::Mat:
      write_mat(set, path, mat_version);
      return;
  }
}

StateSpace read_state_space_file(const std::string& path) {
  const std::string ext = extension_of(path);
  if (ext != ".json")
    throw_invalid(path, "unsupported extension \"" + ext + "\" for a state-space file (supported: .json)");
  const std::string text = read_file(path);
  return with_path(path, [&] { return state_space_from_json(parse_json(text, path)); });
}

void write_state_space_file(const StateSpace& sys, const std::string& path) {
  const std::string ext = extension_of(path);
  if (ext != ".json")
    throw_invalid(path, "unsupported extension \"" + ext + "\" for a state-space file (supported: .json)");
  write_file_atomic(path, dump_json_checked(to_json(sys)) + "\n");
}

}  // namespace fdtune
