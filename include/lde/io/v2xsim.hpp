#pragma once
// V2X-Sim 2.0 in its nuScenes-style layout as a core::Dataset.
//
//   ROOT/<version>/{scene,sample,sample_data,ego_pose,calibrated_sensor,sensor,sample_annotation,
//                   instance,category}.json                     (version: v2.0, v2.0-mini, ...)
//   ROOT/sweeps/LIDAR_TOP_id_<k>/<scene>_<frame>.pcd.bin          float32 × 5 per point:
//                                                                 x, y, z, intensity, ring
// One frame per `sample` (scenes in scene.json order, samples along first_sample_token → next).
// Agents are the key-frame LiDAR sample_data of the sample whose sensor channel is
// LIDAR_TOP_id_<k>: agent id k; k = 0 is the roadside unit (V2X-Sim 2.0's agent 0, kept where
// present), the others are vehicles and the smallest is the learner. Poses as nuScenes defines
// them (right-handed, metres; quaternions w, x, y, z): T_world_from_sensor = ego_pose ·
// calibrated_sensor. Objects: the sample's sample_annotation rows (centre `translation`, `size`
// = [w, l, h], yaw from `rotation`), one per instance (id = the instance's row in instance.json),
// classes from category names: vehicle.bicycle / vehicle.motorcycle → cyclist, other vehicle.* →
// vehicle, human.pedestrian.* → pedestrian; movable_object.*, static_object.*, animal are skipped.
// An annotated vehicle whose BEV box holds an agent's sensor is that agent's body (`box_world`);
// the learner's is not an object. Points per agent are counted from the clouds (num_lidar_pts is
// over all agents). Splits: 8:1:1 by scene (the dataset ships no split file).

#include <filesystem>
#include <string>
#include <vector>

#include "lde/core/dataset.hpp"

namespace lde::io {

/// V2X-Sim 2.0's LiDAR as the simulator's `v2xsim` preset describes it (docs/simulator.md#presets:
/// 32 beams, +10°…−30°, 70 m); the mount height is taken from each sensor's calibration.
core::LidarSpec v2xsim_default_lidar();

struct V2xSimOptions {
  std::string version;            // table folder; empty: the first of ROOT's folders with scene.json
  core::LidarSpec lidar = v2xsim_default_lidar();
  core::BevRange bev_range{};     // ±51.2 m: the paper's 256×256 map at 0.4 m (docs/simulator.md)
  int rsu_agent = 0;              // LIDAR_TOP_id_<k> of the roadside unit (V2X-Sim 2.0: 0); -1: none
  double timestamp_unit_s = 1e-6; // seconds per `timestamp` unit (nuScenes: microseconds)
  bool count_points = true;       // count object points in the clouds (off: all zero)
};

/// True if `root` holds a folder with scene.json, sample.json and sample_data.json.
bool is_v2xsim_root(const std::filesystem::path& root);

class V2xSimDataset final : public core::IndexedDataset {
 public:
  /// Loads and cross-checks the tables (UsageError if `root` is not a V2X-Sim root, DataError for
  /// a missing table, a dangling token or a malformed row).
  explicit V2xSimDataset(std::filesystem::path root, V2xSimOptions options = {});

  std::size_t size() const override { return frames_.size(); }
  core::Frame frame(std::size_t i) const override;

 private:
  struct AgentRef {
    int k = 0;
    std::filesystem::path file;
    std::string listed_in, listed_as;  // sample_data.json and "[i].filename", for errors
    Eigen::Isometry3d T_world_from_sensor = Eigen::Isometry3d::Identity();
    double mount_height_m = 0;
  };
  struct ObjectRef {
    int id = 0;
    core::ObjectClass cls = core::ObjectClass::vehicle;
    std::string type;
    core::Box3D box;
  };
  struct FrameRef {
    std::string scene;
    int index = 0;
    double timestamp_s = 0;
    std::vector<AgentRef> agents;  // learner first
    std::vector<ObjectRef> objects;
  };
  std::filesystem::path root_;
  V2xSimOptions options_;
  std::vector<FrameRef> frames_;
};

}  // namespace lde::io
