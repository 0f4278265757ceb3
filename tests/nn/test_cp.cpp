#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <limits>
#include <fstream>
#include <random>

#include "lde/core/box.hpp"
#include "lde/core/error.hpp"
#include "lde/core/iou.hpp"
#include "lde/nn/batchnorm.hpp"
#include "lde/nn/checkpoint.hpp"
#include "lde/nn/config.hpp"
#include "lde/nn/cp_model.hpp"
#include "lde/nn/cp_sharing.hpp"
#include "lde/nn/cp_train.hpp"
#include "lde/nn/tensor.hpp"

namespace {

using namespace lde;
using nn::AgentMaps;
using nn::CooperativeModel;

/// The tiny profile on a small range (fast): 32×32 pillars of 1.6 m, 16×16 output cells.
const core::BevRange kRange{-25.6, 25.6, -25.6, 25.6};

nn::DetectorConfig tiny() {
  nn::DetectorConfig c = nn::load_profile("tiny");
  c.pillar.threads = 1;
  return c;
}

nn::FusionOptions active_fusion() {
  nn::FusionOptions f;
  f.heads = 4;
  f.zero_init_residual = false;  // attention visible from the start
  return f;
}

/// Points on the sides of a box (world frame) as seen from `T_world_from_sensor`.
void add_box_points(core::PointCloud& cloud, const core::Box3D& box_world,
                    const Eigen::Isometry3d& T_world_from_sensor, std::mt19937_64& rng, int n) {
  std::uniform_real_distribution<double> u(-0.5, 0.5);
  const auto T_sensor_from_world = T_world_from_sensor.inverse();
  for (int i = 0; i < n; ++i) {
    const double a = u(rng) * box_world.l, b = (i % 2 ? 0.5 : -0.5) * box_world.w, z = u(rng) * box_world.h;
    const double c = std::cos(box_world.yaw), s = std::sin(box_world.yaw);
    const Eigen::Vector3d pw(box_world.x + c * a - s * b, box_world.y + s * a + c * b, box_world.z + z);
    const Eigen::Vector3d ps = T_sensor_from_world * pw;
    cloud.push_back(static_cast<float>(ps.x()), static_cast<float>(ps.y()),
                    static_cast<float>(ps.z()), 0.5f);
  }
}

/// Learner at (3, −2) yaw 0.3; a CAV at (13, 4) yaw −0.8; three cars, the third one hidden from
/// the learner (only the CAV has points on it). Without `hidden_car` the third car is absent; the
/// learner's cloud is the same either way (same seed).
core::Frame make_frame(std::uint64_t seed, int n_agents = 2, bool hidden_car = true) {
  std::mt19937_64 rng(seed);
  core::Frame f;
  f.sequence = "seq" + std::to_string(seed);
  f.index = static_cast<int>(seed % 7);
  const std::vector<Eigen::Isometry3d> poses{core::make_pose(3.0, -2.0, 1.8, 0, 0, 0.3),
                                             core::make_pose(13.0, 4.0, 1.8, 0, 0, -0.8),
                                             core::make_pose(-6.0, 9.0, 1.8, 0, 0, 2.1)};
  const std::vector<core::Box3D> cars{{9.0, 0.0, 0.75, 4.4, 1.85, 1.5, 0.2},
                                      {-2.0, 6.0, 0.75, 4.2, 1.8, 1.5, 1.4},
                                      {18.0, 10.0, 0.75, 4.6, 1.9, 1.6, -0.5}};
  for (int a = 0; a < n_agents; ++a) {
    core::AgentFrame ag;
    ag.id = a * 10 + 1;
    ag.T_world_from_sensor = poses[a];
    for (std::size_t o = 0; o < cars.size(); ++o) {
      if (o == 2 && (a == 0 || !hidden_car)) continue;  // hidden from the learner
      add_box_points(ag.cloud, cars[o], poses[a], rng, 60);
    }
    f.agents.push_back(std::move(ag));
  }
  for (std::size_t o = 0; o < cars.size(); ++o) {
    if (o == 2 && !hidden_car) continue;
    core::Object obj;
    obj.id = static_cast<int>(o);
    obj.type = "car";
    obj.box_world = cars[o];
    for (int a = 0; a < n_agents; ++a) obj.points_per_agent.push_back(a == 0 && o == 2 ? 0u : 60u);
    f.objects.push_back(obj);
  }
  return f;
}

class SyntheticDataset : public core::Dataset {
 public:
  explicit SyntheticDataset(std::size_t n) : n_(n) {}
  core::DatasetInfo info() const override { return {"synthetic", "test", kRange}; }
  std::size_t size() const override { return n_; }
  core::Frame frame(std::size_t i) const override { return make_frame(100 + i); }
  std::vector<std::string> split_names() const override { return core::standard_splits(); }

