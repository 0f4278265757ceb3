#pragma once
// The native dataset format (docs/architecture.md#data-model), versioned; field by field in
// docs/formats.md:
//   DIR/dataset.yaml                          format, format_version, name, domain, bev_range,
//                                             attributes (preset, seed, ...), splits (name ->
//                                             {sequences: [...]} or {frames: [positions]}),
//                                             frames (ordered list of {sequence, index})
//   DIR/frames/<seq>/<index:06d>/frame.json   timestamp, agents (id, kind, pose [R|t], lidar spec,
//                                             own box, point count), objects (id, class, type,
//                                             box, points per agent)
//   DIR/frames/<seq>/<index:06d>/agent_<id>.bin   float32 N×4 [x, y, z, intensity], little-endian
// Every value round-trips bit-exactly. The whole dataset is written into DIR.partial and renamed
// to DIR when complete (dataset.yaml last), so an interrupted or failed write leaves nothing that
// looks like a dataset, and an overwrite keeps the previous DIR until the new one is complete.
// Readers validate every field: DataError names the file and the field (`agents[1].lidar.range_m`).

#include <filesystem>
#include <map>
#include <string>

#include "lde/core/dataset.hpp"
#include "lde/core/progress.hpp"

namespace lde::io {

inline constexpr int kNativeFormatVersion = 1;

struct NativeWriteOptions {
  bool overwrite = false;  // replace an existing DIR (otherwise an existing DIR is an IoError)
  std::map<std::string, std::string> attributes;  // extra metadata kept in dataset.yaml
  ProgressOptions progress;
};

/// Writes every frame of `dataset` to `dir` (atomic, see above). Throws IoError / DataError.
void write_native_dataset(const core::Dataset& dataset, const std::filesystem::path& dir,
                          const NativeWriteOptions& options = {});

/// A dataset in the native format. Opening reads and validates dataset.yaml; frames are read on
/// demand. Every malformed file raises DataError naming the file and the field.
class NativeDataset final : public core::IndexedDataset {
 public:
  explicit NativeDataset(std::filesystem::path dir);

  std::size_t size() const override;
  core::Frame frame(std::size_t i) const override;
  const std::map<std::string, std::string>& attributes() const { return attributes_; }
  const std::filesystem::path& dir() const { return dir_; }

 protected:
  std::string unknown_split_message(const std::string& name) const override;

 private:
  void load_index();  // reads and validates dataset.yaml

  std::filesystem::path dir_;
  std::map<std::string, std::string> attributes_;
  std::vector<std::pair<std::string, int>> frames_;  // (sequence, index)
};

/// Writes one frame's files into `frame_dir` (used by write_native_dataset and by converters).
void write_native_frame(const core::Frame& frame, const std::filesystem::path& frame_dir);
/// Reads one frame's files from `frame_dir`.
core::Frame read_native_frame(const std::filesystem::path& frame_dir);

}  // namespace lde::io
