#pragma once
// Commonsense-prototype pseudo labels (CPD; Wu et al., "Commonsense Prototype for Outdoor
// Unsupervised 3D Object Detection", CVPR 2024; code github.com/hailanyi/CPD), simplified to single
// frames as docs/methods.md says (no tracking, no multi-frame merge):
//
//   1. ground removal: one plane fitted to the cloud (Zermas et al., "Fast Segmentation of 3D
//      Point Clouds", ICRA 2017: seeds from the lowest points, least-squares refits); points
//      within `distance_m` of it are ground (CPD removes a 0.2 m band near the sensor);
//   2. clustering: DBSCAN in 3-D (CPD: radius 0.5 m, 10 neighbours for a core point), clusters of
//      at least 5 points;
//   3. box fitting: BEV rectangle over the convex-hull edge directions, chosen by normalised area
//      plus normalised mean distance of the points to the nearest edge (CPD's
//      `minimum_bounding_rectangle_distance`), bottom on the ground plane, top at the highest
//      point; CPD's size sanity limits and its size-range classification keep vehicles only;
//   4. CSS score = mean of distance score 1 − min(d, 80)/80, multi-level occupancy (fraction of a
//      9×9, 7×7, 5×5 BEV grid over the box holding ≥ 2 points) and size similarity
//      (max(0, 0.05 − KL(lwh/Σ ‖ template/Σ))/0.05);
//   5. prototypes: the (up to 10) boxes of highest CSS above 0.8, over the frames the caller gives;
//   6. refinement: a box below 0.8 takes l, w of the prototype nearest in height (CPD
//      `refine_box_size`; the template size when there is none) — turned a quarter when its fitted
//      length matches the prototype's width (ours, in place of CPD's track headings) — then is
//      shifted so its edges meet the points on the side they are on (CPD's density-guided drift),
//      and is scored again;
//   7. loss weight: CSS clipped to [0.5, 0.7] mapped to [0, 1]; boxes with CSS ≤ 0.5 or beyond
//      75 m are dropped (CPD `sample_prototype_cpu`).
// All boxes and points in the sensor frame (docs/architecture.md#conventions). Deterministic.

#include <Eigen/Core>
#include <array>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <span>
#include <vector>

#include "lde/core/box.hpp"
#include "lde/core/frame.hpp"

namespace lde::labels {

// ----------------------------------------------------------------------------------------------
// 1. Ground plane
// ----------------------------------------------------------------------------------------------

struct GroundOptions {
  int iterations = 3;      // N_iter of Zermas et al.'s ground-plane fitting (GPF), as in its
                           // common implementation (Run_based_segmentation groundplanfit.cpp)
  int lowest_points = 20;  // N_LPR: lowest points averaged for the seed height, ibid.
  /// Th_seeds: seeds within this of that height, m. Ours: GPF's implementation uses 1.2 m, which
  /// on a 1.7–1.9 m mount would seed the plane with car bodies too.
  double seed_band_m = 0.4;
  double distance_m = 0.2;    // ground if within this of the plane, m: CPD's ground_min_threshold
                              // 0.2 m band and DOtA's RANSAC threshold (MBE.py) 0.2 m
  double min_normal_z = 0.9;  // a fit whose normal is tilted more is not ground (ours)
};

/// n·p + d = 0 with ‖n‖ = 1 and n_z > 0 (sensor frame, m).
struct GroundPlane {
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();
  double d = 0;
  bool valid = false;  // false: no plane was found (too few points, or too steep)
  std::size_t inliers = 0;

