#include "lde/nn/config.hpp"

#include <fmt/format.h>
#include <yaml-cpp/yaml.h>

#include <cmath>
#include <cstdlib>
#include <fstream>
#include <set>
#include <sstream>
#include <unistd.h>

#include "lde/core/error.hpp"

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
    const std::string idx = fmt::format("[{}]", i);  // not "[" + to_string: GCC 12 -Wstringop-overflow false positive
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
  for (double r : a.rotations_rad) require(finite(r), src, "anchor.rotations_rad", "must be finite");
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

namespace {

// Reads a YAML map into struct fields, rejecting unknown keys and values of the wrong type.
class MapReader {
 public:
  MapReader(const YAML::Node& node, std::string prefix, const std::string& source)
      : node_(node), prefix_(std::move(prefix)), source_(source) {
    if (node_ && !node_.IsMap()) throw ConfigError(source_, prefix_.empty() ? "<root>" : prefix_, "must be a map");
  }
  ~MapReader() noexcept(false) {
    if (std::uncaught_exceptions() > 0 || !node_) return;
    for (const auto& kv : node_) {
      // A complex key (`? {a: 1}: 2`) has no string form (as<> threw YAML::BadConversion; found by
      // fuzz_profile).
      if (!kv.first.IsScalar()) throw ConfigError(source_, full("?"), "a key must be a plain name");
      const std::string key = kv.first.as<std::string>();
      if (!seen_.count(key)) throw ConfigError(source_, full(key), "unknown key");
    }
  }
  template <typename T>
  void get(const std::string& key, T& out) {
    seen_.insert(key);
    if (!node_ || !node_[key]) return;
    try {
      out = node_[key].template as<T>();
    } catch (const YAML::Exception& e) {
      throw ConfigError(source_, full(key), std::string("wrong type: ") + e.what());
    }
  }
  YAML::Node child(const std::string& key) {
    seen_.insert(key);
    // An absent parent has absent children: YAML::Node() would be a defined null node, which the
    // child's reader would reject as "must be a map".
    return node_ ? node_[key] : YAML::Node(YAML::NodeType::Undefined);
  }
  std::string full(const std::string& key) const { return prefix_.empty() ? key : prefix_ + "." + key; }

 private:
  YAML::Node node_;
  std::string prefix_;
  const std::string& source_;
  std::set<std::string> seen_;
};

}  // namespace

