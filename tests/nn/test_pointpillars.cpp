// PointPillars pieces: config loading, pillarization vs a reference loop, modules and shapes,
// anchors, the box coder, target assignment, losses and post-processing.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <map>
#include <numbers>
#include <random>

#include "lde/core/error.hpp"
#include "lde/core/iou.hpp"
#include "lde/nn/batchnorm.hpp"
#include "lde/nn/config.hpp"
#include "lde/nn/pillars.hpp"
#include "lde/nn/pointpillars.hpp"

namespace {

using lde::core::Box3D;
using lde::nn::DetectorConfig;

std::filesystem::path profile_path(const std::string& name) {
  return std::filesystem::path(LDE_SOURCE_DIR) / "configs" / "profiles" / (name + ".yaml");
}

DetectorConfig tiny() { return lde::nn::load_config(profile_path("tiny")); }

// ---------------------------------------------------------------------------------------------
// Config

TEST(Config, ProfilesLoadWithTheDesignTable) {
  const auto t = lde::nn::load_config(profile_path("tiny"));
  const auto q = lde::nn::load_config(profile_path("quick"));
  const auto p = lde::nn::load_config(profile_path("paper"));
  EXPECT_EQ(t.name, "tiny");
  EXPECT_DOUBLE_EQ(t.pillar.voxel_size_m, 1.6);
  EXPECT_EQ(t.pfn.out_channels, 16);
  EXPECT_EQ(t.backbone.layer_nums, (std::vector<int>{1, 1, 1}));
  EXPECT_EQ(t.backbone.num_filters, (std::vector<int>{16, 32, 64}));
  EXPECT_EQ(t.backbone.out_channels(), 96);
  EXPECT_DOUBLE_EQ(q.pillar.voxel_size_m, 0.8);
  EXPECT_EQ(q.pfn.out_channels, 32);
  EXPECT_EQ(q.backbone.layer_nums, (std::vector<int>{2, 3, 3}));
  EXPECT_EQ(q.backbone.num_upsample_filters, (std::vector<int>{64, 64, 64}));
  EXPECT_DOUBLE_EQ(p.pillar.voxel_size_m, 0.4);
  EXPECT_EQ(p.pfn.out_channels, 64);
  EXPECT_EQ(p.backbone.layer_nums, (std::vector<int>{3, 5, 5}));
  EXPECT_EQ(p.backbone.out_channels(), 384);
  EXPECT_EQ(p.backbone.output_stride(), 2);
  EXPECT_EQ(p.backbone.size_multiple(), 8);
  EXPECT_FALSE(t.same_architecture(q));
  EXPECT_TRUE(p.same_architecture(lde::nn::load_config(profile_path("paper"))));
}

TEST(Config, YamlRoundTrip) {
  DetectorConfig c = tiny();
  c.post.nms_iou = 0.27;
  c.train.augment.enabled = false;
  c.anchor.rotations_rad = {0.1, 1.3};
  const DetectorConfig back = lde::nn::config_from_yaml(lde::nn::to_yaml(c), "roundtrip");
  EXPECT_TRUE(back.same_architecture(c));
  EXPECT_DOUBLE_EQ(back.post.nms_iou, 0.27);
  EXPECT_FALSE(back.train.augment.enabled);
  EXPECT_EQ(lde::nn::to_yaml(back), lde::nn::to_yaml(c));
}

void expect_config_error(const std::string& yaml, const std::string& key) {
  try {
    (void)lde::nn::config_from_yaml(yaml, "test.yaml");
    ADD_FAILURE() << "no error for " << yaml;
  } catch (const lde::ConfigError& e) {
    EXPECT_EQ(e.key(), key) << e.what();
    EXPECT_EQ(e.source(), "test.yaml");
  }
}

TEST(Config, BadValuesNameTheKey) {
  expect_config_error("pillar: {voxel_size_m: -0.4}", "pillar.voxel_size_m");
  expect_config_error("pillar: {voxel_size_m: abc}", "pillar.voxel_size_m");
  expect_config_error("pillar: {max_points_per_pillar: 0}", "pillar.max_points_per_pillar");
  expect_config_error("pillar: {voxle_size_m: 0.4}", "pillar.voxle_size_m");  // typo: unknown key
  expect_config_error("backbone: {layer_nums: [1, 1]}", "backbone.layer_strides");
  expect_config_error("target: {pos_iou: 0.4, neg_iou: 0.45}", "target.neg_iou");
  expect_config_error("post: {nms_iou: 0}", "post.nms_iou");
  expect_config_error("train: {batch_size: 0}", "train.batch_size");
  expect_config_error("train: {augment: {scale_min: 1.2, scale_max: 1.1}}", "train.augment.scale_min");
  expect_config_error("pillar: [1, 2]", "pillar");
  expect_config_error("{{{", "<root>");
  EXPECT_THROW((void)lde::nn::load_config("/nonexistent/profile.yaml"), lde::IoError);
  EXPECT_THROW((void)lde::nn::load_profile("no-such-profile"), lde::UsageError);
}

// ---------------------------------------------------------------------------------------------
// Grid and pillarization

TEST(Grid, RoundsUpToTheBackboneMultiple) {
  const lde::core::BevRange dair{-100.8, 100.8, -40, 40};
  const auto g = lde::nn::BevGrid::make(dair, 0.8, 8);
  EXPECT_EQ(g.W, 256);  // 252 -> 256
  EXPECT_EQ(g.H, 104);  // 100 -> 104
  EXPECT_DOUBLE_EQ(g.range.x_min, -100.8);
  EXPECT_NEAR(g.range.x_max, -100.8 + 256 * 0.8, 1e-9);
  const auto src = lde::nn::BevGrid::make({}, 0.4, 8);
  EXPECT_EQ(src.W, 256);
  EXPECT_EQ(src.H, 256);
  EXPECT_DOUBLE_EQ(src.cell_center_x(0), -51.0);
  EXPECT_DOUBLE_EQ(src.cell_center_y(255), 51.0);
  const auto out = src.downsampled(2);
  EXPECT_EQ(out.W, 128);
  EXPECT_DOUBLE_EQ(out.cell_center_x(0), -50.8);
  EXPECT_THROW((void)lde::nn::BevGrid::make({0, 0, 0, 1}, 0.4), lde::ConfigError);
}

// A straightforward reference: per-cell vectors of point indices.
struct RefPillar {
  int j, k;
  std::vector<std::size_t> points;
};

std::vector<RefPillar> reference_pillars(const std::vector<float>& xyzi, const lde::nn::BevGrid& g,
                                         const lde::nn::PillarOptions& o) {
  std::vector<RefPillar> out;
  std::map<std::pair<int, int>, std::size_t> index;
  for (std::size_t i = 0; i < xyzi.size() / 4; ++i) {
    const float x = xyzi[4 * i], y = xyzi[4 * i + 1], z = xyzi[4 * i + 2], in = xyzi[4 * i + 3];
    if (!std::isfinite(x) || !std::isfinite(y) || !std::isfinite(z) || !std::isfinite(in)) continue;
    if (z < o.z_min_m || z >= o.z_max_m) continue;
    const int k = static_cast<int>(std::floor((x - g.range.x_min) / g.res_m));
    const int j = static_cast<int>(std::floor((y - g.range.y_min) / g.res_m));
    if (k < 0 || k >= g.W || j < 0 || j >= g.H) continue;
    auto it = index.find({j, k});
    if (it == index.end()) {
      if (static_cast<int>(out.size()) >= o.max_pillars) continue;
      it = index.emplace(std::make_pair(j, k), out.size()).first;
      out.push_back({j, k, {}});
    }
    auto& p = out[it->second];
    if (static_cast<int>(p.points.size()) < o.max_points_per_pillar) p.points.push_back(i);
  }
  return out;
}

std::vector<float> random_cloud(std::size_t n, unsigned seed, double extent) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> xy(-extent, extent), z(-3.5f, 1.5f), in(0.f, 1.f);
  // Clustered points so that pillars overflow their 32 slots.
  std::vector<float> v;
  for (std::size_t i = 0; i < n; ++i) {
    float x = xy(rng), y = xy(rng);
    if (i % 3 == 0) {
      x = 3.3f + 0.1f * in(rng);
      y = -7.1f + 0.1f * in(rng);
    }
    v.insert(v.end(), {x, y, z(rng), in(rng)});
  }
  return v;
}