 protected:
  std::vector<std::size_t> split_indices(const std::string&) const override {
    std::vector<std::size_t> v(n_);
    for (std::size_t i = 0; i < n_; ++i) v[i] = i;
    return v;
  }

 private:
  std::size_t n_;
};

float max_diff(const torch::Tensor& a, const torch::Tensor& b) {
  return (a - b).abs().max().item<float>();
}

std::filesystem::path temp_path(const std::string& name) {
  const auto dir = std::filesystem::temp_directory_path() / "lde_test_cp";
  std::filesystem::create_directories(dir);
  return dir / name;
}

TEST(CpModel, InputPosesAreRelativeToTheLearner) {
  const auto f = make_frame(1, 3);
  const auto in = nn::cp_input(f);
  ASSERT_EQ(in.clouds.size(), 3u);
  EXPECT_TRUE(in.T_learner_from_agent[0].isApprox(Eigen::Isometry3d::Identity()));
  const Eigen::Vector3d p(1.0, 2.0, 0.0);
  const Eigen::Vector3d expected = f.agents[0].T_world_from_sensor.inverse() * (f.agents[2].T_world_from_sensor * p);
  EXPECT_LT((in.T_learner_from_agent[2] * p - expected).norm(), 1e-9);
  EXPECT_EQ(in.agent_ids[1], 11);
  core::Frame empty;
  EXPECT_THROW((void)nn::cp_input(empty), DataError);
}

TEST(CpModel, FreshModelWithTheLearnerAloneIsTheSingleAgentDetector) {
  torch::manual_seed(1);
  CooperativeModel cp(tiny(), nn::FusionOptions{});
  cp->eval();
  torch::NoGradGuard ng;
  const auto f = make_frame(2);
  auto in = nn::cp_input(f);
  const auto maps = cp->encode({in}, kRange);
  ASSERT_EQ(maps[0].agents(), 2);
  EXPECT_EQ(maps[0].features.size(2), 16);
  const auto fused = cp->fuse(maps);  // fresh fusion = identity: sharing changes nothing yet
  const auto grid = nn::pillar_grid(kRange, cp->config());
  std::vector<nn::Pillars> p{nn::pillarize(f.agents[0].cloud, grid, cp->config().pillar)};
  const auto single = cp->detector->forward(nn::collate(p));
  EXPECT_LT(max_diff(fused.cls, single.cls), 1e-5f);
  EXPECT_LT(max_diff(fused.box, single.box), 1e-5f);
  // Utility maps: in [0, 1], the learner's equals Φ_Util of the plain detector.
  ASSERT_TRUE(maps[0].utility.defined());
  EXPECT_GE(maps[0].utility.min().item<float>(), 0.0f);
  EXPECT_LE(maps[0].utility.max().item<float>(), 1.0f);
  EXPECT_LT(max_diff(maps[0].utility[0], nn::utility_map(single)[0]), 1e-5f);
  // The CAV's utility is zero where it does not cover the learner's grid.
  const auto outside = maps[0].valid[1].logical_not();
  if (outside.any().item<bool>()) {
    EXPECT_EQ(maps[0].utility[1].masked_select(outside).abs().max().item<float>(), 0.0f);
  }
}

TEST(CpModel, MaskedAgentHasNoEffectAndAKeptOneDoes) {
  torch::manual_seed(2);
  CooperativeModel cp(tiny(), active_fusion());
  cp->eval();
  torch::NoGradGuard ng;
  const auto f = make_frame(3);
  const auto maps = cp->encode({nn::cp_input(f)}, kRange);
  auto none = torch::zeros_like(maps[0].valid);
  const auto masked = cp->fuse(maps, {none});
  // The learner alone (a one-agent frame) through the same model.
  core::Frame alone = f;
  alone.agents.resize(1);
  const auto maps1 = cp->encode({nn::cp_input(alone)}, kRange);
  const auto single = cp->fuse(maps1);
  EXPECT_LT(max_diff(masked.cls, single.cls), 1e-5f);
  // ...which is the single-agent path through the same fusion.
  const auto direct = cp->detector->dense_head->forward(cp->fusion->single(maps1[0].features));
  EXPECT_LT(max_diff(single.cls, direct.cls), 1e-5f);
  // Sharing everything changes the output where the CAV covers the learner's grid.
  const auto all = cp->fuse(maps);
  EXPECT_GT(max_diff(all.cls, single.cls), 1e-4f);
}

TEST(CpModel, GradientsReachTheEncoderThroughTheOtherAgent) {
  torch::manual_seed(3);
  CooperativeModel cp(tiny(), active_fusion());
  cp->train();
  const auto f = make_frame(4);
  const auto maps = cp->encode({nn::cp_input(f)}, kRange, /*with_utility=*/false);
  EXPECT_FALSE(maps[0].utility.defined());
  // Gradient of the output at the cells only the CAV covers flows back through its warp.
  const auto out = cp->fuse(maps);
  out.cls.sum().backward();
  int with_grad = 0, total = 0;
  for (const auto& p : cp->detector->vfe->named_parameters()) {
    ++total;
    with_grad += p.value().grad().defined() && p.value().grad().abs().sum().item<float>() > 0;
  }
  for (const auto& p : cp->detector->backbone_2d->named_parameters()) {
    ++total;
    with_grad += p.value().grad().defined() && p.value().grad().abs().sum().item<float>() > 0;
  }
  EXPECT_EQ(with_grad, total);
  for (const auto& p : cp->fusion->named_parameters()) {
    ASSERT_TRUE(p.value().grad().defined()) << p.key();
  }
}

TEST(CpTrain, AugmentationKeepsAgentsConsistent) {
  auto f = make_frame(5);
  eval::GroundTruthOptions gt;
  gt.visible_to = eval::GroundTruthOptions::VisibleTo::any;
  gt.range = kRange;
  auto s = nn::cp_sample(f, gt);
  ASSERT_EQ(s.boxes.size(), 3u);  // the hidden car counts under `any`
  // A world point seen by both: where the learner has it and where the CAV has it.
  const Eigen::Vector3d pw(9.3, 0.4, 0.9);
  const Eigen::Vector3d pl = f.agents[0].T_world_from_sensor.inverse() * pw;
  const Eigen::Vector3d pa = f.agents[1].T_world_from_sensor.inverse() * pw;
  s.clouds[0].push_back(pl.x(), pl.y(), pl.z(), 0.1f);
  s.clouds[1].push_back(pa.x(), pa.y(), pa.z(), 0.1f);
  nn::AugmentOptions full;
  full.flip_y = true;
  full.rotation_rad = 0.7;
  full.scale_min = 0.9;
  full.scale_max = 1.1;
  nn::AugmentOptions flip_only = full;
  flip_only.rotation_rad = 0.0;
  flip_only.scale_min = flip_only.scale_max = 1.0;
  int flips = 0;
  for (const auto& aug : {full, flip_only}) {
    for (std::uint64_t seed = 0; seed < 8; ++seed) {
      auto t = s;
      std::mt19937_64 rng(seed);
      nn::augment_cooperative(t, aug, rng);
      const auto& cl = t.clouds[0];
      const auto& ca = t.clouds[1];
      const Eigen::Vector3d l_new = cl.point(cl.size() - 1).cast<double>();
      const Eigen::Vector3d a_new = ca.point(ca.size() - 1).cast<double>();
      // What the CAV sees lands, through its new pose, where the learner now sees it.
      EXPECT_LT((t.T_learner_from_agent[1] * a_new - l_new).norm(), 1e-4) << "seed " << seed;
      EXPECT_NEAR(t.T_learner_from_agent[1].linear().determinant(), 1.0, 1e-9);
      // The ground truth moved with the scene: the point on car 0 is still inside its box.
      EXPECT_TRUE(t.boxes[0].contains(l_new)) << "seed " << seed;
      if (aug.rotation_rad == 0.0 && std::abs(l_new.y() + pl.y()) < 1e-4) ++flips;
    }
  }
  EXPECT_GT(flips, 0);  // the flip branch was exercised
  EXPECT_LT(flips, 8);
}

TEST(CpTrain, KeepMasksFollowUtilityAndCoverage) {
  AgentMaps m;
  const int H = 8, W = 10;
  m.features = torch::zeros({3, 4, H, W});
  m.valid = torch::ones({3, H, W}, torch::kBool);
  m.valid[2].slice(1, 0, 5).fill_(false);  // CAV 2 covers only columns 5..9
  m.utility = torch::rand({3, H, W});
  nn::CpTrainOptions o;
  o.keep_min = 0.3;
  o.keep_max = 0.3;
  o.random_cells_prob = 0.0;
  std::mt19937_64 rng(1);
  const auto keep = nn::training_keep_mask(m, o, rng);
  EXPECT_TRUE(keep[0].all().item<bool>());
  EXPECT_EQ(keep[1].sum().item<std::int64_t>(), 24);  // round(0.3·80)
  // The kept cells of CAV 1 are its 24 most useful ones.
  const auto kept_min = m.utility[1].masked_select(keep[1]).min().item<float>();
  const auto dropped_max = m.utility[1].masked_select(keep[1].logical_not()).max().item<float>();
  EXPECT_GT(kept_min, dropped_max);
  // Never outside coverage.
  EXPECT_FALSE(keep[2].logical_and(m.valid[2].logical_not()).any().item<bool>());
  EXPECT_EQ(keep[2].sum().item<std::int64_t>(), 24);
  // Fraction 0: nothing from the CAVs.
  o.keep_min = o.keep_max = 0.0;
  const auto none = nn::training_keep_mask(m, o, rng);
  EXPECT_EQ(none.slice(0, 1).sum().item<std::int64_t>(), 0);
  o.keep_min = 1.2;
  EXPECT_THROW(nn::validate(o), ConfigError);
}

TEST(CpModel, CheckpointRoundTripAndWrongKinds) {
  torch::manual_seed(4);
  CooperativeModel cp(tiny(), active_fusion());
  cp->eval();
  const auto path = temp_path("cp.ckpt");
  nn::save_cp_checkpoint(path, cp);
  EXPECT_EQ(nn::checkpoint_kind(path), "lde-cp");
  auto loaded = nn::load_cp_checkpoint(path);
  EXPECT_EQ(loaded.fusion.heads, 4);
  torch::NoGradGuard ng;
  const auto f = make_frame(6);
  const auto a = cp->fuse(cp->encode({nn::cp_input(f)}, kRange));
  const auto b = loaded.model->fuse(loaded.model->encode({nn::cp_input(f)}, kRange));
  EXPECT_EQ(max_diff(a.cls, b.cls), 0.0f);
  // A single-agent checkpoint is not a CP model, but can initialise one (shared weights).
  nn::PointPillars single(tiny());
  const auto single_path = temp_path("single.ckpt");
  nn::save_checkpoint(single_path, single);
  EXPECT_THROW((void)nn::load_cp_checkpoint(single_path), DataError);
  auto init = nn::initial_cp_model(single_path.string(), tiny(), nn::FusionOptions{});
  EXPECT_EQ(max_diff(init->detector->dense_head->conv_cls->weight, single->dense_head->conv_cls->weight), 0.0f);
  // Its fresh fusion comes from the profile's seed, whatever LibTorch's generator held before (it
  // starts from a random seed in every process: two train-cp runs once began from other weights).
  torch::manual_seed(11);
  const auto init_a = nn::initial_cp_model(single_path.string(), tiny(), active_fusion());
  torch::manual_seed(12);
  (void)torch::rand({7});
  const auto init_b = nn::initial_cp_model(single_path.string(), tiny(), active_fusion());
  const auto pa = init_a->fusion->parameters(), pb = init_b->fusion->parameters();
  ASSERT_FALSE(pa.empty());
  for (std::size_t i = 0; i < pa.size(); ++i) EXPECT_TRUE(torch::equal(pa[i], pb[i])) << "fusion parameter " << i;
  // Corrupt / truncated files.
  const auto bad = temp_path("bad.ckpt");
  {
    std::ifstream in(path, std::ios::binary);
    std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    std::ofstream out(bad, std::ios::binary);
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size() / 2));
  }
  EXPECT_THROW((void)nn::load_cp_checkpoint(bad), DataError);
  EXPECT_THROW((void)nn::load_cp_checkpoint(temp_path("missing.ckpt")), IoError);
  // Another architecture.
  auto other = tiny();
  other.pfn.out_channels = 8;
  EXPECT_THROW((void)nn::load_cp_checkpoint(path, &other), DataError);
}

