#include "lde/pipeline/store.hpp"

#include <fmt/format.h>

#include <fstream>

#include "lde/core/digest.hpp"
#include "lde/core/error.hpp"
#include "lde/core/log.hpp"
#include "lde/io/atomic_file.hpp"

namespace lde::pipeline {

namespace fs = std::filesystem;
using json = nlohmann::ordered_json;

std::string stage_key(const json& what) {
  return core::fnv1a64_hex(nlohmann::json::parse(what.dump()).dump());
}

json read_json(const fs::path& p) {
  std::ifstream in(p);
  if (!in) throw IoError(p.string(), "cannot be read");
  try {
    return json::parse(in);
  } catch (const json::exception& e) {
    throw DataError(p.string(), "(file)", std::string("not valid JSON: ") + e.what());
  }
}

bool Store::complete(const std::string& kind, const std::string& key) {
  const std::string id = kind + "/" + key;
  if (auto it = verified_.find(id); it != verified_.end()) return it->second;
  const fs::path d = dir(kind, key);
  const fs::path done = d / "done.json";
  if (!fs::exists(done)) return false;
  std::string problem;
  try {
    const json j = read_json(done);
    for (const auto& [name, f] : j.at("files").items()) {
      const fs::path p = d / name;
      std::error_code ec;
      const auto size = fs::file_size(p, ec);
      if (ec) {
        problem = name + " is missing";
      } else if (size != f.at("bytes").get<std::uintmax_t>()) {
        problem = fmt::format("{} has {} bytes, {} recorded", name, size,
                              f.at("bytes").get<std::uintmax_t>());
      } else if (core::file_digest(p) != f.at("fnv1a64").get<std::string>()) {
        problem = name + " does not match its checksum";
      }
      if (!problem.empty()) break;
    }
  } catch (const std::exception& e) {
    problem = std::string("done.json unreadable: ") + e.what();
  }
  if (!problem.empty()) {
    log().warn("cached {} is corrupt ({}): recomputing it", id, problem);
    std::error_code ec;
    fs::remove_all(d, ec);
    return false;
  }
  return verified_[id] = true;
}

void Store::finish(const std::string& kind, const std::string& key,
                   const std::vector<std::string>& files, const json& what) {
  const fs::path d = dir(kind, key);
  json j;
  j["store_version"] = kStoreVersion;
  j["kind"] = kind;
  j["key"] = key;
  j["what"] = what;
  for (const auto& name : files) {
    const fs::path p = d / name;
    j["files"][name] = {{"bytes", fs::file_size(p)}, {"fnv1a64", core::file_digest(p)}};
  }
  io::write_file_atomic(d / "done.json", j.dump(2) + "\n");
  verified_[kind + "/" + key] = true;
}

}  // namespace lde::pipeline