DetectorConfig config_from_yaml(const std::string& text, const std::string& source) {
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    throw ConfigError(source, "<root>", std::string("not valid YAML: ") + e.what());
  }
  DetectorConfig c;
  {
    MapReader r(root, "", source);
    r.get("name", c.name);
    {
      MapReader p(r.child("pillar"), "pillar", source);
      p.get("voxel_size_m", c.pillar.voxel_size_m);
      p.get("z_min_m", c.pillar.z_min_m);
      p.get("z_max_m", c.pillar.z_max_m);
      p.get("max_points_per_pillar", c.pillar.max_points_per_pillar);
      p.get("max_pillars", c.pillar.max_pillars);
      p.get("threads", c.pillar.threads);
    }
    {
      MapReader p(r.child("pfn"), "pfn", source);
      p.get("out_channels", c.pfn.out_channels);
    }
    {
      MapReader p(r.child("backbone"), "backbone", source);
      p.get("layer_nums", c.backbone.layer_nums);
      p.get("layer_strides", c.backbone.layer_strides);
      p.get("num_filters", c.backbone.num_filters);
      p.get("upsample_strides", c.backbone.upsample_strides);
      p.get("num_upsample_filters", c.backbone.num_upsample_filters);
    }
    {
      MapReader p(r.child("anchor"), "anchor", source);
      p.get("length_m", c.anchor.length_m);
      p.get("width_m", c.anchor.width_m);
      p.get("height_m", c.anchor.height_m);
      p.get("z_center_m", c.anchor.z_center_m);
      p.get("rotations_rad", c.anchor.rotations_rad);
    }
    {
      MapReader p(r.child("target"), "target", source);
      p.get("pos_iou", c.target.pos_iou);
      p.get("neg_iou", c.target.neg_iou);
      p.get("force_best_anchor", c.target.force_best_anchor);
    }
    {
      MapReader p(r.child("loss"), "loss", source);
      p.get("focal_alpha", c.loss.focal_alpha);
      p.get("focal_gamma", c.loss.focal_gamma);
      p.get("smooth_l1_beta", c.loss.smooth_l1_beta);
      p.get("cls_weight", c.loss.cls_weight);
      p.get("box_weight", c.loss.box_weight);
      p.get("dir_weight", c.loss.dir_weight);
      p.get("dir_offset_rad", c.loss.dir_offset_rad);
    }
    {
      MapReader p(r.child("post"), "post", source);
      p.get("score_threshold", c.post.score_threshold);
      p.get("nms_iou", c.post.nms_iou);
      p.get("pre_nms_top_k", c.post.pre_nms_top_k);
      p.get("max_detections", c.post.max_detections);
    }
    {
      MapReader p(r.child("train"), "train", source);
      p.get("lr", c.train.lr);
      p.get("weight_decay", c.train.weight_decay);
      p.get("grad_clip_norm", c.train.grad_clip_norm);
      p.get("batch_size", c.train.batch_size);
      p.get("seed", c.train.seed);
      p.get("checkpoint_every_steps", c.train.checkpoint_every_steps);
      MapReader a(p.child("augment"), "train.augment", source);
      a.get("enabled", c.train.augment.enabled);
      a.get("flip_y", c.train.augment.flip_y);
      a.get("rotation_rad", c.train.augment.rotation_rad);
      a.get("scale_min", c.train.augment.scale_min);
      a.get("scale_max", c.train.augment.scale_max);
    }
  }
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
  if (const char* env = std::getenv("LDE_CONFIG_DIR"); env && *env) return fs::path(env) / "profiles";
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  // Installed (cmake --install: PREFIX/bin/lde, PREFIX/share/lde/configs), then a checkout or
  // build folder below the executable, then the source tree this binary was built from (a build
  // folder elsewhere, run from anywhere), then the working directory's.
  if (!ec) {
    const fs::path installed = exe.parent_path().parent_path() / "share" / "lde" / "configs" / "profiles";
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
  const bool looks_like_path = name_or_path.find('/') != std::string::npos ||
                               fs::path(name_or_path).extension() == ".yaml";
  if (looks_like_path) return load_config(name_or_path);
  const fs::path file = profiles_dir() / (name_or_path + ".yaml");
  if (!fs::exists(file)) {
    throw UsageError("unknown profile '" + name_or_path + "' (no " + file.string() +
                     "; profiles: tiny, quick, paper, or a path to a .yaml file)");
  }
  return load_config(file);
}