TEST(CpModel, LateFusionMovesBoxesAndSuppressesDuplicates) {
  const auto T = core::make_pose(10.0, 0.0, 0.0, 0, 0, std::numbers::pi / 2);
  nn::DetectedBox own{core::Box3D{5.0, 1.0, -1.0, 4.0, 1.8, 1.5, 0.1}, 0.9f, 0};
  // The CAV sees the same car: learner (5, 1) = T·(1, 5) with T = (10, 0, yaw 90°).
  nn::DetectedBox same{core::Box3D{1.0, 5.0, -1.0, 4.0, 1.8, 1.5, 0.1 - std::numbers::pi / 2}, 0.7f, 0};
  nn::DetectedBox other{core::Box3D{-3.0, -2.0, -1.0, 4.0, 1.8, 1.5, 0.0}, 0.8f, 0};  // learner (12, −3)
  nn::DetectedBox far{core::Box3D{-50.0, 0.0, -1.0, 4.0, 1.8, 1.5, 0.0}, 0.95f, 0};  // learner (10, −50)
  const auto out = nn::late_fusion({{own}, {same, other, far}},
                                   {Eigen::Isometry3d::Identity(), T}, kRange, nn::LateFusionOptions{});
  ASSERT_EQ(out.size(), 2u);
  EXPECT_FLOAT_EQ(out[0].score, 0.9f);
  EXPECT_NEAR(out[1].box.x, 12.0, 1e-9);
  EXPECT_NEAR(out[1].box.y, -3.0, 1e-9);
  EXPECT_NEAR(out[1].box.yaw, std::numbers::pi / 2, 1e-9);
  EXPECT_THROW((void)nn::late_fusion({{own}}, {}, kRange, {}), UsageError);
}