TEST(Pillarize, MatchesReferenceLoop) {
  const auto g = lde::nn::BevGrid::make({-20, 20, -12, 12}, 0.8, 8);
  lde::nn::PillarOptions o;
  o.z_min_m = -3;
  o.z_max_m = 1;
  o.max_points_per_pillar = 32;
  o.max_pillars = 400;  // below the number of occupied cells: the cap is exercised
  o.threads = 3;
  auto cloud = random_cloud(30000, 7, 22.0);
  cloud[4 * 10 + 0] = std::nanf("");  // a NaN point is dropped, not pillarized
  cloud[4 * 11 + 3] = INFINITY;
  const auto pil = lde::nn::pillarize(cloud, g, o);
  const auto ref = reference_pillars(cloud, g, o);
  ASSERT_EQ(pil.num_pillars(), ref.size());
  EXPECT_EQ(pil.stats.non_finite, 2);
  EXPECT_GT(pil.stats.pillars_dropped, 0);
  EXPECT_GT(pil.stats.pillar_full, 0);
  EXPECT_EQ(pil.stats.input_points, 30000);
  std::size_t q = 0;
  const double zc = 0.5 * (o.z_min_m + o.z_max_m);
  for (std::size_t p = 0; p < ref.size(); ++p) {
    ASSERT_EQ(pil.pillar_cell[2 * p], ref[p].j);
    ASSERT_EQ(pil.pillar_cell[2 * p + 1], ref[p].k);
    ASSERT_EQ(pil.pillar_points[p], static_cast<int>(ref[p].points.size()));
    double mx = 0, my = 0, mz = 0;
    for (std::size_t i : ref[p].points) {
      mx += cloud[4 * i];
      my += cloud[4 * i + 1];
      mz += cloud[4 * i + 2];
    }
    mx /= ref[p].points.size();
    my /= ref[p].points.size();
    mz /= ref[p].points.size();
    for (std::size_t i : ref[p].points) {
      ASSERT_EQ(pil.point_pillar[q], static_cast<int>(p));
      const float* f = &pil.point_features[q * lde::nn::kPointFeatures];
      const double x = cloud[4 * i], y = cloud[4 * i + 1], z = cloud[4 * i + 2];
      EXPECT_FLOAT_EQ(f[0], cloud[4 * i]);
      EXPECT_FLOAT_EQ(f[3], cloud[4 * i + 3]);
      EXPECT_NEAR(f[4], x - mx, 1e-4);
      EXPECT_NEAR(f[5], y - my, 1e-4);
      EXPECT_NEAR(f[6], z - mz, 1e-4);
      EXPECT_NEAR(f[7], x - g.cell_center_x(ref[p].k), 1e-4);
      EXPECT_NEAR(f[8], y - g.cell_center_y(ref[p].j), 1e-4);
      EXPECT_NEAR(f[9], z - zc, 1e-4);
      ++q;
    }
  }
  EXPECT_EQ(q, pil.num_points());
  // Same result on one thread.
  o.threads = 1;
  const auto one = lde::nn::pillarize(cloud, g, o);
  EXPECT_EQ(one.point_features, pil.point_features);
  EXPECT_EQ(one.pillar_cell, pil.pillar_cell);
}