std::string to_yaml(const DetectorConfig& c) {
  YAML::Emitter e;
  e.SetDoublePrecision(17);
  e << YAML::BeginMap;
  e << YAML::Key << "name" << YAML::Value << c.name;
  e << YAML::Key << "pillar" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "voxel_size_m" << YAML::Value << c.pillar.voxel_size_m;
  e << YAML::Key << "z_min_m" << YAML::Value << c.pillar.z_min_m;
  e << YAML::Key << "z_max_m" << YAML::Value << c.pillar.z_max_m;
  e << YAML::Key << "max_points_per_pillar" << YAML::Value << c.pillar.max_points_per_pillar;
  e << YAML::Key << "max_pillars" << YAML::Value << c.pillar.max_pillars;
  e << YAML::Key << "threads" << YAML::Value << c.pillar.threads;
  e << YAML::EndMap;
  e << YAML::Key << "pfn" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "out_channels" << YAML::Value << c.pfn.out_channels;
  e << YAML::EndMap;
  e << YAML::Key << "backbone" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "layer_nums" << YAML::Value << YAML::Flow << c.backbone.layer_nums;
  e << YAML::Key << "layer_strides" << YAML::Value << YAML::Flow << c.backbone.layer_strides;
  e << YAML::Key << "num_filters" << YAML::Value << YAML::Flow << c.backbone.num_filters;
  e << YAML::Key << "upsample_strides" << YAML::Value << YAML::Flow << c.backbone.upsample_strides;
  e << YAML::Key << "num_upsample_filters" << YAML::Value << YAML::Flow
    << c.backbone.num_upsample_filters;
  e << YAML::EndMap;
  e << YAML::Key << "anchor" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "length_m" << YAML::Value << c.anchor.length_m;
  e << YAML::Key << "width_m" << YAML::Value << c.anchor.width_m;
  e << YAML::Key << "height_m" << YAML::Value << c.anchor.height_m;
  e << YAML::Key << "z_center_m" << YAML::Value << c.anchor.z_center_m;
  e << YAML::Key << "rotations_rad" << YAML::Value << YAML::Flow << c.anchor.rotations_rad;
  e << YAML::EndMap;
  e << YAML::Key << "target" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "pos_iou" << YAML::Value << c.target.pos_iou;
  e << YAML::Key << "neg_iou" << YAML::Value << c.target.neg_iou;
  e << YAML::Key << "force_best_anchor" << YAML::Value << c.target.force_best_anchor;
  e << YAML::EndMap;
  e << YAML::Key << "loss" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "focal_alpha" << YAML::Value << c.loss.focal_alpha;
  e << YAML::Key << "focal_gamma" << YAML::Value << c.loss.focal_gamma;
  e << YAML::Key << "smooth_l1_beta" << YAML::Value << c.loss.smooth_l1_beta;
  e << YAML::Key << "cls_weight" << YAML::Value << c.loss.cls_weight;
  e << YAML::Key << "box_weight" << YAML::Value << c.loss.box_weight;
  e << YAML::Key << "dir_weight" << YAML::Value << c.loss.dir_weight;
  e << YAML::Key << "dir_offset_rad" << YAML::Value << c.loss.dir_offset_rad;
  e << YAML::EndMap;
  e << YAML::Key << "post" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "score_threshold" << YAML::Value << c.post.score_threshold;
  e << YAML::Key << "nms_iou" << YAML::Value << c.post.nms_iou;
  e << YAML::Key << "pre_nms_top_k" << YAML::Value << c.post.pre_nms_top_k;
  e << YAML::Key << "max_detections" << YAML::Value << c.post.max_detections;
  e << YAML::EndMap;
  e << YAML::Key << "train" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "lr" << YAML::Value << c.train.lr;
  e << YAML::Key << "weight_decay" << YAML::Value << c.train.weight_decay;
  e << YAML::Key << "grad_clip_norm" << YAML::Value << c.train.grad_clip_norm;
  e << YAML::Key << "batch_size" << YAML::Value << c.train.batch_size;
  e << YAML::Key << "seed" << YAML::Value << c.train.seed;
  e << YAML::Key << "checkpoint_every_steps" << YAML::Value << c.train.checkpoint_every_steps;
  e << YAML::Key << "augment" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "enabled" << YAML::Value << c.train.augment.enabled;
  e << YAML::Key << "flip_y" << YAML::Value << c.train.augment.flip_y;
  e << YAML::Key << "rotation_rad" << YAML::Value << c.train.augment.rotation_rad;
  e << YAML::Key << "scale_min" << YAML::Value << c.train.augment.scale_min;
  e << YAML::Key << "scale_max" << YAML::Value << c.train.augment.scale_max;
  e << YAML::EndMap;
  e << YAML::EndMap;
  e << YAML::EndMap;
  return std::string(e.c_str()) + "\n";
}

}  // namespace lde::nn
