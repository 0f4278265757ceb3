#pragma once

#include <cstddef>
#include <filesystem>
#include <span>
#include <string>
#include <string_view>

namespace lde::io {

/// Writes `bytes` to `path` atomically: a temporary file in the same directory, flushed, then
/// renamed over `path`. On failure nothing at `path` changes and the temporary is removed; throws
/// IoError naming the file. The parent directory must exist. `fsync` = false skips the fsync
/// (still atomic against a crash of the program, not against a power cut); the native writer uses
/// it for files inside a not-yet-published dataset directory.
void write_file_atomic(const std::filesystem::path& path, std::span<const std::byte> bytes,
                       bool fsync = true);
void write_file_atomic(const std::filesystem::path& path, std::string_view text, bool fsync = true);

/// Reads a whole file; throws IoError naming it (missing, a directory, unreadable).
std::string read_file(const std::filesystem::path& path);

}  // namespace lde::io