TEST(Pillarize, EmptyAndBoundaries) {
  const auto g = lde::nn::BevGrid::make({0, 8, 0, 8}, 1.0);
  lde::nn::PillarOptions o;
  const auto empty = lde::nn::pillarize(std::vector<float>{}, g, o);
  EXPECT_EQ(empty.num_pillars(), 0u);
  EXPECT_EQ(empty.num_points(), 0u);
  // x_min is inside, x_max outside (half-open grid), z_max outside.
  const std::vector<float> pts{0.f, 0.f, 0.f, 1.f, 8.f, 1.f, 0.f, 1.f, 7.99f, 7.99f, 0.f, 1.f,
                               1.f, 1.f, 1.0f, 1.f};
  const auto p = lde::nn::pillarize(pts, g, o);
  ASSERT_EQ(p.num_pillars(), 2u);
  EXPECT_EQ(p.pillar_cell[0], 0);
  EXPECT_EQ(p.pillar_cell[1], 0);
  EXPECT_EQ(p.pillar_cell[2], 7);
  EXPECT_EQ(p.pillar_cell[3], 7);
  EXPECT_EQ(p.stats.out_of_range, 2);
  EXPECT_THROW((void)lde::nn::pillarize(std::vector<float>{1.f, 2.f, 3.f}, g, o), lde::UsageError);
}

// ---------------------------------------------------------------------------------------------
// Modules

TEST(Modules, ShapesAndOpenPcdetNames) {
  torch::manual_seed(0);
  const auto c = tiny();
  lde::nn::PointPillars model(c);
  std::set<std::string> names;
  for (const auto& p : model->named_parameters()) names.insert(p.key());
  EXPECT_TRUE(names.count("vfe.pfn_layers.0.linear.weight"));
  EXPECT_TRUE(names.count("vfe.pfn_layers.0.norm.weight"));
  EXPECT_TRUE(names.count("backbone_2d.blocks.0.1.weight"));
  EXPECT_TRUE(names.count("backbone_2d.deblocks.2.0.weight"));
  EXPECT_TRUE(names.count("dense_head.conv_cls.weight"));
  EXPECT_TRUE(names.count("dense_head.conv_box.bias"));
  EXPECT_TRUE(names.count("dense_head.conv_dir_cls.weight"));
  // The encoder shares the model's parameters (no copy, no duplicates in the model).
  EXPECT_EQ(model->encoder()->parameters().size() + model->decoder()->parameters().size(),
            model->parameters().size());
  EXPECT_EQ(model->encoder()->vfe->pfn_layers->ptr(0).get(), model->vfe->pfn_layers->ptr(0).get());

  const auto g = lde::nn::BevGrid::make({-25.6, 25.6, -12.8, 12.8}, c.pillar.voxel_size_m, 8);
  std::vector<lde::nn::Pillars> frames{lde::nn::pillarize(random_cloud(3000, 1, 24), g, c.pillar),
                                       lde::nn::pillarize(random_cloud(2000, 2, 24), g, c.pillar)};
  const auto batch = lde::nn::collate(frames);
  EXPECT_EQ(batch.batch_size, 2);
  EXPECT_EQ(batch.pillar_coords.size(0),
            static_cast<std::int64_t>(frames[0].num_pillars() + frames[1].num_pillars()));
  model->eval();
  torch::NoGradGuard ng;
  const auto F = model->encoder()->forward(batch);
  EXPECT_EQ(F.sizes(), (std::vector<std::int64_t>{2, 96, g.H / 2, g.W / 2}));
  const auto out = model->forward(batch);
  const std::int64_t K = (g.H / 2) * (g.W / 2) * 2;
  EXPECT_EQ(out.cls.sizes(), (std::vector<std::int64_t>{2, K, 1}));
  EXPECT_EQ(out.box.sizes(), (std::vector<std::int64_t>{2, K, 7}));
  EXPECT_EQ(out.dir.sizes(), (std::vector<std::int64_t>{2, K, 2}));
  const auto util = lde::nn::utility_map(out);
  EXPECT_EQ(util.sizes(), (std::vector<std::int64_t>{2, g.H / 2, g.W / 2}));
  // Initial prior π = 0.01 (OpenPCDet): scores start near 0.01.
  EXPECT_NEAR(torch::sigmoid(out.cls).mean().item<double>(), 0.01, 0.01);
  // Decoder on the encoder's features equals the whole model.
  const auto out2 = model->decoder()->forward(F);
  EXPECT_TRUE(torch::allclose(out.cls, out2.cls));
}