TEST(CpTrain, PartialSharingRunSavesResumesAndDetects) {
  torch::manual_seed(6);
  SyntheticDataset data(4);
  auto config = tiny();
  config.train.batch_size = 2;
  nn::CpTrainOptions o;
  o.fusion = active_fusion();
  nn::TrainRunOptions run;
  run.epochs = 2;
  run.out = temp_path("train_cp.ckpt");
  run.show_progress = false;
  std::filesystem::remove(run.out);
  const auto r = nn::train_cp(data, "train", config, o, run);
  ASSERT_EQ(r.losses.size(), 4u);
  for (double l : r.losses) EXPECT_TRUE(std::isfinite(l));
  auto ck = nn::load_cp_checkpoint(run.out);
  ASSERT_TRUE(ck.state.has_value());
  EXPECT_EQ(ck.state->epoch, 2);
  EXPECT_EQ(ck.state->step, 4);
  // One more epoch from the checkpoint.
  run.epochs = 3;
  run.resume = true;
  const auto r2 = nn::train_cp(data, "train", config, o, run);
  EXPECT_EQ(r2.losses.size(), 2u);
  EXPECT_EQ(nn::load_cp_checkpoint(run.out).state->step, 6);
  // Detection with the trained model runs and stays in range.
  nn::CpDetector det(nn::load_cp_checkpoint(run.out).model);
  const auto set = nn::detect_frames_cp(det, data, {0, 1}, nullptr, /*show_progress=*/false);
  ASSERT_EQ(set.frames.size(), 2u);
  for (const auto& fr : set.frames) {
    for (const auto& b : fr.boxes) EXPECT_TRUE(kRange.contains(b.box.x, b.box.y));
  }
  // Resuming with another architecture is a clear error.
  auto other = config;
  other.pfn.out_channels = 8;
  EXPECT_THROW((void)nn::train_cp(data, "train", other, o, run), DataError);
  std::filesystem::remove(run.out);
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// The feature-sharing planner between encode() and fuse() (lde/nn/cp_sharing.hpp).

namespace {

nn::FeatureSharing planner(const std::string& policy, double budget_ms,
                           comm::FeatureDtype dtype = comm::FeatureDtype::fp32) {
  comm::SharingOptions so;
  so.policy = policy;
  so.budget_ms = budget_ms;
  so.dtype = dtype;
  return nn::FeatureSharing(so, comm::ChannelOptions{});
}

}  // namespace

TEST(CpSharing, ZeroBudgetSendsNothingAndEqualsTheLearnerAlone) {
  torch::manual_seed(4);
  nn::CpDetector det(CooperativeModel(tiny(), active_fusion()));
  const auto f = make_frame(5, 3);
  auto sharing = planner("greedy", 0.0);
  torch::NoGradGuard ng;
  auto encoded = det.model()->encode({nn::cp_input(f)}, kRange);
  AgentMaps& maps = encoded[0];
  const torch::Tensor keep = sharing(f, maps);
  ASSERT_EQ(keep.sizes(), maps.valid.sizes());
  EXPECT_TRUE(keep[0].all().item<bool>());
  EXPECT_EQ(keep.slice(0, 1).sum().item<std::int64_t>(), 0);
  const auto& rec = sharing.last_record();
  EXPECT_EQ(rec["policy"], "greedy");
  EXPECT_EQ(rec["cells_sent"].get<int>(), 0);
  EXPECT_EQ(rec["packet_bytes"].get<int>(), 0);
  ASSERT_EQ(rec["cavs"].size(), 2u);
  EXPECT_EQ(rec["cavs"][0]["agent"].get<int>(), 11);
  EXPECT_GT(rec["cavs"][0]["rate_mbps"].get<double>(), 0.0);
  // Detecting through the planner = detecting the learner alone.
  core::Frame alone = f;
  alone.agents.resize(1);
  const auto a = det.detect(f, kRange, sharing.hook());
  const auto b = det.detect(alone, kRange);
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i) EXPECT_NEAR(a[i].score, b[i].score, 1e-5);
}

