#pragma once

#include <filesystem>
#include <span>
#include <string_view>

namespace lde::io {

/// Writes `bytes` to `path` atomically: a temporary file in the same directory, flushed, then
/// renamed over `path`. On failure nothing at `path` changes; throws IoError.
void write_file_atomic(const std::filesystem::path& path, std::span<const std::byte> bytes);
void write_file_atomic(const std::filesystem::path& path, std::string_view text);

/// Reads a whole file; throws IoError naming it.
std::string read_file(const std::filesystem::path& path);

}  // namespace lde::io