TEST(Modules, PfnIsMaxOverRealPointsOnly) {
  lde::nn::PFNLayer pfn(2, 3);
  torch::NoGradGuard ng;
  pfn->linear->weight.copy_(torch::tensor({{1.f, 0.f}, {0.f, 1.f}, {-1.f, -1.f}}));
  pfn->eval();  // running stats 0/1: BN is (almost) the identity
  const auto pts = torch::tensor({{1.f, 2.f}, {3.f, -1.f}, {-2.f, -2.f}});
  const auto idx = torch::tensor({0, 0, 2}, torch::kInt64);
  const auto out = pfn->forward(pts, idx, 3);
  ASSERT_EQ(out.sizes(), (std::vector<std::int64_t>{3, 3}));
  const float s = 1.f / std::sqrt(1.f + 1e-3f);
  EXPECT_NEAR(out[0][0].item<float>(), 3 * s, 1e-5);
  EXPECT_NEAR(out[0][1].item<float>(), 2 * s, 1e-5);
  EXPECT_NEAR(out[0][2].item<float>(), 0.f, 1e-6);  // relu(-3), relu(-2): 0
  EXPECT_NEAR(out[1].abs().sum().item<float>(), 0.f, 1e-6);  // pillar without points
  EXPECT_NEAR(out[2][2].item<float>(), 4 * s, 1e-5);
}

TEST(Modules, ScatterPlacesPillarsAtTheirCells) {
  const auto feats = torch::tensor({{1.f, 2.f}, {3.f, 4.f}, {5.f, 6.f}});
  const auto coords = torch::tensor({{0, 0, 1}, {1, 2, 3}, {0, 1, 0}}, torch::kInt64);
  const auto bev = lde::nn::scatter_to_bev(feats, coords, 2, 3, 4);
  ASSERT_EQ(bev.sizes(), (std::vector<std::int64_t>{2, 2, 3, 4}));
  EXPECT_FLOAT_EQ(bev[0][0][0][1].item<float>(), 1.f);
  EXPECT_FLOAT_EQ(bev[0][1][0][1].item<float>(), 2.f);
  EXPECT_FLOAT_EQ(bev[1][1][2][3].item<float>(), 4.f);
  EXPECT_FLOAT_EQ(bev[0][0][1][0].item<float>(), 5.f);
  EXPECT_FLOAT_EQ(bev.sum().item<float>(), 21.f);
}

namespace {

/// Random BN statistics and affine parameters, so that eval-mode BN is far from the identity.
void randomize_batchnorm(torch::nn::Module& m) {
  torch::NoGradGuard ng;
  for (auto& sub : m.modules()) {
    if (auto* bn = sub->as<torch::nn::BatchNorm2dImpl>()) {
      bn->running_mean.uniform_(-0.5, 0.5);
      bn->running_var.uniform_(0.5, 2.0);
      bn->weight.uniform_(0.5, 1.5);
      bn->bias.uniform_(-0.2, 0.2);
    }
  }
}

/// The backbone as its Sequentials compute it (NCHW, ZeroPad2d, native ConvTranspose2d).
torch::Tensor reference_backbone(lde::nn::BaseBEVBackboneImpl& b, const torch::Tensor& x0) {
  std::vector<torch::Tensor> ups;
  auto x = x0.contiguous();
  for (std::size_t i = 0; i < b.blocks->size(); ++i) {
    x = b.blocks->at<torch::nn::SequentialImpl>(i).forward(x);
    ups.push_back(b.deblocks->at<torch::nn::SequentialImpl>(i).forward(x));
  }
  return torch::cat(ups, 1);
}

double max_abs(const torch::Tensor& t) { return t.abs().max().item<double>(); }

}  // namespace

TEST(Modules, ChannelsLastBackboneEqualsTheSequentials) {
  // Channels-last, padding inside the convolution and the deconvolutions as 1×1 conv + pixel
  // shuffle must give the Sequentials' values and gradients, in eval and in training mode.
  torch::manual_seed(3);
  const auto c = tiny();
  lde::nn::BaseBEVBackbone b(c.pfn.out_channels, c.backbone);
  randomize_batchnorm(*b);
  const auto x = torch::randn({2, c.pfn.out_channels, 24, 40});
  auto& w = b->deblocks->at<torch::nn::SequentialImpl>(2).ptr(0)->as<torch::nn::ConvTranspose2dImpl>()->weight;
  for (bool train : {false, true}) {
    b->train(train);
    SCOPED_TRACE(train ? "train" : "eval");
    const auto xa = x.clone().requires_grad_(true);
    const auto xb = x.clone().requires_grad_(true);
    const auto fast = b->forward(xa);
    const auto ref = reference_backbone(*b, xb);
    ASSERT_EQ(fast.sizes(), ref.sizes());
    EXPECT_LT(max_abs(fast - ref), 1e-4);
    const auto r = torch::randn(ref.sizes());
    const auto ga = torch::autograd::grad({(fast * r).sum()}, {xa, w});
    const auto gb = torch::autograd::grad({(ref * r).sum()}, {xb, w});
    // Input and deconvolution weight (through its 1×1-conv form) get the same gradients.
    EXPECT_LT(max_abs(ga[0] - gb[0]), 1e-4 * max_abs(gb[0]));
    EXPECT_LT(max_abs(ga[1] - gb[1]), 1e-4 * max_abs(gb[1]));
  }
  // Inference (Detector, CpDetector): BN folded into the convolutions, same values.
  b->eval();
  c10::InferenceMode inference;
  const auto ref = reference_backbone(*b, x);
  EXPECT_GT(max_abs(ref), 0.1);
  EXPECT_LT(max_abs(b->forward(x) - ref), 1e-4);
}

