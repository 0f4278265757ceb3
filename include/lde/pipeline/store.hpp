#pragma once
// The content-addressed artefact store of `lde experiment` (docs/experiments.md): every stage's
// artefacts live under ROOT/<kind>/<key>/, the key a digest of everything that produced it. A
// stage is complete when its done.json (written last, atomically) lists its files with their sizes
// and checksums and they still match; a damaged stage is detected, removed and recomputed.
// Torch-free.

#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace lde::pipeline {

inline constexpr int kStoreVersion = 1;

/// A stage key: 16 hex digits of FNV-1a over the canonical serialisation of `what` (keys sorted,
/// compact), so the key does not depend on the order in which the fields were written.
std::string stage_key(const nlohmann::ordered_json& what);

/// A JSON file; IoError when unreadable, DataError naming it when it is not JSON.
nlohmann::ordered_json read_json(const std::filesystem::path& path);

class Store {
 public:
  explicit Store(std::filesystem::path root) : root_(std::move(root)) {}
  const std::filesystem::path& root() const { return root_; }
  std::filesystem::path dir(const std::string& kind, const std::string& key) const {
    return root_ / kind / key;
  }

  /// done.json exists and every file it lists has its size and checksum. A damaged stage is removed
  /// (so it is recomputed) with a warning. Only a positive answer is remembered: a stage that is
  /// not complete now may be completed by a worker process (--jobs, Slurm).
  bool complete(const std::string& kind, const std::string& key);
  /// Records the stage complete: `files` (relative to its directory) with sizes and checksums, and
  /// `what` produced it.
  void finish(const std::string& kind, const std::string& key,
              const std::vector<std::string>& files, const nlohmann::ordered_json& what);

 private:
  std::filesystem::path root_;
  std::map<std::string, bool> verified_;
};

}  // namespace lde::pipeline
