#pragma once
// Detections / labels JSON, used by every command that reads or writes boxes:
//   {"format": "lde-detections", "version": 1, "coordinates": "learner",
//    "frames": [{"sequence": S, "index": I,
//                "boxes": [{"x","y","z","l","w","h","yaw","score","class"}]}]}
// Boxes are in the learner's sensor frame (docs/architecture.md#conventions); `score` is absent for
// ground truth. Unknown keys (at the top, per frame, per box) are kept and written back.

#include <filesystem>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "lde/core/box.hpp"

namespace lde::io {

inline constexpr int kDetectionsFormatVersion = 1;

struct Detection {
  core::Box3D box;              // learner sensor frame
  std::optional<double> score;  // absent for ground truth
  std::string cls = "vehicle";
  nlohmann::json extra = nlohmann::json::object();  // unknown keys, kept
};

struct FrameDetections {
  std::string sequence;
  int index = 0;
  std::vector<Detection> boxes;
  nlohmann::json extra = nlohmann::json::object();
};

struct DetectionSet {
  std::string coordinates = "learner";
  std::vector<FrameDetections> frames;
  nlohmann::json extra = nlohmann::json::object();

  /// The frame with this key, or nullptr.
  const FrameDetections* find(const std::string& sequence, int index) const;
};

/// Reads and validates a detections file; DataError names the file and the JSON path of the bad
/// field (`frames[3].boxes[0].yaw`).
DetectionSet read_detections(const std::filesystem::path& path);
/// Writes atomically (temporary file + rename).
void write_detections(const DetectionSet& set, const std::filesystem::path& path);

nlohmann::json to_json(const DetectionSet& set);
/// `source` names the origin in error messages.
DetectionSet detections_from_json(const nlohmann::json& j, const std::string& source);

}  // namespace lde::io