TEST(Modules, InferencePathEqualsThePlainModules) {
  // What Detector runs (InferenceMode: segment max, channels-last, deconvolutions as 1×1 conv,
  // BN folded) against the modules evaluated one by one as written (scatter_reduce, NCHW,
  // ZeroPad2d, ConvTranspose2d, BN): the same head outputs, on a random tiny model whose BN
  // statistics are far from the identity.
  torch::manual_seed(4);
  const auto c = tiny();
  lde::nn::PointPillars model(c);
  randomize_batchnorm(*model);
  {
    torch::NoGradGuard ng;
    auto& bn1 = *model->vfe->pfn_layers->at<lde::nn::PFNLayerImpl>(0).norm;
    bn1.running_mean.uniform_(-0.5, 0.5);
    bn1.running_var.uniform_(0.5, 2.0);
  }
  model->eval();
  const auto g = lde::nn::BevGrid::make({-25.6, 25.6, -12.8, 12.8}, c.pillar.voxel_size_m, 8);
  std::vector<lde::nn::Pillars> frames{lde::nn::pillarize(random_cloud(3000, 3, 24), g, c.pillar),
                                       lde::nn::pillarize(random_cloud(2000, 4, 24), g, c.pillar)};
  const auto batch = lde::nn::collate(frames);
  lde::nn::HeadOutput ref;
  {
    torch::NoGradGuard ng;
    auto& pfn = model->vfe->pfn_layers->at<lde::nn::PFNLayerImpl>(0);
    const auto x = torch::relu(pfn.norm(pfn.linear(batch.point_features)));
    const auto c0 = x.size(1);
    const auto pillars = torch::zeros({batch.num_pillars(), c0}).scatter_reduce(
        0, batch.point_pillar.unsqueeze(1).expand({x.size(0), c0}), x, "amax",
        /*include_self=*/false);
    const auto bev = lde::nn::scatter_to_bev(pillars, batch.pillar_coords, 2, g.H, g.W);
    ref = model->dense_head->forward(reference_backbone(*model->backbone_2d, bev));
  }
  c10::InferenceMode inference;
  const auto out = model->forward(batch);
  EXPECT_GT(max_abs(ref.box), 1e-3);
  EXPECT_LT(max_abs(out.cls - ref.cls), 1e-4);
  EXPECT_LT(max_abs(out.box - ref.box), 1e-4);
  EXPECT_LT(max_abs(out.dir - ref.dir), 1e-4);
}

TEST(Modules, ScatterToBevIsChannelsLastWithoutACopy) {
  const auto feats = torch::rand({3, 5});
  const auto coords = torch::tensor({{0, 0, 1}, {1, 2, 3}, {0, 1, 0}}, torch::kInt64);
  const auto bev = lde::nn::scatter_to_bev(feats, coords, 2, 3, 4);
  EXPECT_TRUE(bev.is_contiguous(torch::MemoryFormat::ChannelsLast));
  EXPECT_TRUE(torch::equal(bev[1].select(1, 2).select(1, 3), feats[1]));
}

TEST(Modules, PfnSegmentMaxEqualsScatterReduce) {
  // Points sorted by pillar (collate's order) take the segment max; its values and gradients are
  // those of scatter_reduce("amax"), pillars without points included. Unsorted indices fall back.
  torch::manual_seed(5);
  lde::nn::PFNLayer pfn(lde::nn::kPointFeatures, 8);
  const std::int64_t P = 7;
  const auto idx = torch::tensor({0, 0, 0, 1, 3, 3, 4, 4, 4, 4, 6}, torch::kInt64);  // 2, 5 empty
  const auto pts = torch::randn({idx.size(0), lde::nn::kPointFeatures});
  auto reference = [&](const torch::Tensor& i) {
    auto x = torch::relu(pfn->norm(pfn->linear(pts)));
    return torch::zeros({P, 8}).scatter_reduce(0, i.unsqueeze(1).expand({x.size(0), 8}), x,
                                                "amax", /*include_self=*/false);
  };
  for (bool train : {true, false}) {
    pfn->train(train);
    SCOPED_TRACE(train ? "train" : "eval");
    const auto fast = pfn->forward(pts, idx, P);
    const auto ref = reference(idx);
    EXPECT_TRUE(torch::allclose(fast, ref));
    EXPECT_EQ(fast[2].abs().sum().item<float>(), 0.f);
    const auto r = torch::rand({P, 8});
    const auto ga = torch::autograd::grad({(fast * r).sum()}, {pfn->linear->weight});
    const auto gb = torch::autograd::grad({(ref * r).sum()}, {pfn->linear->weight});
    EXPECT_TRUE(torch::allclose(ga[0], gb[0], 1e-4, 1e-5));
  }
  const auto shuffled = torch::tensor({0, 3, 0, 1, 3, 0, 4, 6, 4, 4, 4}, torch::kInt64);
  EXPECT_TRUE(torch::allclose(pfn->forward(pts, shuffled, P), reference(shuffled)));
}

