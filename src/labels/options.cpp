#include "lde/labels/options.hpp"

namespace lde::labels {

void describe(opt::Fields<ShrinkOptions>& f) {
  using O = ShrinkOptions;
  f("eps_max", &O::eps_max, "eps_max of eq. (7), paper §IV-C").gt(0).le(1);
  f("eps_min", &O::eps_min, "eps_min of eq. (7), paper §IV-C").gt(0).le(1);
  f("lambda_per_m", &O::lambda_per_m, "lambda of eq. (7), 1/m, paper §IV-C").ge(0);
  f.check(
      "eps_min", [](const O& o) { return o.eps_min <= o.eps_max; }, "must be <= eps_max");
}

void describe(opt::Fields<FovFilterOptions>& f) {
  using O = FovFilterOptions;
  f("shrink", &O::shrink, "eq. (7) shrink (off: epsilon = 1), paper §IV-C");
  f("range", &O::range, "range rule: centre within the LiDAR range and horizontal FoV");
  f("line_of_sight", &O::line_of_sight, "line-of-sight rule (both blocker kinds)");
  f("los_boxes", &O::los_boxes, "closer accepted boxes block rays");
  f("los_points", &O::los_points, "occupied voxels of the learner's cloud block rays");
  f("non_occlusion", &O::non_occlusion, "non-occlusion rule: BEV overlap with an accepted box");
  f("eps", &O::eps, "eq. (7) parameters");
  f("voxel_size_m", &O::voxel_size_m, "occupancy voxel, m (docs/fov_filter.md)").gt(0);
  f("own_box_margin_m", &O::own_box_margin_m,
    "the target's own points: its unshrunken box grown by this, m")
      .ge(0);
  f("ground_clearance_m", &O::ground_clearance_m,
    "points lower than this above the ground do not occupy, m (ours)")
      .ge(0);
  f("exclude_ground", &O::exclude_ground, "ground points do not occupy (off: diagnostics)");
  f("beam_gap_deg", &O::beam_gap_deg,
    "beam-gap fill: a return occupies its voxel column over +-range*gap/2, degrees; 0 = off "
    "(ours, docs/fov_filter.md)")
      .ge(0)
      .lt(20);
  f("min_overlap_m2", &O::min_overlap_m2,
    "shrunken BEV footprints overlap above this area, m² (ours)")
      .ge(0);
}

void describe(opt::Fields<StatNormOptions>& f) {
  using O = StatNormOptions;
  f("delta_l_m", &O::delta_l_m, "target − source mean length, m (SN)");
  f("delta_w_m", &O::delta_w_m, "target − source mean width, m (SN)");
  f("delta_h_m", &O::delta_h_m, "target − source mean height, m (SN)");
  f("keep_bottom", &O::keep_bottom, "scale about the bottom centre (SN norm.py); off: the centre");
}

void describe(opt::Fields<GroundOptions>& f) {
  using O = GroundOptions;
  f("iterations", &O::iterations, "N_iter of the ground-plane fitting (GPF)").ge(1);
  f("lowest_points", &O::lowest_points, "N_LPR: lowest points averaged for the seed height").ge(1);
  f("seed_band_m", &O::seed_band_m, "Th_seeds: seeds within this of that height, m (ours)").gt(0);
  f("distance_m", &O::distance_m, "ground if within this of the plane, m (CPD, DOtA)").gt(0);
  f("min_normal_z", &O::min_normal_z, "a fit whose normal is tilted more is not ground (ours)")
      .ge(0)
      .le(1);
}

void describe(opt::Fields<ClusterOptions>& f) {
  using O = ClusterOptions;
  f("radius_m", &O::radius_m, "DBSCAN eps, m (CPD cluster_dis)").gt(0);
  f("core_min_points", &O::core_min_points, "DBSCAN min_samples (CPD)").ge(1);
  f("min_cluster_points", &O::min_cluster_points, "smaller clusters are dropped (CPD)").ge(3);
  f("max_height_m", &O::max_height_m, "taller clusters are dropped, m (CPD)").gt(0);
}

void describe(opt::Fields<BoxFitOptions>& f) {
  using O = BoxFitOptions;
  f("low_offset_m", &O::low_offset_m, "points this close to the lowest are left out, m (CPD)")
      .ge(0);
  f("min_volume_m3", &O::min_volume_m3, "CPD min_box_volume, m³").ge(0);
  f("max_volume_m3", &O::max_volume_m3, "CPD max_box_volume, m³");
  f("min_height_m", &O::min_height_m, "CPD min_box_height, m").ge(0);
  f("max_length_m", &O::max_length_m, "CPD max_box_len, m").gt(0);
  f("refined_min_height_m", &O::refined_min_height_m,
    "a vehicle box is at least this tall, m (CPD c_proto_refine.py)")
      .ge(0);
  f.check(
      "max_volume_m3", [](const O& o) { return o.max_volume_m3 > o.min_volume_m3; },
      "must be > min_volume_m3");
}

void describe(opt::Fields<SizeRange>& f) {
  f.as_list();
  f("lo", &SizeRange::lo, "lower end (exclusive), m").ge(0);
  f("hi", &SizeRange::hi, "upper end (inclusive), m");
  f.check(
      "hi", [](const SizeRange& r) { return r.hi > r.lo; }, "must be > lo");
}

void describe(opt::Fields<ClassSize>& f) {
  f("l", &ClassSize::l, "length range (lo, hi], m");
  f("w", &ClassSize::w, "width range (lo, hi], m");
  f("h", &ClassSize::h, "height range (lo, hi], m");
}

void describe(opt::Fields<CpdSizeRules>& f) {
  using O = CpdSizeRules;
  f("max_top_m", &O::max_top_m, "top above the ground beyond this: dis_large, m (CPD)").gt(0);
  f("max_width_m", &O::max_width_m, "CPD max_width, m").gt(0);
  f("max_length_m", &O::max_length_m, "CPD max_len, m").gt(0);
  f("dis_small", &O::dis_small, "CPD cls_L/W/H of dis_small");
  f("pedestrian", &O::pedestrian, "CPD cls_L/W/H of pedestrian");
  f("cyclist", &O::cyclist, "CPD cls_L/W/H of cyclist");
  f("vehicle", &O::vehicle, "CPD cls_L/W/H of vehicle");
  f("dis_large", &O::dis_large, "CPD cls_L/W/H of dis_large");
}

void describe(opt::Fields<CssOptions>& f) {
  using O = CssOptions;
  f("max_distance_m", &O::max_distance_m, "CPD CSSConfig MaxDis, m").gt(0);
  f("occupancy_parts", &O::occupancy_parts, "CPD CSSConfig MLOParts").ge(1).le(100).min_size(1);
  f("occupancy_min_points", &O::occupancy_min_points, "a cell counts from this many points (CPD)")
      .ge(1);
  f("template_lwh_m", &O::template_lwh_m, "CPD PredifinedSize Vehicle l, w, h, m").gt(0);
  f("max_kl", &O::max_kl, "CPD KL_entropy_score max_dif").gt(0);
  f("weights", &O::weights, "distance, occupancy, size weights (CPD CSS_weight)").ge(0);
}

void describe(opt::Fields<CpdOptions>& f) {
  using O = CpdOptions;
  f("ground", &O::ground, "ground plane");
  f("cluster", &O::cluster, "DBSCAN clustering");
  f("fit", &O::fit, "BEV box fitting");
  f("sizes", &O::sizes, "CPD's size classes");
  f("css", &O::css, "CSS score");
  f("prototype_css", &O::prototype_css, "CPD BasicProtoScoreThresh Vehicle").ge(0).le(1);
  f("max_prototypes", &O::max_prototypes, "CPD HighQualityProtoNum Vehicle").ge(0);
  f("discard_css", &O::discard_css, "CPD DiscardThreshMin Vehicle: boxes at or below dropped")
      .ge(0)
      .le(1);
  f("full_weight_css", &O::full_weight_css, "CPD DiscardThreshMax Vehicle: weight 1 from here")
      .ge(0)
      .le(1);
  f("max_range_m", &O::max_range_m, "BEV range of a label, m (CPD)").gt(0);
  f("refine", &O::refine, "prototype refinement (off: initial boxes)");
  f("orient_to_prototype", &O::orient_to_prototype,
    "turn end-face boxes by π/2 before taking the prototype's size (ours)");
}

void describe(opt::Fields<DotaOptions>& f) {
  using O = DotaOptions;
  f("ground", &O::ground, "ground removal per scan (MBE.py)");
  f("remove_ground", &O::remove_ground, "remove the ground from each scan");
  f("detection_score_threshold", &O::detection_score_threshold,
    "preliminary detections kept from here (DOtA)")
      .ge(0)
      .le(1);
  f("overlap_iou", &O::overlap_iou, "BEV IoU above which a detection is a broadcast box (DOtA)")
      .ge(0)
      .le(1);
  f("max_outer", &O::max_outer, "MBE.py classify_state c1").gt(0);
  f("min_inner", &O::min_inner, "MBE.py classify_state c2").ge(0).lt(1);
  f("weighting", &O::weighting, "agent weighting of the MBE ratios (MBE.py)");
  f("mbe_filter", &O::mbe_filter, "MBE filter (off: every detection kept, ablation)");
}

}  // namespace lde::labels
