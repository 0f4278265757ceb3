#pragma once
// OPV2V (and V2XSet, same layout) as a core::Dataset, and the OPV2V exporter.
//
//   ROOT/<split>/<scenario>/<agent_id>/<timestamp>.pcd   the agent's LiDAR scan (sensor frame)
//   ROOT/<split>/<scenario>/<agent_id>/<timestamp>.yaml  lidar_pose [x, y, z, roll, yaw, pitch]
//                                                        (m, degrees, CARLA world); vehicles
//                                                        {id: {location, center, extent, angle}}
// <split> is train / validate / test (other folder names become splits of that name); a ROOT that
// holds scenarios directly gets 8:1:1 splits by scenario. Agent ids: the learner is the smallest
// non-negative id (OpenCOOD sorts the folder names as strings; we sort numerically — the two agree
// unless ids have different digit counts), negative ids are infrastructure (V2XSet's RSUs). Agent
// ids are the folder ids, except RSU folder −k, which becomes agent 1000000 + k (LDE's agent ids
// are non-negative).
//
// CARLA is left-handed (x forward, y right, z up); we flip y at this boundary, nowhere else:
// points (x, y, z) → (x, −y, z); poses [x, y, z, roll, yaw, pitch] (deg) → make_pose(x, −y, z,
// roll, −pitch, −yaw) (rad); boxes: centre = location + center with y flipped, l/w/h = 2·extent,
// yaw = −angle[1] (object roll and pitch are dropped: boxes are upright). Objects are the union of
// every agent's `vehicles`, all of class vehicle (an `obj_type` key, where a fork has one, maps
// car/van/truck/bus → vehicle, pedestrian, bicycle/motorcycle → cyclist); the learner's own body
// (its id in another agent's `vehicles`) is not an object but its `box_world`. Object points per
// agent are counted from the clouds (the dataset has none).
//
// Our exporter writes the same layout with binary PCDs (x y z intensity + packed rgb, so that
// OpenCOOD's Open3D-based `pcd_to_np` finds the intensity in the red channel) and adds an `lde`
// map to each yaml (ignored by OpenCOOD) with what OPV2V cannot hold: agent id, kind and order,
// the LiDAR spec, the frame's timestamp, the agent's own box, points per object and the
// non-vehicle objects, so that reading an export gives back the frames it was written from.

#include <filesystem>
#include <string>
#include <vector>

#include "lde/core/dataset.hpp"
#include "lde/core/progress.hpp"

namespace lde::io {

/// OPV2V's vehicle LiDAR (Xu et al., ICRA 2022: 64 channels, 120 m), with the vertical FoV and
/// mount height of the simulator's `source` preset (docs/simulator.md#presets: +2°…−24.9°, 1.9 m).
/// The files do not say.
core::LidarSpec opv2v_default_lidar();

struct Opv2vOptions {
  core::LidarSpec lidar = opv2v_default_lidar();  // for every agent without an `lde` map
  core::BevRange bev_range{};     // ±51.2 m: the paper's 256×256 map at 0.4 m (docs/simulator.md)
  double tick_s = 0.05;           // s per timestamp unit: CARLA's fixed step in OpenCDA's recording
  bool count_points = true;       // count object points in the clouds (off: all zero)
};

/// True if `root` looks like an OPV2V tree (split/scenario/agent/*.yaml or scenario/agent/*.yaml).
bool is_opv2v_root(const std::filesystem::path& root);

class Opv2vDataset final : public core::IndexedDataset {
 public:
  /// Lists the tree (no file is parsed yet). UsageError if `root` is not an OPV2V tree.
  explicit Opv2vDataset(std::filesystem::path root, Opv2vOptions options = {});

  std::size_t size() const override { return frames_.size(); }
  core::Frame frame(std::size_t i) const override;

 private:
  struct FrameRef {
    std::filesystem::path scenario_dir;
    std::string scenario;
    std::string stem;              // file name without extension
    int timestamp = 0;             // the stem as a number
    std::vector<int> agent_ids;    // folders holding this timestamp, learner first
  };
  std::filesystem::path root_;
  Opv2vOptions options_;
  std::vector<FrameRef> frames_;
};

struct Opv2vExportOptions {
  bool overwrite = false;    // replace an existing DST (otherwise an existing DST is an IoError)
  ProgressOptions progress;
};

/// Writes every frame of `dataset` as an OPV2V tree under `dst` (split folders train / validate /
/// test from the dataset's splits). The learner must be a vehicle. Written into DST.partial and
/// renamed to DST when complete. Throws IoError / DataError / UsageError.
void export_opv2v(const core::Dataset& dataset, const std::filesystem::path& dst,
                  const Opv2vExportOptions& options = {});

}  // namespace lde::io