TEST(Modules, PfnFusedPassEqualsTheModulesOneByOne) {
  // The PFN's one-pass BN + ReLU + max (sorted points, CPU) against Linear, BatchNorm1d, ReLU and
  // scatter_reduce run one by one on a copy of the layer: outputs, the running statistics
  // (momentum and cumulative), num_batches_tracked, and the gradients of the Linear weight and
  // of BN's γ and β, in train and eval mode; 3 000 points, so the Linear runs on its fast path.
  torch::manual_seed(6);
  const std::int64_t P = 400, C = 16;
  std::vector<std::int64_t> rows;
  for (std::int64_t p = 0; p < P; ++p) {
    if (p % 7 == 3) continue;  // some pillars without points
    for (std::int64_t k = 0; k < 1 + (p * 13) % 15; ++k) rows.push_back(p);
  }
  const auto idx = torch::tensor(rows, torch::kInt64);
  const auto pts = torch::randn({idx.size(0), lde::nn::kPointFeatures}) * 3 + 1;
  ASSERT_GT(pts.size(0), 2000);
  for (bool cumulative : {false, true}) {
    lde::nn::PFNLayer fast(lde::nn::kPointFeatures, C), ref(lde::nn::kPointFeatures, C);
    {
      torch::NoGradGuard ng;
      fast->norm->weight.uniform_(-1.5, 1.5);  // negative γ too
      fast->norm->bias.uniform_(-0.5, 0.5);
      fast->norm->running_mean.uniform_(-0.5, 0.5);
      fast->norm->running_var.uniform_(0.5, 2.0);
      for (const auto& item : fast->named_parameters())
        ref->named_parameters()[item.key()].copy_(item.value());
      for (const auto& item : fast->named_buffers())
        ref->named_buffers()[item.key()].copy_(item.value());
    }
    if (cumulative) {
      lde::nn::reset_batchnorm_to_cumulative(*fast);
      lde::nn::reset_batchnorm_to_cumulative(*ref);
    }
    auto reference = [&] {
      auto x = torch::relu(ref->norm(ref->linear(pts)));
      return torch::zeros({P, C}).scatter_reduce(0, idx.unsqueeze(1).expand({x.size(0), C}), x,
                                                 "amax", /*include_self=*/false);
    };
    for (bool train : {true, true, false}) {
      SCOPED_TRACE(std::string(cumulative ? "cumulative, " : "momentum, ") +
                   (train ? "train" : "eval"));
      fast->train(train);
      ref->train(train);
      const auto a = fast->forward(pts, idx, P);
      const auto b = reference();
      EXPECT_LT((a - b).abs().max().item<double>(), 1e-4);
      EXPECT_GT(b.abs().max().item<double>(), 0.5);
      EXPECT_TRUE(torch::allclose(fast->norm->running_mean, ref->norm->running_mean, 1e-5, 1e-6));
      EXPECT_TRUE(torch::allclose(fast->norm->running_var, ref->norm->running_var, 1e-5, 1e-6));
      EXPECT_EQ(fast->norm->num_batches_tracked.item<std::int64_t>(),
                ref->norm->num_batches_tracked.item<std::int64_t>());
      const auto r = torch::rand({P, C});
      const auto ga = torch::autograd::grad(
          {(a * r).sum()}, {fast->linear->weight, fast->norm->weight, fast->norm->bias});
      const auto gb = torch::autograd::grad(
          {(b * r).sum()}, {ref->linear->weight, ref->norm->weight, ref->norm->bias});
      for (std::size_t k = 0; k < ga.size(); ++k) {
        SCOPED_TRACE(k);
        EXPECT_GT(gb[k].abs().max().item<double>(), 1e-2);
        EXPECT_LT((ga[k] - gb[k]).abs().max().item<double>(),
                  1e-4 * (1 + gb[k].abs().max().item<double>()));
      }
    }
  }
}

// ---------------------------------------------------------------------------------------------
// Anchors, coder, targets

TEST(Anchors, OrderAndPlacement) {
  const auto c = tiny();
  const auto g = lde::nn::BevGrid::make({-12.8, 12.8, -6.4, 6.4}, c.pillar.voxel_size_m, 8);
  const auto a = lde::nn::make_anchors(g, c);
  EXPECT_EQ(a.grid.W, g.W / 2);
  EXPECT_EQ(a.size(), static_cast<std::int64_t>(a.grid.H) * a.grid.W * 2);
  // index (j·W' + k)·A + a
  const int j = 1, k = 3;
  const auto row = a.boxes[(j * a.grid.W + k) * 2 + 1];
  EXPECT_NEAR(row[0].item<float>(), -12.8 + (k + 0.5) * 3.2, 1e-5);
  EXPECT_NEAR(row[1].item<float>(), -6.4 + (j + 0.5) * 3.2, 1e-5);
  EXPECT_NEAR(row[3].item<float>(), 3.9, 1e-6);
  EXPECT_NEAR(row[6].item<float>(), std::numbers::pi / 2, 1e-6);
}

TEST(BoxCoder, RoundTrip) {
  const auto anchors = torch::tensor({{1.f, 2.f, -1.f, 3.9f, 1.6f, 1.56f, 0.f},
                                      {-5.f, 7.f, -1.f, 3.9f, 1.6f, 1.56f, 1.5707963f},
                                      {0.f, 0.f, -1.f, 3.9f, 1.6f, 1.56f, 0.f}});
  const auto boxes = torch::tensor({{1.7f, 1.1f, -0.8f, 4.4f, 1.9f, 1.5f, 0.3f},
                                    {-4.1f, 6.2f, -1.2f, 5.2f, 2.1f, 1.9f, -2.9f},
                                    {0.f, 0.f, -1.f, 3.9f, 1.6f, 1.56f, 0.f}});
  const auto r = lde::nn::encode_boxes(boxes, anchors);
  EXPECT_TRUE(torch::allclose(lde::nn::decode_boxes(r, anchors), boxes, 1e-5, 1e-5));
  const float diag = std::sqrt(3.9f * 3.9f + 1.6f * 1.6f);
  EXPECT_NEAR(r[0][0].item<float>(), 0.7f / diag, 1e-6);
  EXPECT_NEAR(r[0][2].item<float>(), 0.2f / 1.56f, 1e-6);
  EXPECT_NEAR(r[0][3].item<float>(), std::log(4.4f / 3.9f), 1e-6);
  EXPECT_NEAR(r[1][6].item<float>(), -2.9f - 1.5707963f, 1e-6);
  EXPECT_NEAR(r[2].abs().sum().item<float>(), 0.f, 1e-7);
}

