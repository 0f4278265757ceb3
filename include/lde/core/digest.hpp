#pragma once
// Content digests for cache keys and artefact checks: 64-bit FNV-1a as 16 hex digits. Fast and
// stable across runs and machines; not a cryptographic checksum (it detects damage, not tampering).

#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>

namespace lde::core {

/// FNV-1a of `bytes`, 16 hex digits.
std::string fnv1a64_hex(std::string_view bytes);
/// FNV-1a of a file's bytes, 16 hex digits; IoError when it cannot be read.
std::string file_digest(const std::filesystem::path& path);

}  // namespace lde::core