TEST(CpSharing, FullSendsEveryPositiveGapCellOnceAndFp32IsExact) {
  torch::manual_seed(4);
  nn::CpDetector det(CooperativeModel(tiny(), active_fusion()));
  const auto f = make_frame(6, 3);
  auto sharing = planner("full", std::numeric_limits<double>::infinity());
  torch::NoGradGuard ng;
  auto encoded = det.model()->encode({nn::cp_input(f)}, kRange);
  AgentMaps& maps = encoded[0];
  const torch::Tensor original = maps.features.clone();
  const torch::Tensor keep = sharing(f, maps);
  // Each grid cell from at most one CAV; only where the CAV covers the learner's grid.
  EXPECT_LE(keep.slice(0, 1).to(torch::kInt).sum(0).max().item<int>(), 1);
  EXPECT_FALSE(keep.slice(0, 1).logical_and(maps.valid.slice(0, 1).logical_not()).any().item<bool>());
  EXPECT_GT(keep.slice(0, 1).sum().item<std::int64_t>(), 0);
  // What the learner holds: the CAV's features where kept (exactly, fp32), zeros elsewhere.
  const auto k = keep.unsqueeze(1).to(torch::kFloat32);
  EXPECT_EQ(max_diff(maps.features.slice(0, 1), (original * k).slice(0, 1)), 0.0f);
  EXPECT_EQ(max_diff(maps.features[0], original[0]), 0.0f);
  const auto& rec = sharing.last_record();
  EXPECT_TRUE(rec["budget_ms"].is_null());
  EXPECT_NEAR(rec["utility_captured"].get<double>(), rec["utility_available"].get<double>(), 1e-9);
  EXPECT_GT(rec["packet_bytes"].get<double>(), 0.0);
}

