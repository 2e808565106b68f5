#pragma once
// Internal helpers for atomic file replacement (used by file_io.cpp and codec_mat.cpp).

#include <string>

namespace fdtune::detail {

/// Creates (exclusively, mode 0666 & ~umask) an empty temp file next to `path` and returns its name.
/// Throws std::system_error naming the path.
std::string create_temp_file(const std::string& path);
/// fsyncs `temp`, renames it over `path`, fsyncs the directory. Removes `temp` if any step fails.
void commit_temp_file(const std::string& temp, const std::string& path);
/// Removes `temp`, ignoring errors (cleanup after a failed write).
void discard_temp_file(const std::string& temp) noexcept;

}  // namespace fdtune::detail
