#include "lde/nn/config.hpp"

#include <fmt/format.h>
#include <unistd.h>
#include <yaml-cpp/yaml.h>

#include <cmath>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include "lde/core/error.hpp"
#include "lde/io/options_yaml.hpp"
#include "lde/nn/options.hpp"

namespace lde::nn {

int BackboneOptions::out_channels() const {
  int c = 0;
  for (int f : num_upsample_filters) c += f;
  return c;
}

int BackboneOptions::size_multiple() const {
  int m = 1;
  for (int s : layer_strides) m *= s;
  return m;
}

int BackboneOptions::output_stride() const {
  // Every deblock brings its block back to the same grid; the first one defines it.
  return layer_strides.empty() || upsample_strides.empty() ? 1
                                                           : layer_strides[0] / upsample_strides[0];
}

bool DetectorConfig::same_architecture(const DetectorConfig& o) const {
  const auto& p = pillar;
  const auto& q = o.pillar;
  return p.voxel_size_m == q.voxel_size_m && p.z_min_m == q.z_min_m && p.z_max_m == q.z_max_m &&
         p.max_points_per_pillar == q.max_points_per_pillar &&
         pfn.out_channels == o.pfn.out_channels && backbone.layer_nums == o.backbone.layer_nums &&
         backbone.layer_strides == o.backbone.layer_strides &&
         backbone.num_filters == o.backbone.num_filters &&
         backbone.upsample_strides == o.backbone.upsample_strides &&
         backbone.num_upsample_filters == o.backbone.num_upsample_filters &&
         anchor.length_m == o.anchor.length_m && anchor.width_m == o.anchor.width_m &&
         anchor.height_m == o.anchor.height_m && anchor.z_center_m == o.anchor.z_center_m &&
         anchor.rotations_rad == o.anchor.rotations_rad;
}

namespace {

void require(bool ok, const std::string& source, const std::string& key, const std::string& why) {
  if (!ok) throw ConfigError(source, key, why);
}

bool finite(double v) { return std::isfinite(v); }

}  // namespace

void validate(const DetectorConfig& c, const std::string& src) {
  require(!c.name.empty(), src, "name", "must not be empty");
  const auto& p = c.pillar;
  require(finite(p.voxel_size_m) && p.voxel_size_m > 0, src, "pillar.voxel_size_m", "must be > 0");
  require(finite(p.z_min_m) && finite(p.z_max_m) && p.z_max_m > p.z_min_m, src, "pillar.z_max_m",
          "must be > pillar.z_min_m");
  require(p.max_points_per_pillar >= 1 && p.max_points_per_pillar <= 1024, src,
          "pillar.max_points_per_pillar", "must be in [1, 1024]");
  require(p.max_pillars >= 1, src, "pillar.max_pillars", "must be >= 1");
  require(p.threads >= 0, src, "pillar.threads", "must be >= 0 (0 = hardware threads)");
  require(c.pfn.out_channels >= 1, src, "pfn.out_channels", "must be >= 1");
  const auto& b = c.backbone;
  const std::size_t n = b.layer_nums.size();
  require(n >= 1, src, "backbone.layer_nums", "needs at least one block");
  require(b.layer_strides.size() == n, src, "backbone.layer_strides", "needs one per block");
  require(b.num_filters.size() == n, src, "backbone.num_filters", "needs one per block");
  require(b.upsample_strides.size() == n, src, "backbone.upsample_strides", "needs one per block");
  require(b.num_upsample_filters.size() == n, src, "backbone.num_upsample_filters",
          "needs one per block");
  int cumulative = 1;
  for (std::size_t i = 0; i < n; ++i) {
    const std::string idx =
        fmt::format("[{}]", i);  // not "[" + to_string: GCC 12 -Wstringop-overflow false positive
    require(b.layer_nums[i] >= 0, src, "backbone.layer_nums" + idx, "must be >= 0");
    require(b.layer_strides[i] >= 1, src, "backbone.layer_strides" + idx, "must be >= 1");
    require(b.num_filters[i] >= 1, src, "backbone.num_filters" + idx, "must be >= 1");
    require(b.upsample_strides[i] >= 1, src, "backbone.upsample_strides" + idx, "must be >= 1");
    require(b.num_upsample_filters[i] >= 1, src, "backbone.num_upsample_filters" + idx,
            "must be >= 1");
    cumulative *= b.layer_strides[i];
    // Every deblock must land on the grid of the first one.
    require(cumulative % b.upsample_strides[i] == 0 &&
                cumulative / b.upsample_strides[i] == b.layer_strides[0] / b.upsample_strides[0] &&
                b.layer_strides[0] % b.upsample_strides[0] == 0,
            src, "backbone.upsample_strides" + idx,
            "every block must be upsampled back to the grid of the first block");
  }
  const auto& a = c.anchor;
  require(finite(a.length_m) && a.length_m > 0, src, "anchor.length_m", "must be > 0");
  require(finite(a.width_m) && a.width_m > 0, src, "anchor.width_m", "must be > 0");
  require(finite(a.height_m) && a.height_m > 0, src, "anchor.height_m", "must be > 0");
  require(finite(a.z_center_m), src, "anchor.z_center_m", "must be finite");
  require(!a.rotations_rad.empty(), src, "anchor.rotations_rad", "needs at least one rotation");
  for (double r : a.rotations_rad)
    require(finite(r), src, "anchor.rotations_rad", "must be finite");
  const auto& t = c.target;
  require(t.pos_iou > 0 && t.pos_iou <= 1, src, "target.pos_iou", "must be in (0, 1]");
  require(t.neg_iou >= 0 && t.neg_iou <= t.pos_iou, src, "target.neg_iou",
          "must be in [0, target.pos_iou]");
  const auto& l = c.loss;
  require(l.focal_alpha >= 0 && l.focal_alpha <= 1, src, "loss.focal_alpha", "must be in [0, 1]");
  require(l.focal_gamma >= 0 && finite(l.focal_gamma), src, "loss.focal_gamma", "must be >= 0");
  require(l.smooth_l1_beta > 0 && finite(l.smooth_l1_beta), src, "loss.smooth_l1_beta",
          "must be > 0");
  // A weight of 1e18 is no typo the trainer can survive: float32 gradients overflow at step 1.
  const auto weight_ok = [](double w) { return w >= 0 && w <= 1e6 && finite(w); };
  require(weight_ok(l.cls_weight), src, "loss.cls_weight", "must be in [0, 1e6]");
  require(weight_ok(l.box_weight), src, "loss.box_weight", "must be in [0, 1e6]");
  require(weight_ok(l.dir_weight), src, "loss.dir_weight", "must be in [0, 1e6]");
  require(finite(l.dir_offset_rad), src, "loss.dir_offset_rad", "must be finite");
  const auto& q = c.post;
  require(q.score_threshold >= 0 && q.score_threshold < 1, src, "post.score_threshold",
          "must be in [0, 1)");
  require(q.nms_iou > 0 && q.nms_iou <= 1, src, "post.nms_iou", "must be in (0, 1]");
  require(q.pre_nms_top_k >= 1, src, "post.pre_nms_top_k", "must be >= 1");
  require(q.max_detections >= 1, src, "post.max_detections", "must be >= 1");
  const auto& tr = c.train;
  require(tr.lr > 0 && finite(tr.lr), src, "train.lr", "must be > 0");
  require(tr.weight_decay >= 0 && finite(tr.weight_decay), src, "train.weight_decay",
          "must be >= 0");
  require(tr.grad_clip_norm >= 0 && finite(tr.grad_clip_norm), src, "train.grad_clip_norm",
          "must be >= 0 (0 = off)");
  require(tr.batch_size >= 1 && tr.batch_size <= 256, src, "train.batch_size",
          "must be in [1, 256]");
  require(tr.checkpoint_every_steps >= 1, src, "train.checkpoint_every_steps", "must be >= 1");
  const auto& au = tr.augment;
  require(au.rotation_rad >= 0 && au.rotation_rad <= 3.2, src, "train.augment.rotation_rad",
          "must be in [0, π]");
  require(au.scale_min > 0 && au.scale_min <= au.scale_max && au.scale_max < 10, src,
          "train.augment.scale_min", "needs 0 < scale_min <= scale_max < 10");
}

// The profile's fields, in the order to_yaml writes them. The bounds are those validate() checks
// field by field (it still runs after reading, for the checks across fields).
void describe(opt::Fields<PillarOptions>& f) {
  using O = PillarOptions;
  f("voxel_size_m", &O::voxel_size_m, "pillar edge in x and y, m").gt(0);
  f("z_min_m", &O::z_min_m, "lowest point of a pillar, m, sensor frame");
  f("z_max_m", &O::z_max_m, "points at or above this are dropped, m, sensor frame");
  f("max_points_per_pillar", &O::max_points_per_pillar, "OpenPCDet MAX_POINTS_PER_VOXEL")
      .ge(1)
      .le(1024);
  f("max_pillars", &O::max_pillars, "pillars per frame (OpenCOOD max_voxel_train)").ge(1);
  f("threads", &O::threads, "pillarization threads; 0 = hardware threads").ge(0);
}

void describe(opt::Fields<PfnOptions>& f) {
  f("out_channels", &PfnOptions::out_channels, "C0, pillar feature channels").ge(1);
}

void describe(opt::Fields<BackboneOptions>& f) {
  using O = BackboneOptions;
  f("layer_nums", &O::layer_nums, "extra 3x3 convs per block").ge(0).min_size(1);
  f("layer_strides", &O::layer_strides, "stride of each block's first conv").ge(1);
  f("num_filters", &O::num_filters, "channels per block").ge(1);
  f("upsample_strides", &O::upsample_strides, "transposed-conv stride per block").ge(1);
  f("num_upsample_filters", &O::num_upsample_filters, "channels per deblock").ge(1);
}

void describe(opt::Fields<AnchorOptions>& f) {
  using O = AnchorOptions;
  f("length_m", &O::length_m, "vehicle anchor length, m (OpenPCDet Car)").gt(0);
  f("width_m", &O::width_m, "vehicle anchor width, m").gt(0);
  f("height_m", &O::height_m, "vehicle anchor height, m").gt(0);
  f("z_center_m", &O::z_center_m, "anchor centre height, m, sensor frame");
  f("rotations_rad", &O::rotations_rad, "anchor yaws, rad").min_size(1);
}

void describe(opt::Fields<TargetOptions>& f) {
  using O = TargetOptions;
  f("pos_iou", &O::pos_iou, "IoU at or above: positive").gt(0).le(1);
  f("neg_iou", &O::neg_iou, "IoU below with every box: negative").ge(0).le(1);
  f("force_best_anchor", &O::force_best_anchor, "each box's best anchor is positive");
}

void describe(opt::Fields<LossOptions>& f) {
  using O = LossOptions;
  f("focal_alpha", &O::focal_alpha, "sigmoid focal loss alpha").ge(0).le(1);
  f("focal_gamma", &O::focal_gamma, "sigmoid focal loss gamma").ge(0);
  f("smooth_l1_beta", &O::smooth_l1_beta, "smooth-L1 beta of the box residuals").gt(0);
  f("cls_weight", &O::cls_weight, "classification loss weight").ge(0).le(1e6);
  f("box_weight", &O::box_weight, "box regression loss weight").ge(0).le(1e6);
  f("dir_weight", &O::dir_weight, "direction classifier loss weight").ge(0).le(1e6);
  f("dir_offset_rad", &O::dir_offset_rad, "OpenPCDet DIR_OFFSET, rad");
}

void describe(opt::Fields<PostOptions>& f) {
  using O = PostOptions;
  f("score_threshold", &O::score_threshold, "boxes kept from this sigmoid score").ge(0).lt(1);
  f("nms_iou", &O::nms_iou, "rotated BEV NMS IoU").gt(0).le(1);
  f("pre_nms_top_k", &O::pre_nms_top_k, "best-scored boxes entering NMS per frame").ge(1);
  f("max_detections", &O::max_detections, "boxes kept per frame after NMS").ge(1);
}

void describe(opt::Fields<AugmentOptions>& f) {
  using O = AugmentOptions;
  f("enabled", &O::enabled, "data augmentation in pretraining");
  f("flip_y", &O::flip_y, "global flip across the x axis, p = 0.5");
  f("rotation_rad", &O::rotation_rad, "global rotation ~ U(-r, r), rad").ge(0).le(3.2);
  f("scale_min", &O::scale_min, "global scaling ~ U(min, max)").gt(0);
  f("scale_max", &O::scale_max, "global scaling ~ U(min, max)").lt(10);
}

void describe(opt::Fields<TrainOptions>& f) {
  using O = TrainOptions;
  f("lr", &O::lr, "Adam learning rate").gt(0);
  f("weight_decay", &O::weight_decay, "Adam weight decay").ge(0);
  f("grad_clip_norm", &O::grad_clip_norm, "gradient norm clip; 0 = off").ge(0);
  f("batch_size", &O::batch_size, "frames per step").ge(1).le(256);
  f("seed", &O::seed, "seeds torch, the shuffle and the augmentation");
  f("checkpoint_every_steps", &O::checkpoint_every_steps, "checkpoint period, steps").ge(1);
  f("augment", &O::augment, "data augmentation");
}

void describe(opt::Fields<DetectorConfig>& f) {
  using O = DetectorConfig;
  f("name", &O::name, "profile name");
  f("pillar", &O::pillar, "pillarization");
  f("pfn", &O::pfn, "pillar feature net");
  f("backbone", &O::backbone, "2-D backbone");
  f("anchor", &O::anchor, "anchors");
  f("target", &O::target, "anchor-box matching");
  f("loss", &O::loss, "losses");
  f("post", &O::post, "decoding and post-processing");
  f("train", &O::train, "optimiser and loop");
}

DetectorConfig config_from_yaml(const std::string& text, const std::string& source) {
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    throw ConfigError(source, "<root>", std::string("not valid YAML: ") + e.what());
  }
  DetectorConfig c;
  opt::from_yaml(root, c, source);
  validate(c, source);
  return c;
}