TEST(CpSharing, LpBoundIsRecordedAndBoundsTheGreedy) {
  torch::manual_seed(4);
  nn::CpDetector det(CooperativeModel(tiny(), active_fusion()));
  const auto f = make_frame(6, 3);
  comm::SharingOptions so;
  so.budget_ms = 0.5;  // binds: a small part of what `full` sends
  nn::FeatureSharing sharing(so, comm::ChannelOptions{}, /*lp_bound=*/true);
  torch::NoGradGuard ng;
  auto encoded = det.model()->encode({nn::cp_input(f)}, kRange);
  (void)sharing(f, encoded[0]);
  const auto& rec = sharing.last_record();
  ASSERT_TRUE(rec.contains("utility_lp_bound"));
  const double bound = rec["utility_lp_bound"].get<double>(), got = rec["utility_captured"].get<double>();
  EXPECT_GT(got, 0.0);
  EXPECT_GE(bound, got - 1e-9);
  EXPECT_LT(got, rec["utility_available"].get<double>());
}

TEST(CpSharing, Fp16FeaturesAreRoundedOnTheWire) {
  torch::manual_seed(4);
  nn::CpDetector det(CooperativeModel(tiny(), active_fusion()));
  const auto f = make_frame(6, 2);
  auto sharing = planner("full", std::numeric_limits<double>::infinity(), comm::FeatureDtype::fp16);
  torch::NoGradGuard ng;
  auto encoded = det.model()->encode({nn::cp_input(f)}, kRange);
  AgentMaps& maps = encoded[0];
  const torch::Tensor original = maps.features.clone();
  const torch::Tensor keep = sharing(f, maps);
  const auto k = keep.unsqueeze(1).to(torch::kFloat32);
  const auto expected = (original * k).slice(0, 1);
  const auto got = maps.features.slice(0, 1);
  const float err = max_diff(got, expected);
  EXPECT_GT(err, 0.0f);  // rounded...
  EXPECT_LE(err, 1e-3f * std::max(1.0f, original.abs().max().item<float>()));  // ...to fp16
}