  /// Signed height of `p` above the plane, m.
  double height(const Eigen::Vector3d& p) const { return normal.dot(p) + d; }
  /// z of the plane at (x, y), m.
  double z_at(double x, double y) const {
    return -(normal.x() * x + normal.y() * y + d) / normal.z();
  }
};

/// Fits the ground plane of a cloud (N×4 float32). Non-finite points are ignored.
[[nodiscard]] GroundPlane fit_ground_plane(std::span<const float> xyzi,
                                           const GroundOptions& options = {});

// ----------------------------------------------------------------------------------------------
// 2. Clustering
// ----------------------------------------------------------------------------------------------

struct ClusterOptions {
  double radius_m = 0.5;       // DBSCAN ε: CPD cluster_dis (waymo_unsupervised_cproto.yaml)
  int core_min_points = 10;    // DBSCAN min_samples (point itself included): CPD outline_utils.py
  int min_cluster_points = 5;  // clusters smaller are dropped: CPD cluster_min_points
  double max_height_m = 4.0;   // a cluster reaching higher above the ground is dropped: CPD
                               // discard_max_height
};

struct Clusters {
  /// Point indices (into the input) of every kept cluster, each ascending; clusters ordered by
  /// their smallest index.
  std::vector<std::vector<std::uint32_t>> members;
  std::size_t noise = 0;          // points in no cluster
  std::size_t dropped_small = 0;  // clusters below min_cluster_points
  std::size_t dropped_tall = 0;   // clusters above max_height_m
};

/// DBSCAN over `points` (any frame, m). `ground` (optional) gives the height for max_height_m;
/// without it heights are not checked.
[[nodiscard]] Clusters cluster_points(std::span<const Eigen::Vector3f> points,
                                      const ClusterOptions& options,
                                      const GroundPlane* ground = nullptr);

// ----------------------------------------------------------------------------------------------
// 3. Box fitting
// ----------------------------------------------------------------------------------------------

struct BoxFitOptions {
  double low_offset_m = 0.2;     // points lower than the cluster's lowest + this are left out of
                                 // the BEV fit (wheels, ground residue): CPD box_fit offset
  double min_volume_m3 = 0.1;    // CPD min_box_volume (cproto yaml)
  double max_volume_m3 = 200.0;  // CPD max_box_volume
  double min_height_m = 0.3;     // CPD min_box_height
  double max_length_m = 10.0;    // CPD max_box_len
  double refined_min_height_m = 1.3;  // a vehicle box is at least this tall: CPD c_proto_refine.py
};

/// The BEV rectangle of a cluster by CPD's criterion (see the header comment): centre, l ≥ w, yaw
/// in
/// [-π/2, π/2) (heading is ambiguous by π). z/h span the points (bottom = lowest point). Empty when
/// fewer than 3 points remain above the low offset or they are collinear.
[[nodiscard]] std::optional<core::Box3D> fit_box_bev(std::span<const Eigen::Vector3f> points,
                                                     const BoxFitOptions& options = {});

/// CPD's size classes; v1 keeps vehicles (docs/architecture.md#conventions).
enum class CpdClass : std::uint8_t { dis_small, vehicle, pedestrian, cyclist, dis_large };

/// A half-open range (lo, hi], m.
struct SizeRange {
  double lo = 0, hi = 0;
  bool contains(double v) const { return v > lo && v <= hi; }
};
struct ClassSize {
  SizeRange l, w, h;
  bool contains(double ll, double ww, double hh) const {
    return l.contains(ll) && w.contains(ww) && h.contains(hh);
  }
};
/// CPD's size rules (waymo_unsupervised_cproto.yaml GeneratorConfig cls_L/cls_W/cls_H, max_top_z,
/// max_width, max_len), tested in CPD's order (get_box_cls): too large → dis_large; dis_small;
/// pedestrian; cyclist; vehicle; dis_large by height; anything else dis_small.
struct CpdSizeRules {
  double max_top_m = 3.0;      // top above the ground beyond this: dis_large (max_top_z)
  double max_width_m = 3.0;    // max_width
  double max_length_m = 12.0;  // max_len
  ClassSize dis_small{{0, 12}, {0, 12}, {0, 0.8}};
  ClassSize pedestrian{{0.2, 1.0}, {0.2, 1.0}, {0.8, 2.3}};
  ClassSize cyclist{{1.3, 2.5}, {0.5, 1.0}, {1.4, 2.0}};
  ClassSize vehicle{{0.5, 8.0}, {0.5, 3.0}, {1.0, 3.0}};
  ClassSize dis_large{{0, 12}, {0, 12}, {3.0, 12}};
};

/// The class of a box of size l ≥ w, h whose top is `top_above_ground_m` above the ground.
CpdClass classify_size(double l, double w, double h, double top_above_ground_m,
                       const CpdSizeRules& rules = {});

// ----------------------------------------------------------------------------------------------
// 4. CSS score
// ----------------------------------------------------------------------------------------------

struct CssOptions {
  double max_distance_m = 80.0;                  // CPD CSSConfig MaxDis
  std::vector<int> occupancy_parts = {9, 7, 5};  // CPD CSSConfig MLOParts
  int occupancy_min_points = 2;  // a cell counts with > 1 point: CPD compute_confidence
  std::array<double, 3> template_lwh_m = {5.065, 1.86, 1.49};  // CPD PredifinedSize Vehicle
  double max_kl = 0.05;                                        // CPD KL_entropy_score max_dif
  std::array<double, 3> weights = {1.0, 1.0, 1.0};  // distance, occupancy, size: CPD CSS_weight
};

struct CssScore {
  double distance = 0;   // 1 − min(d, max)/max, d = BEV distance from the sensor (ours: BEV)
  double occupancy = 0;  // multi-level occupancy in [0, 1]
  double size = 0;       // size similarity in [0, 1]
  double total = 0;      // weighted mean
};

/// Fraction of the parts×parts BEV cells of `box` holding ≥ min_points of `points`, averaged over
/// `parts`.
double multi_level_occupancy(const core::Box3D& box, std::span<const Eigen::Vector3f> points,
                             std::span<const int> parts, int min_points = 2);
/// max(0, max_kl − KL(p ‖ q))/max_kl with p, q the normalised (l, w, h) of the box and template.
double size_similarity(const core::Box3D& box, const std::array<double, 3>& template_lwh,
                       double max_kl = 0.05);
/// The CSS of `box` given its cluster `points` (sensor frame).
CssScore css_score(const core::Box3D& box, std::span<const Eigen::Vector3f> points,
                   const CssOptions& options = {});

// ----------------------------------------------------------------------------------------------
// 5.–7. Prototypes, refinement, the labels
// ----------------------------------------------------------------------------------------------

struct CpdOptions {
  GroundOptions ground;
  ClusterOptions cluster;
  BoxFitOptions fit;
  CpdSizeRules sizes;
  CssOptions css;
  double prototype_css = 0.8;    // CPD BasicProtoScoreThresh Vehicle
  int max_prototypes = 10;       // CPD HighQualityProtoNum Vehicle
  double discard_css = 0.5;      // CPD DiscardThreshMin Vehicle: boxes at or below are dropped
  double full_weight_css = 0.7;  // CPD DiscardThreshMax Vehicle: weight 1 from here
  double max_range_m = 75.0;     // CPD sample_prototype_cpu: BEV range of a label
  bool refine = true;            // steps 5–6 (off: initial boxes, for ablation/diagnostics)
  /// Ours: a box whose fitted length is nearer the prototype's width than its length (a cluster of
  /// one end face) is turned by π/2 before taking the prototype's size. CPD takes headings from
  /// tracks, which single frames do not have.
  bool orient_to_prototype = true;
};

/// Throws ConfigError naming the field of a bad value.
void validate(const CpdOptions& options);

/// One fitted vehicle box of a frame before refinement, with its cluster's points.
struct CpdCandidate {
  core::Box3D box;
  CssScore css;
  std::vector<Eigen::Vector3f> points;  // the cluster (sensor frame)
};

struct CpdCandidates {
  std::vector<CpdCandidate> candidates;
  GroundPlane ground;
  std::size_t points_in = 0;
  std::size_t points_non_finite = 0;
  std::size_t points_ground = 0;
  std::size_t clusters = 0;        // clusters kept by clustering
  std::size_t rejected_fit = 0;    // no box, or outside the volume/height/length limits
  std::size_t rejected_class = 0;  // not a vehicle by CPD's size ranges
};

/// Steps 1–4 on one cloud (N×4 float32, sensor frame).
[[nodiscard]] CpdCandidates cpd_candidates(const core::PointCloud& cloud,
                                           const CpdOptions& options = {});

/// Prototype sizes (l, w, h, m) with the CSS they came from, highest CSS first.
struct CpdPrototypes {
  std::vector<std::array<double, 3>> lwh;
  std::vector<double> css;
};

/// Step 5 over any set of candidates (one frame, or a whole split).
[[nodiscard]] CpdPrototypes cpd_prototypes(std::span<const CpdCandidate> candidates,
                                           const CpdOptions& options = {});

struct CpdLabel {
  core::Box3D box;
  double css = 0;          // CSS of the final box
  double weight = 0;       // per-box loss weight in (0, 1]
  bool prototype = false;  // kept its own size (CSS above prototype_css)
};

/// Steps 6–7 for one frame's candidates. Labels in candidate order.
[[nodiscard]] std::vector<CpdLabel> cpd_refine(const CpdCandidates& frame,
                                               const CpdPrototypes& prototypes,
                                               const CpdOptions& options = {});

/// Everything on one frame, prototypes from that frame alone.
[[nodiscard]] std::vector<CpdLabel> cpd_pseudo_labels(const core::PointCloud& cloud,
                                                      const CpdOptions& options = {});
/// Everything on one frame with prototypes built beforehand (e.g. over the adaptation split).
[[nodiscard]] std::vector<CpdLabel> cpd_pseudo_labels(const core::PointCloud& cloud,
                                                      const CpdPrototypes& prototypes,
                                                      const CpdOptions& options = {});

}  // namespace lde::labels
