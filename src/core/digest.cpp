#include "lde/core/digest.hpp"

#include <fmt/format.h>

#include <fstream>
#include <vector>

#include "lde/core/error.hpp"

namespace lde::core {
namespace {

constexpr std::uint64_t kFnvBasis = 0xcbf29ce484222325ULL;
constexpr std::uint64_t kFnvPrime = 0x100000001b3ULL;

std::uint64_t fnv1a(std::uint64_t h, const char* p, std::size_t n) {
  for (std::size_t i = 0; i < n; ++i) {
    h ^= static_cast<unsigned char>(p[i]);
    h *= kFnvPrime;
  }
  return h;
}

}  // namespace

std::string fnv1a64_hex(std::string_view bytes) {
  return fmt::format("{:016x}", fnv1a(kFnvBasis, bytes.data(), bytes.size()));
}

std::string file_digest(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw IoError(path.string(), "cannot open for reading");
  std::uint64_t h = kFnvBasis;
  std::vector<char> buf(1 << 20);
  while (in) {
    in.read(buf.data(), static_cast<std::streamsize>(buf.size()));
    h = fnv1a(h, buf.data(), static_cast<std::size_t>(in.gcount()));
  }
  if (in.bad()) throw IoError(path.string(), "read failed");
  return fmt::format("{:016x}", h);
}

}  // namespace lde::core