DetectorConfig load_config(const std::filesystem::path& path) {
  std::ifstream in(path);
  if (!in) throw IoError(path.string(), "cannot open the profile");
  std::stringstream ss;
  ss << in.rdbuf();
  return config_from_yaml(ss.str(), path.string());
}

std::filesystem::path profiles_dir() {
  namespace fs = std::filesystem;
  if (const char* env = std::getenv("LDE_CONFIG_DIR"); env && *env)
    return fs::path(env) / "profiles";
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  // Installed (cmake --install: PREFIX/bin/lde, PREFIX/share/lde/configs), then a checkout or
  // build folder below the executable, then the source tree this binary was built from (a build
  // folder elsewhere, run from anywhere), then the working directory's.
  if (!ec) {
    const fs::path installed =
        exe.parent_path().parent_path() / "share" / "lde" / "configs" / "profiles";
    if (fs::is_directory(installed, ec)) return installed;
  }
  std::vector<fs::path> starts;
  if (!ec) starts.push_back(exe.parent_path());
#ifdef LDE_SOURCE_CONFIG_DIR
  starts.push_back(fs::path(LDE_SOURCE_CONFIG_DIR).parent_path());
#endif
  starts.push_back(fs::current_path(ec));
  for (fs::path dir : starts) {
    for (int up = 0; up < 6 && !dir.empty(); ++up) {
      const fs::path cand = dir / "configs" / "profiles";
      if (fs::is_directory(cand, ec)) return cand;
      if (dir == dir.parent_path()) break;
      dir = dir.parent_path();
    }
  }
  return fs::path("configs") / "profiles";
}

DetectorConfig load_profile(const std::string& name_or_path) {
  namespace fs = std::filesystem;
  if (name_or_path.empty()) throw UsageError("empty profile name");
  const bool looks_like_path =
      name_or_path.find('/') != std::string::npos || fs::path(name_or_path).extension() == ".yaml";
  if (looks_like_path) return load_config(name_or_path);
  const fs::path file = profiles_dir() / (name_or_path + ".yaml");
  if (!fs::exists(file)) {
    throw UsageError("unknown profile '" + name_or_path + "' (no " + file.string() +
                     "; profiles: tiny, quick, paper, or a path to a .yaml file)");
  }
  return load_config(file);
}

std::string to_yaml(const DetectorConfig& c) { return opt::to_yaml(c); }

}  // namespace lde::nn