TEST(CpSharing, DetectFramesRecordsEveryFrame) {
  torch::manual_seed(4);
  nn::CpDetector det(CooperativeModel(tiny(), active_fusion()));
  SyntheticDataset ds(3);
  auto sharing = planner("where2comm", 100.0);
  const auto set = nn::detect_frames_cp(det, ds, {0, 1, 2}, sharing, false);
  ASSERT_EQ(set.frames.size(), 3u);
  EXPECT_EQ(set.extra["share"], "where2comm");
  EXPECT_EQ(set.extra["sharing"]["budget_ms"].get<double>(), 100.0);
  for (const auto& fr : set.frames) {
    ASSERT_TRUE(fr.extra.contains("sharing"));
    EXPECT_LE(fr.extra["sharing"]["latency_ms"].get<double>(), 100.0);
    EXPECT_EQ(fr.extra["sharing"]["cavs"].size(), 1u);
  }
}

namespace {

/// BN running statistics as the exact average over `frames` (momentum = None, train mode, no
/// gradients): a short training at momentum 0.01 leaves them far from the trained weights' (the
/// same step as Training.LearningWorksTinyOverfitsToHighAp).
void recompute_bn(CooperativeModel& cp, const std::vector<core::Frame>& frames) {
  torch::NoGradGuard ng;
  ASSERT_GT(nn::reset_batchnorm_to_cumulative(*cp), 0);
  cp->train();
  for (const auto& f : frames) (void)cp->encode({nn::cp_input(f)}, kRange, /*with_utility=*/false);
  cp->eval();
}

/// The best BEV IoU of a detection with `target` and that detection's score.
std::pair<double, double> best_match(const std::vector<nn::DetectedBox>& boxes, const core::Box3D& target) {
  std::pair<double, double> best{0.0, 0.0};
  for (const auto& d : boxes) {
    const double iou = core::bev_iou(d.box, target);
    if (iou > best.first) best = {iou, d.score};
  }
  return best;
}

}  // namespace