TEST(BoxCoder, DirectionBins) {
  const auto yaw = torch::tensor({0.f, 1.0f, 3.0f, -1.0f, -3.0f, 0.7f});
  const auto bins = lde::nn::direction_bins(yaw, std::numbers::pi / 4);
  // rot = yaw - π/4 wrapped to [0, 2π): bin 0 for [0, π).
  EXPECT_EQ(bins[0].item<std::int64_t>(), 1);  // -π/4 -> 7π/4
  EXPECT_EQ(bins[1].item<std::int64_t>(), 0);
  EXPECT_EQ(bins[2].item<std::int64_t>(), 0);  // 3 - 0.785 = 2.2
  EXPECT_EQ(bins[3].item<std::int64_t>(), 1);
  EXPECT_EQ(bins[4].item<std::int64_t>(), 0);  // -3.785 + 2π = 2.50
  EXPECT_EQ(bins[5].item<std::int64_t>(), 1);
}

// Hand-made anchors on a 1-row grid so every IoU is known.
lde::nn::Anchors line_anchors(const DetectorConfig& c) {
  lde::nn::Anchors a;
  a.grid = lde::nn::BevGrid::make({0, 16, 0, 4}, 4.0);  // 1 row × 4 cells of 4 m
  a.anchors_per_cell = 2;
  std::vector<float> v;
  for (int k = 0; k < 4; ++k) {
    for (double yaw : c.anchor.rotations_rad) {
      v.insert(v.end(), {float(2 + 4 * k), 2.f, -1.f, 3.9f, 1.6f, 1.56f, float(yaw)});
    }
  }
  a.boxes = torch::from_blob(v.data(), {8, 7}, torch::kFloat32).clone();
  return a;
}

TEST(Targets, PositiveNegativeForcedAndIgnored) {
  const auto c = tiny();
  const auto a = line_anchors(c);
  // GT 0 exactly on anchor (cell 0, yaw 0): IoU 1 -> positive; the yaw-π/2 anchor of that cell
  // has IoU ≈ 0.2 -> between? no: < 0.45 -> negative.
  // GT 1 at cell 2 shifted by 1.1 m and bigger: best IoU < 0.6 -> only forced positive.
  const Box3D g0{2, 2, -1, 3.9, 1.6, 1.56, 0};
  const Box3D g1{11.1, 2, -1, 4.6, 1.9, 1.6, 0.05};
  const std::vector<Box3D> gts{g0, g1};
  const auto t = lde::nn::assign_targets(a, gts, {}, c);
  const auto lab = t.labels;
  EXPECT_EQ(lab[0].item<std::int64_t>(), 1);
  EXPECT_EQ(lab[1].item<std::int64_t>(), 0);
  const double iou_g1 = lde::core::bev_iou({10, 2, -1, 3.9, 1.6, 1.56, 0}, g1);
  ASSERT_LT(iou_g1, 0.6);
  ASSERT_GE(iou_g1, 0.45);
  EXPECT_EQ(lab[4].item<std::int64_t>(), 1);  // forced best anchor of g1
  EXPECT_EQ(t.matched_gt[4].item<std::int64_t>(), 1);
  EXPECT_EQ(t.matched_gt[0].item<std::int64_t>(), 0);
  EXPECT_EQ(lab[2].item<std::int64_t>(), 0);
  EXPECT_EQ(t.num_positive, 2);
  // Box targets decode back to the GT.
  const auto dec = lde::nn::decode_boxes(t.box_targets[4].unsqueeze(0), a.boxes[4].unsqueeze(0));
  EXPECT_NEAR(dec[0][0].item<float>(), 11.1f, 1e-5);
  EXPECT_NEAR(dec[0][3].item<float>(), 4.6f, 1e-5);
  // Without forcing, g1 gets no positive: its best anchor sits between the thresholds (ignored).
  auto c2 = c;
  c2.target.force_best_anchor = false;
  const auto t2 = lde::nn::assign_targets(a, gts, {}, c2);
  EXPECT_EQ(t2.labels[4].item<std::int64_t>(), -1);
  EXPECT_EQ(t2.num_positive, 1);

  // g1 as an ignored box: its anchors get no class loss, g0 stays positive.
  const std::vector<Box3D> only_g0{g0};
  const std::vector<Box3D> ign{g1};
  const auto t3 = lde::nn::assign_targets(a, only_g0, ign, c);
  EXPECT_EQ(t3.labels[0].item<std::int64_t>(), 1);
  EXPECT_EQ(t3.labels[4].item<std::int64_t>(), -1);
  EXPECT_EQ(t3.labels[6].item<std::int64_t>(), 0);
  EXPECT_EQ(t3.num_positive, 1);
  // An ignored box on top of a regular one does not cancel the positive.
  const auto t4 = lde::nn::assign_targets(a, only_g0, only_g0, c);
  EXPECT_EQ(t4.labels[0].item<std::int64_t>(), 1);
}

