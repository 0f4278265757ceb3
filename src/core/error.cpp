#include "lde/core/error.hpp"

#include <fmt/format.h>

namespace lde {

namespace {
std::string located(const std::string& where, const std::string& what, const std::string& reason) {
  if (where.empty() && what.empty()) return reason;
  if (what.empty()) return fmt::format("{}: {}", where, reason);
  if (where.empty()) return fmt::format("{}: {}", what, reason);
  return fmt::format("{}: {}: {}", where, what, reason);
}
}  // namespace

ConfigError::ConfigError(std::string source, std::string key, const std::string& reason)
    : Error(located(source, key, reason)), source_(std::move(source)), key_(std::move(key)) {}

DataError::DataError(std::string path, std::string field, const std::string& reason)
    : Error(located(path, field, reason)), path_(std::move(path)), field_(std::move(field)) {}

IoError::IoError(std::string path, const std::string& reason)
    : Error(located(path, "", reason)), path_(std::move(path)) {}

}  // namespace lde
