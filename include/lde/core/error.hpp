#pragma once

#include <stdexcept>
#include <string>

namespace lde {

/// Base of every error the library throws for bad input or a failed operation. The CLI maps the
/// subclasses to exit codes (docs/architecture.md#errors-and-exit-codes): UsageError/ConfigError 2,
/// DataError 3, anything else 1.
class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& message) : std::runtime_error(message) {}
};

/// A command-line argument that makes no sense (unknown preset, F <= 0, ...).
class UsageError : public Error {
 public:
  explicit UsageError(const std::string& message) : Error(message) {}
};

/// A configuration value that is missing, of the wrong type or out of range. `key` names it
/// (`profile.backbone.layers`), `source` the file it came from (empty for flags).
class ConfigError : public Error {
 public:
  ConfigError(std::string source, std::string key, const std::string& reason);
  const std::string& source() const { return source_; }
  const std::string& key() const { return key_; }

 private:
  std::string source_;
  std::string key_;
};

/// Bad data: a malformed, truncated or inconsistent file, or a value in it that is out of range.
/// `path` names the file, `field` the key or section within it (may be empty).
class DataError : public Error {
 public:
  DataError(std::string path, std::string field, const std::string& reason);
  const std::string& path() const { return path_; }
  const std::string& field() const { return field_; }

 private:
  std::string path_;
  std::string field_;
};

/// A failed file-system operation (cannot create, write, rename, ...).
class IoError : public Error {
 public:
  IoError(std::string path, const std::string& reason);
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

}  // namespace lde