TEST(Targets, NoBoxesAllNegativeAndBadBoxesSkipped) {
  const auto c = tiny();
  const auto a = line_anchors(c);
  const auto t = lde::nn::assign_targets(a, {}, {}, c);
  EXPECT_EQ(t.num_positive, 0);
  EXPECT_EQ(t.labels.eq(0).sum().item<std::int64_t>(), 8);
  // Zero, NaN, and a positive denormal height (0 in float: its target log(0) was -inf).
  const std::vector<Box3D> bad{{2, 2, -1, 0, 1.6, 1.5, 0}, {NAN, 2, -1, 4, 1.6, 1.5, 0}, {2, 2, -1, 4, 1.6, 5e-324, 0}};
  const auto tb = lde::nn::assign_targets(a, bad, {}, c);
  EXPECT_EQ(tb.num_positive, 0);
  EXPECT_TRUE(torch::isfinite(tb.box_targets).all().item<bool>());
  // A box far outside the grid matches nothing.
  const std::vector<Box3D> far{{500, 2, -1, 4, 1.6, 1.5, 0}};
  EXPECT_EQ(lde::nn::assign_targets(a, far, {}, c).num_positive, 0);
}

// ---------------------------------------------------------------------------------------------
// Loss and post-processing

lde::nn::HeadOutput head_of(const torch::Tensor& cls, const torch::Tensor& box, const torch::Tensor& dir) {
  lde::nn::HeadOutput h;
  h.cls = cls;
  h.box = box;
  h.dir = dir;
  h.H = 1;
  h.W = static_cast<int>(cls.size(1) / 2);
  h.anchors_per_cell = 2;
  return h;
}

TEST(Loss, NormalisedByPositivesAndZeroForPerfectBoxes) {
  const auto c = tiny();
  const auto a = line_anchors(c);
  const std::vector<Box3D> gts{{2, 2, -1, 3.9, 1.6, 1.56, 0}};
  const auto t = lde::nn::assign_targets(a, gts, {}, c);
  std::vector<lde::nn::AnchorTargets> v{t};
  const auto bt = lde::nn::stack_targets(v);
  // Perfect regression, confident logits: box loss 0, direction loss small, cls loss small.
  auto cls = torch::full({1, 8, 1}, -8.f);
  cls[0][0][0] = 8.f;
  auto box = t.box_targets.unsqueeze(0).clone();
  auto dir = torch::zeros({1, 8, 2});
  dir[0][0][t.dir_targets[0].item<std::int64_t>()] = 10.f;
  const auto l = lde::nn::detection_loss(head_of(cls, box, dir), bt, c.loss);
  EXPECT_NEAR(l.box.item<double>(), 0.0, 1e-9);
  EXPECT_LT(l.cls.item<double>(), 1e-4);
  EXPECT_LT(l.dir.item<double>(), 1e-3);
  EXPECT_EQ(l.num_positive, 1);
  // Wrong logits cost more; the loss is differentiable.
  auto cls_bad = torch::zeros({1, 8, 1}).requires_grad_(true);
  auto box_bad = (box + 0.5).requires_grad_(true);
  const auto lb = lde::nn::detection_loss(head_of(cls_bad, box_bad, dir), bt, c.loss);
  EXPECT_GT(lb.total.item<double>(), l.total.item<double>() + 0.1);
  lb.total.backward();
  EXPECT_TRUE(cls_bad.grad().defined());
  EXPECT_GT(box_bad.grad().abs().sum().item<double>(), 0.0);
  // Smooth-L1 at 0.5 > β: 0.5 - β/2 per coordinate × 6 (+ yaw sin-difference), × box_weight.
  const double beta = c.loss.smooth_l1_beta;
  const double yaw_term = std::abs(std::sin(0.5));
  EXPECT_NEAR(lb.box.item<double>(), c.loss.box_weight * (6 * (0.5 - beta / 2) + (yaw_term - beta / 2)), 1e-4);
}

TEST(PostProcess, DecodesDirectionAndSuppresses) {
  const auto c = tiny();
  const auto a = line_anchors(c);
  auto cls = torch::full({1, 8, 1}, -10.f);
  cls[0][0][0] = 3.f;   // score 0.95
  cls[0][1][0] = 1.f;   // score 0.73 on the same cell (yaw π/2 anchor) -> overlaps box 0? small IoU
  cls[0][7][0] = -1.f;  // 0.27, cell 3, yaw-π/2 anchor
  auto box = torch::zeros({1, 8, 7});
  box[0][1][6] = -std::numbers::pi / 2;  // decoded yaw 0 -> same footprint as anchor 0: suppressed
  auto dir = torch::zeros({1, 8, 2});
  dir[0][0][0] = 5.f;  // yaw 0 with bin 0 -> heading π (bin 1 keeps 0: see DirectionBins)
  dir[0][7][0] = 5.f;  // yaw π/2 with bin 0 -> stays π/2
  const auto out = head_of(cls, box, dir);
  const auto dets = lde::nn::post_process(out, a, 0, c.post, c.loss.dir_offset_rad);
  ASSERT_EQ(dets.size(), 2u);
  EXPECT_NEAR(dets[0].score, 1 / (1 + std::exp(-3.f)), 1e-6);
  EXPECT_NEAR(std::abs(dets[0].box.yaw), std::numbers::pi, 1e-5);
  EXPECT_NEAR(dets[0].box.x, 2.0, 1e-6);
  EXPECT_NEAR(dets[1].box.x, 14.0, 1e-6);
  EXPECT_NEAR(dets[1].box.yaw, std::numbers::pi / 2, 1e-5);
  auto strict = c.post;
  strict.score_threshold = 0.5;
  EXPECT_EQ(lde::nn::post_process(out, a, 0, strict, c.loss.dir_offset_rad).size(), 1u);
  strict.score_threshold = 0.99;
  EXPECT_TRUE(lde::nn::post_process(out, a, 0, strict, c.loss.dir_offset_rad).empty());
}

}  // namespace
