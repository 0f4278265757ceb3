#pragma once
// DAIR-V2X-C (cooperative-vehicle-infrastructure) as a core::Dataset. Agent 0 (the learner) is the
// vehicle, agent 1 the infrastructure (roadside) LiDAR.
//
//   ROOT/cooperative/data_info.json          pairs: vehicle_pointcloud_path,
//                                            infrastructure_pointcloud_path, cooperative_label_path,
//                                            system_error_offset {delta_x, delta_y}
//   ROOT/vehicle-side/data_info.json         per frame: pointcloud_path, pointcloud_timestamp (µs),
//                                            calib_lidar_to_novatel_path, calib_novatel_to_world_path,
//                                            label_lidar_path, batch_id
//   ROOT/infrastructure-side/data_info.json  per frame: pointcloud_path,
//                                            calib_virtuallidar_to_world_path, label_lidar_path
// Frames are matched by the point-cloud file name, as the devkit does. Poses (right-handed, metres):
// vehicle T_world_from_lidar = novatel_to_world · lidar_to_novatel; infrastructure
// T_world_from_lidar = virtuallidar_to_world with (delta_x, delta_y) added to its translation
// (the cooperative entry's system_error_offset; the calib file's relative_error if the entry has
// none). Labels (all converted to world-frame Box3D):
//   cooperative (default): cooperative/label_world/*.json, `type` and `world_8_points` (world
//     frame; corners in the devkit's order: 0–3 bottom (+l/2,+w/2), (+l/2,−w/2), (−l/2,−w/2),
//     (−l/2,+w/2), 4–7 the same on top); we check that the 8 points form such a box;
//   vehicle / infrastructure: the single-side labels (`type`, `3d_dimensions` {h, w, l},
//     `3d_location` {x, y, z} = box centre, `rotation` = yaw about z, counter-clockwise from the
//     LiDAR's x) in that side's LiDAR frame.
// Classes: Car, Van, Truck, Bus → vehicle; Pedestrian, Barrowlist → pedestrian; Cyclist,
// Motorcyclist, Tricyclist → cyclist; TrafficCone is skipped. Intensity as stored, times
// `intensity_scale`. Splits: the devkit's cooperative split file where given (or found at
// ROOT/cooperative-split-data.json), else 8:1:1 by batch (sequence).

#include <filesystem>
#include <string>
#include <vector>

#include "lde/core/dataset.hpp"

namespace lde::io {

enum class DairLabelSource { cooperative, vehicle, infrastructure };

/// DAIR-V2X's LiDARs as the simulator's `dair` preset describes them (docs/simulator.md#presets;
/// vehicle: 40 beams +15°…−25°, 100 m, mount 1.9 m; roadside: 128 beams 0°…−40°, 120° horizontal
/// FoV, 150 m, mount 6 m). The files do not say.
core::LidarSpec dair_vehicle_lidar();
core::LidarSpec dair_infrastructure_lidar();

struct DairOptions {
  core::LidarSpec vehicle_lidar = dair_vehicle_lidar();
  core::LidarSpec infrastructure_lidar = dair_infrastructure_lidar();
  core::BevRange bev_range{-100.8, 100.8, -40.0, 40.0};  // the paper's 504×200 map at 0.4 m
  DairLabelSource labels = DairLabelSource::cooperative;
  std::filesystem::path split_file;  // devkit's cooperative-split-data.json; empty: look in ROOT
  double intensity_scale = 1.0;      // multiplies the PCD intensity (stored values kept by default)
  bool count_points = true;          // count object points in the clouds (off: all zero)
};

/// True if `root` holds cooperative/, vehicle-side/ and infrastructure-side/ data_info.json.
bool is_dair_root(const std::filesystem::path& root);

class DairDataset final : public core::IndexedDataset {
 public:
  /// Reads and cross-checks the three data_info.json files (UsageError if `root` is not a
  /// DAIR-V2X-C root, DataError for a malformed or inconsistent index).
  explicit DairDataset(std::filesystem::path root, DairOptions options = {});

  std::size_t size() const override { return frames_.size(); }
  core::Frame frame(std::size_t i) const override;

 private:
  struct FrameRef {
    std::string sequence;  // vehicle batch_id
    int index = 0;         // vehicle frame id (point-cloud file stem)
    double timestamp_s = 0;
    std::filesystem::path vehicle_pcd, infra_pcd, coop_label, vehicle_label, infra_label;
    std::filesystem::path lidar_to_novatel, novatel_to_world, virtuallidar_to_world;
    bool has_offset = false;
    double delta_x = 0, delta_y = 0;
    std::string entry;  // "cooperative/data_info.json[k]" for errors
    std::string vehicle_entry, infra_entry;  // the side entries ("vehicle-side/data_info.json[k]")
  };
  std::filesystem::path root_;
  DairOptions options_;
  std::vector<FrameRef> frames_;
};

}  // namespace lde::io