// The CP model must really see more than the learner. Two training frames share the learner's
// scan point for point; in one the CAV sees a car the learner has no point on, in the other that
// car is absent. No function of the learner's view alone can tell them apart, so finding the car in
// the first and nothing there in the second is only possible through the CAV's features.
class TwinDataset : public SyntheticDataset {
 public:
  TwinDataset() : SyntheticDataset(2) {}
  core::Frame frame(std::size_t i) const override {
    core::Frame f = make_frame(100, 2, /*hidden_car=*/i == 0);
    f.index = static_cast<int>(i);
    return f;
  }
};

TEST(CpTrain, LearnsACarOnlyTheOtherAgentSees) {
  nn::set_torch_threads(0);
  torch::manual_seed(7);
  TwinDataset data;
  auto config = tiny();
  config.train.augment.enabled = false;
  config.train.batch_size = 2;
  config.train.lr = 0.003;
  config.train.checkpoint_every_steps = 100000;
  nn::CpTrainOptions o;
  o.keep_min = o.keep_max = 1.0;  // share everything: this test is about fusion, not sparsity
  nn::TrainRunOptions run;
  run.epochs = 150;
  run.out = temp_path("learn_cp.ckpt");
  run.show_progress = false;
  std::filesystem::remove(run.out);
  const auto r = nn::train_cp(data, "train", config, o, run);
  ASSERT_EQ(r.losses.size(), 150u);
  EXPECT_LT(r.losses.back(), 0.3 * r.losses.front());

  auto model = nn::load_cp_checkpoint(run.out).model;
  const std::vector<core::Frame> frames{data.frame(0), data.frame(1)};
  ASSERT_TRUE(frames[0].learner().cloud.size() == frames[1].learner().cloud.size() &&
              std::equal(frames[0].learner().cloud.data(),
                         frames[0].learner().cloud.data() + 4 * frames[0].learner().cloud.size(),
                         frames[1].learner().cloud.data()));
  recompute_bn(model, frames);
  nn::CpDetector det(model);
  const core::Frame& with = frames[0];
  const core::Box3D hidden =
      with.objects[2].box_world.transformed(with.learner().T_world_from_sensor.inverse());
  ASSERT_TRUE(kRange.contains(hidden.x, hidden.y));
  const auto [iou, score] = best_match(det.detect(with, kRange), hidden);
  EXPECT_GE(iou, 0.5);
  EXPECT_GE(score, 0.5);
  const auto [iou_absent, score_absent] = best_match(det.detect(frames[1], kRange), hidden);
  EXPECT_TRUE(iou_absent < 0.3 || score_absent < 0.3) << "IoU " << iou_absent << " score " << score_absent;
  // The cars the learner sees are found in both.
  for (const auto& f : frames) {
    const core::Box3D seen = f.objects[0].box_world.transformed(f.learner().T_world_from_sensor.inverse());
    EXPECT_GE(best_match(det.detect(f, kRange), seen).first, 0.5) << f.index;
  }
  std::filesystem::remove(run.out);
}
