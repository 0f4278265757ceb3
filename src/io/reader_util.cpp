#include "reader_util.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <charconv>
#include <system_error>

#include "json_fields.hpp"
#include "lde/io/atomic_file.hpp"

namespace lde::io::rd {

namespace fs = std::filesystem;

// ---------------------------------------------------------------------------------------------
// JSON

Json Json::at(const std::string& key) const {
  if (!j_->is_object()) fail(fmt::format("expected an object, got {}", j_->type_name()));
  auto it = j_->find(key);
  if (it == j_->end()) throw DataError(file_, child(key), "missing required field");
  return {*it, file_, child(key)};
}

std::optional<Json> Json::find(const std::string& key) const {
  if (!j_->is_object()) fail(fmt::format("expected an object, got {}", j_->type_name()));
  auto it = j_->find(key);
  if (it == j_->end() || it->is_null()) return std::nullopt;
  return Json{*it, file_, child(key)};
}

Json Json::operator[](std::size_t i) const {
  return {(*j_)[i], file_, fmt::format("{}[{}]", path_, i)};
}

std::size_t Json::size() const {
  if (!j_->is_array()) fail(fmt::format("expected an array, got {}", j_->type_name()));
  return j_->size();
}

double Json::number() const {
  if (!j_->is_number()) fail(fmt::format("expected a number, got {}", j_->type_name()));
  const double v = j_->get<double>();
  if (!std::isfinite(v)) fail("not a finite number");
  return v;
}

double Json::number_or_numeric_string() const {
  if (j_->is_string()) {
    const std::string s = j_->get<std::string>();
    double v = 0;
    auto [p, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
    if (ec != std::errc() || p != s.data() + s.size() || !std::isfinite(v))
      fail(fmt::format("expected a number, got the string '{}'", s));
    return v;
  }
  return number();
}

std::int64_t Json::integer() const {
  if (j_->is_number_integer()) return j_->get<std::int64_t>();
  if (j_->is_string()) {
    auto v = parse_int(j_->get<std::string>());
    if (!v) fail(fmt::format("expected an integer, got the string '{}'", j_->get<std::string>()));
    return *v;
  }
  fail(fmt::format("expected an integer, got {}", j_->type_name()));
}

std::string Json::str() const {
  if (!j_->is_string()) fail(fmt::format("expected a string, got {}", j_->type_name()));
  return j_->get<std::string>();
}

bool Json::boolean() const {
  if (!j_->is_boolean()) fail(fmt::format("expected true or false, got {}", j_->type_name()));
  return j_->get<bool>();
}

Eigen::Vector3d Json::vec3() const {
  const std::size_t n = size();
  if (n != 3) fail(fmt::format("expected 3 values, got {}", n));
  Eigen::Vector3d v;
  for (std::size_t i = 0; i < 3; ++i) {
    Json e = (*this)[i];
    if (e.is_array()) {
      if (e.size() != 1) e.fail("expected [x], [y], [z]");
      v[i] = e[0].number_or_numeric_string();
    } else {
      v[i] = e.number_or_numeric_string();
    }
  }
  return v;
}

Eigen::Matrix3d Json::rotation3() const {
  const std::size_t n = size();
  Eigen::Matrix3d R;
  if (n == 9) {
    for (std::size_t i = 0; i < 9; ++i) R(i / 3, i % 3) = (*this)[i].number_or_numeric_string();
  } else if (n == 3) {
    for (std::size_t r = 0; r < 3; ++r) {
      Json row = (*this)[r];
      if (row.size() != 3) row.fail("expected a row of 3 values");
      for (std::size_t c = 0; c < 3; ++c) R(r, c) = row[c].number_or_numeric_string();
    }
  } else {
    fail(fmt::format("expected a 3x3 matrix, got {} values", n));
  }
  const double err = (R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
  // Calibration files carry ~1e-6 rounding; a real error is far larger.
  if (err > 1e-3 || R.determinant() < 0)
    fail(fmt::format("not a rotation matrix (|RᵀR − I| = {:.3g}, det = {:.3g})", err, R.determinant()));
  return R;
}

nlohmann::json load_json(const fs::path& path) {
  const std::string text = read_file(path);
  detail::check_json_depth(text, path.string());
  try {
    return nlohmann::json::parse(text);
  } catch (const nlohmann::json::exception& e) {
    // parse_error, and out_of_range for a number beyond double (1e400; found by fuzz_detections).
    throw DataError(path.string(), "", std::string("malformed JSON: ") + e.what());
  }
}

// ---------------------------------------------------------------------------------------------
// YAML

Yaml Yaml::at(const std::string& key) const {
  auto v = find(key);
  if (!v) throw DataError(file_, child(key), "missing required key");
  return *v;
}

std::optional<Yaml> Yaml::find(const std::string& key) const {
  if (!n_.IsMap()) fail("expected a map");
  // Iterate instead of operator[] so that keys written as integers (`412:`) match "412".
  for (auto it = n_.begin(); it != n_.end(); ++it) {
    if (it->first.IsScalar() && it->first.Scalar() == key) {
      if (it->second.IsNull()) return std::nullopt;
      return Yaml{it->second, file_, child(key)};
    }
  }
  return std::nullopt;
}

Yaml Yaml::operator[](std::size_t i) const {
  return {n_[i], file_, fmt::format("{}[{}]", path_, i)};
}

std::size_t Yaml::size() const {
  if (!n_.IsSequence()) fail("expected a list");
  return n_.size();
}

double Yaml::number() const {
  if (!n_.IsScalar()) fail("expected a number");
  const std::string& s = n_.Scalar();
  double v = 0;
  const char* first = s.data();
  if (!s.empty() && s[0] == '+') ++first;
  auto [p, ec] = std::from_chars(first, s.data() + s.size(), v);
  if (ec != std::errc() || p != s.data() + s.size()) fail(fmt::format("expected a number, got '{}'", s));
  if (!std::isfinite(v)) fail("not a finite number");
  return v;
}

std::int64_t Yaml::integer() const {
  if (!n_.IsScalar()) fail("expected an integer");
  auto v = parse_int(n_.Scalar());
  if (!v) fail(fmt::format("expected an integer, got '{}'", n_.Scalar()));
  return *v;
}

std::string Yaml::str() const {
  if (!n_.IsScalar()) fail("expected a string");
  return n_.Scalar();
}

std::vector<double> Yaml::numbers(std::size_t n) const {
  const std::size_t got = size();
  if (got != n) fail(fmt::format("expected {} numbers, got {}", n, got));
  std::vector<double> out(n);
  for (std::size_t i = 0; i < n; ++i) out[i] = (*this)[i].number();
  return out;
}

std::vector<std::pair<std::string, Yaml>> Yaml::entries() const {
  if (!n_.IsMap()) fail("expected a map");
  std::vector<std::pair<std::string, Yaml>> out;
  for (auto it = n_.begin(); it != n_.end(); ++it) {
    if (!it->first.IsScalar()) fail("map key is not a scalar");
    const std::string key = it->first.Scalar();
    out.emplace_back(key, Yaml{it->second, file_, child(key)});
  }
  return out;
}

Yaml load_yaml(const fs::path& path) {
  const std::string text = read_file(path);
  try {
    return {YAML::Load(text), path.string(), ""};
  } catch (const YAML::Exception& e) {
    throw DataError(path.string(), "", std::string("malformed YAML: ") + e.what());
  }
}

// ---------------------------------------------------------------------------------------------

std::optional<std::int64_t> parse_int(const std::string& s) {
  std::int64_t v = 0;
  const char* first = s.data();
  if (!s.empty() && s[0] == '+') ++first;
  auto [p, ec] = std::from_chars(first, s.data() + s.size(), v);
  if (s.empty() || ec != std::errc() || p != s.data() + s.size()) return std::nullopt;
  return v;
}

namespace {
std::vector<std::string> list(const fs::path& dir, bool dirs) {
  std::vector<std::string> out;
  std::error_code ec;
  fs::directory_iterator it(dir, ec);
  if (ec) throw IoError(dir.string(), "cannot list directory: " + ec.message());
  for (const auto& e : it) {
    std::error_code ec2;
    const bool is_dir = e.is_directory(ec2);
    if (dirs ? is_dir : (!is_dir && e.is_regular_file(ec2))) out.push_back(e.path().filename().string());
  }
  std::sort(out.begin(), out.end());
  return out;
}
}  // namespace

std::vector<std::string> list_dirs(const fs::path& dir) { return list(dir, true); }
std::vector<std::string> list_files(const fs::path& dir) { return list(dir, false); }

Eigen::Isometry3d make_isometry(const Eigen::Matrix3d& R, const Eigen::Vector3d& t) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = R;
  T.translation() = t;
  return T;
}

std::string yaml_float(double v) {
  if (!std::isfinite(v)) throw UsageError("cannot write a non-finite number to YAML");
  std::string s = fmt::format("{}", v);
  const auto e = s.find_first_of("eE");
  if (s.find('.') == std::string::npos) {
    if (e == std::string::npos) s += ".0";
    else s.insert(e, ".0");
  }
  return s;
}

}  // namespace lde::io::rd
