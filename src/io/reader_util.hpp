#pragma once
// Private to the dataset readers (opv2v, v2xsim, dair): typed access to parsed JSON and YAML that
// names the file and the path of the offending key in every error (`vehicles.412.extent[1]`), and
// small geometry helpers shared by the readers.

#include <yaml-cpp/yaml.h>

#include <Eigen/Geometry>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "lde/core/error.hpp"
#include "lde/core/frame.hpp"

namespace lde::io::rd {

/// A JSON value with the file it came from and its path in the document.
class Json {
 public:
  Json(const nlohmann::json& j, std::string file, std::string path)
      : j_(&j), file_(std::move(file)), path_(std::move(path)) {}

  const nlohmann::json& raw() const { return *j_; }
  const std::string& file() const { return file_; }
  const std::string& path() const { return path_; }
  [[noreturn]] void fail(const std::string& reason) const { throw DataError(file_, path_, reason); }

  bool is_object() const { return j_->is_object(); }
  bool is_array() const { return j_->is_array(); }
  Json at(const std::string& key) const;
  std::optional<Json> find(const std::string& key) const;
  Json operator[](std::size_t i) const;
  std::size_t size() const;  // of an array (fails otherwise)
  double number() const;     // finite
  std::string str() const;
  /// A number or a string holding one (DAIR writes some numbers as strings).
  double number_or_numeric_string() const;
  std::int64_t integer() const;  // an integer or an integral string
  bool boolean() const;
  /// [x, y, z] or [[x], [y], [z]].
  Eigen::Vector3d vec3() const;
  /// A 3×3 rotation as [[r00, r01, r02], ...] or a flat list of 9; must be orthonormal, det +1.
  Eigen::Matrix3d rotation3() const;

 private:
  std::string child(const std::string& key) const { return path_.empty() ? key : path_ + "." + key; }
  const nlohmann::json* j_;
  std::string file_;
  std::string path_;
};

/// Reads and parses a JSON file (IoError if unreadable, DataError on a syntax error).
nlohmann::json load_json(const std::filesystem::path& path);

/// A YAML node with the file it came from and its path.
class Yaml {
 public:
  Yaml(YAML::Node n, std::string file, std::string path)
      : n_(std::move(n)), file_(std::move(file)), path_(std::move(path)) {}

  const YAML::Node& raw() const { return n_; }
  const std::string& file() const { return file_; }
  const std::string& path() const { return path_; }
  [[noreturn]] void fail(const std::string& reason) const { throw DataError(file_, path_, reason); }

  bool is_map() const { return n_.IsMap(); }
  Yaml at(const std::string& key) const;
  std::optional<Yaml> find(const std::string& key) const;
  Yaml operator[](std::size_t i) const;
  std::size_t size() const;  // of a sequence (fails otherwise)
  double number() const;     // finite
  std::int64_t integer() const;
  std::string str() const;
  /// A sequence of exactly `n` finite numbers.
  std::vector<double> numbers(std::size_t n) const;
  /// The entries of a map, keys as strings, in document order.
  std::vector<std::pair<std::string, Yaml>> entries() const;

 private:
  std::string child(const std::string& key) const { return path_.empty() ? key : path_ + "." + key; }
  YAML::Node n_;
  std::string file_;
  std::string path_;
};

/// Reads and parses a YAML file (IoError if unreadable, DataError on a syntax error).
Yaml load_yaml(const std::filesystem::path& path);

/// Parses a whole decimal integer (optional sign); nullopt otherwise.
std::optional<std::int64_t> parse_int(const std::string& s);

/// Sorted names of the sub-directories / files of `dir` (IoError if it cannot be listed).
std::vector<std::string> list_dirs(const std::filesystem::path& dir);
std::vector<std::string> list_files(const std::filesystem::path& dir);

/// A rigid transform from a rotation and translation.
Eigen::Isometry3d make_isometry(const Eigen::Matrix3d& R, const Eigen::Vector3d& t);

/// The shortest text that reads back to `v`, in a form YAML 1.1 readers (PyYAML) take for a
/// float: always with a '.' (1 → "1.0", 1e-05 → "1.0e-05"); non-finite values are a usage error.
std::string yaml_float(double v);

}  // namespace lde::io::rd
