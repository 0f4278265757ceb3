// The adaptation module (docs/methods.md): methods, the curriculum's label selection, per-box
// weights and ignored boxes in the loss, AdaBN, the label cache, fine-tuning end to end and resume,
// on the tiny profile with small simulated domains.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "lde/adapt/adapt.hpp"
#include "lde/adapt/labels.hpp"
#include "lde/adapt/method.hpp"
#include "lde/core/digest.hpp"
#include "lde/core/error.hpp"
#include "lde/nn/batchnorm.hpp"
#include "lde/nn/checkpoint.hpp"
#include "lde/nn/detector.hpp"
#include "lde/nn/pillars.hpp"
#include "lde/nn/tensor.hpp"
#include "lde/nn/train.hpp"
#include "lde/sim/sim_dataset.hpp"

namespace {

namespace fs = std::filesystem;
using lde::adapt::Label;
using lde::core::Box3D;

fs::path temp_dir(const std::string& name) {
  const fs::path d =
      fs::temp_directory_path() / ("lde_test_adapt_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

lde::nn::DetectorConfig tiny() {
  return lde::nn::load_config(fs::path(LDE_SOURCE_DIR) / "configs" / "profiles" / "tiny.yaml");
}

/// A small simulated domain: 10 sequences of 2 frames (16 train, 2 val, 2 test frames).
const lde::sim::SimDataset& domain(const std::string& preset) {
  static std::map<std::string, std::unique_ptr<lde::sim::SimDataset>> cache;
  auto& d = cache[preset];
  if (!d) {
    lde::sim::SimOptions o = lde::sim::default_options(preset, 3);
    o.sequences = 10;
    o.frames_per_sequence = 2;
    o.threads = 1;
    d = std::make_unique<lde::sim::SimDataset>(o);
  }
  return *d;
}

/// A tiny detector trained briefly on the small source domain (the "pretrained" learner).
const fs::path& source_model() {
  static const fs::path path = [] {
    lde::nn::set_torch_threads(1);
    const fs::path dir = temp_dir("source");
    auto c = tiny();
    c.train.lr = 0.003;
    const auto& src = domain("source");
    lde::eval::GroundTruthOptions gt;
    gt.range = src.info().bev_range;
    const lde::nn::DatasetSamples samples(src, "train", 0, gt);
    lde::nn::TrainRunOptions ro;
    ro.epochs = 6;
    ro.out = dir / "source.pt";
    ro.range = gt.range;
    ro.show_progress = false;
    (void)lde::nn::train_detector(samples, c, ro);
    return ro.out;
  }();
  return path;
}

const lde::adapt::AdaptMethod& method(const char* name) {
  return lde::adapt::method_from_string(name);
}

TEST(Registry, NamesRoundTripInTableOrderAndUnknownIsAUsageError) {
  std::vector<std::string> names;
  for (const auto* m : lde::adapt::all_methods()) {
    EXPECT_EQ(&lde::adapt::method_from_string(m->name()), m);
    EXPECT_FALSE(m->summary().empty()) << m->name();
    names.emplace_back(m->name());
  }
  EXPECT_EQ(names,
            (std::vector<std::string>{"pretrained", "adabn", "st", "st-once", "sn", "cpd", "dota",
                                      "cp4adaptation", "lde", "lde-full", "upper-bound"}));
  EXPECT_THROW(lde::adapt::method_from_string("lde_full"), lde::UsageError);
  EXPECT_EQ(lde::adapt::find_method("nothing"), nullptr);
  try {
    (void)lde::adapt::method_from_string("x");
  } catch (const lde::UsageError& e) {
    EXPECT_NE(std::string(e.what()).find("known: pretrained, adabn, st, st-once"),
              std::string::npos)
        << e.what();
  }
}

TEST(Registry, TraitsSayWhatEachMethodNeeds) {
  using Role = lde::adapt::MethodTraits::Role;
  EXPECT_TRUE(method("cp4adaptation").traits().cp_model);
  EXPECT_FALSE(method("st").traits().cp_model);
  EXPECT_TRUE(method("st").traits().learner_model && method("dota").traits().learner_model);
  EXPECT_FALSE(method("adabn").traits().fine_tunes);
  EXPECT_FALSE(method("sn").traits().target_labels);
  EXPECT_TRUE(method("sn").traits().source_data);
  EXPECT_TRUE(method("lde").traits().curriculum && method("lde-full").traits().curriculum);
  EXPECT_FALSE(method("cp4adaptation").traits().curriculum);
  EXPECT_EQ(method("pretrained").traits().role, Role::lower);
  EXPECT_EQ(method("upper-bound").traits().role, Role::upper);
  EXPECT_EQ(method("lde-full").traits().role, Role::ours);
  lde::adapt::LabelOptions o;
  EXPECT_EQ(lde::adapt::effective_sharing(method("lde"), o), "greedy");
  EXPECT_EQ(lde::adapt::effective_sharing(method("lde-full"), o), "all");
  EXPECT_EQ(lde::adapt::effective_sharing(method("cp4adaptation"), o), "where2comm");
  EXPECT_TRUE(lde::adapt::effective_fov_filter(method("lde"), o));
  EXPECT_FALSE(lde::adapt::effective_fov_filter(method("cp4adaptation"), o));
  o.sharing = "random";
  o.fov_filter = true;
  EXPECT_EQ(lde::adapt::effective_sharing(method("lde"), o), "random");
  EXPECT_TRUE(lde::adapt::effective_fov_filter(method("cp4adaptation"), o));
}

TEST(Curriculum, PaperScheduleByEpoch) {
  const auto s = lde::adapt::paper_curriculum();
  const double expected[] = {0.75, 0.75, 0.75, 0.5, 0.5, 0.5, 0.5, 0.25, 0.25, 0.25};
  for (int e = 0; e < 10; ++e) EXPECT_DOUBLE_EQ(lde::adapt::curriculum_tau(s, e), expected[e]) << e;
  EXPECT_DOUBLE_EQ(lde::adapt::curriculum_tau(s, 14), 0.25);  // beyond the schedule: the last τ
  EXPECT_THROW(lde::adapt::curriculum_tau({}, 0), lde::UsageError);
}

TEST(Curriculum, SelectsExactlyTheLabelsAboveTau) {
  std::vector<Label> labels;
  const float scores[] = {0.9f, 0.75f, 0.7499f, 0.5f, 0.3f, 0.25f, 0.1f};
  for (int i = 0; i < 7; ++i)
    labels.push_back(Label{Box3D{double(i) * 10, 0, -1, 4, 2, 1.5, 0.3}, scores[i]});
  labels.push_back(Label{Box3D{80, 0, -1, 4, 2, 1.5, 0.3}, 0.95f, 1.0f, /*ignore=*/true});
  for (double tau : {0.75, 0.5, 0.25}) {
    const auto sel = lde::adapt::select_labels(labels, tau, /*ignore_below=*/true);
    std::size_t expected = 0;
    for (float s : scores) expected += s >= tau;
    ASSERT_EQ(sel.boxes.size(), expected) << tau;
    for (const auto& b : sel.boxes) EXPECT_GE(scores[static_cast<int>(b.x / 10)], tau);
    EXPECT_EQ(sel.ignored.size(), labels.size() - expected);  // below τ and the flagged one
    EXPECT_TRUE(sel.weights.empty());                         // all weights 1
    const auto dropped = lde::adapt::select_labels(labels, tau, /*ignore_below=*/false);
    EXPECT_EQ(dropped.boxes.size(), expected);
    EXPECT_EQ(dropped.ignored.size(), 1u);  // only the flagged label
  }
  labels[0].weight = 0.4f;
  const auto w = lde::adapt::select_labels(labels, 0.75, true);
  ASSERT_EQ(w.weights.size(), w.boxes.size());
  EXPECT_FLOAT_EQ(w.weights[0], 0.4f);
  EXPECT_FLOAT_EQ(w.weights[1], 1.0f);
}

// --- the loss: ignored boxes, weights, matched_gt ------------------------------------------------

struct HeadFixture {
  lde::nn::DetectorConfig c = tiny();
  lde::core::BevRange range{-25.6, 25.6, -25.6, 25.6};
  lde::nn::Anchors anchors = lde::nn::make_anchors(lde::nn::pillar_grid(range, c), c);
  lde::nn::HeadOutput out;
  HeadFixture() {
    torch::manual_seed(5);
    const auto K = anchors.size();
    out.cls = torch::randn({1, K, 1});
    out.box = torch::randn({1, K, 7}) * 0.1;
    out.dir = torch::randn({1, K, 2});
  }
  lde::nn::LossBreakdown loss(const lde::nn::AnchorTargets& t) const {
    std::vector<lde::nn::AnchorTargets> v{t};
    return lde::nn::detection_loss(out, lde::nn::stack_targets(v), c.loss);
  }
};

TEST(AdaptLoss, IgnoredBoxesGiveNoClassLoss) {
  HeadFixture f;
  const Box3D car{3.2, -4.8, -1.0, 3.9, 1.6, 1.56, 0.0};  // on an anchor: positives exist
  const std::vector<Box3D> none, ignored{car};
  const auto t = lde::nn::assign_targets(f.anchors, none, ignored, f.c);
  EXPECT_EQ(t.num_positive, 0);
  const auto near = (t.labels == -1).nonzero().squeeze(1);
  ASSERT_GT(near.size(0), 0);
  EXPECT_EQ(t.weights.index_select(0, near).abs().sum().item<float>(), 0.0f);
  // Whatever the network says around the ignored box (here: confidently "background"), the loss
  // does not change.
  const double before = f.loss(t).cls.item<double>();
  f.out.cls.index_put_({0, near}, -30.0);
  EXPECT_NEAR(f.loss(t).cls.item<double>(), before, 1e-9);
  // As a target instead, the same logits cost a lot.
  const std::vector<Box3D> target{car};
  EXPECT_GT(f.loss(lde::nn::assign_targets(f.anchors, target, none, f.c)).cls.item<double>(),
            before + 1.0);
}

TEST(AdaptLoss, BoxWeightsScaleThePositivesLossAndMatchedGtIndexesTheInput) {
  HeadFixture f;
  const Box3D bad{0, 0, 0, -1, 1, 1, 0};  // skipped by the assigner (non-positive size)
  const Box3D car{3.2, -4.8, -1.0, 3.9, 1.6, 1.56, 0.0};
  const std::vector<Box3D> boxes{bad, car}, none;
  const std::vector<float> one{1.0f, 1.0f}, half{1.0f, 0.5f};
  const auto t1 = lde::nn::assign_targets(f.anchors, boxes, none, f.c, one);
  const auto th = lde::nn::assign_targets(f.anchors, boxes, none, f.c, half);
  ASSERT_GT(t1.num_positive, 0);
  const auto pos = (t1.labels == 1).nonzero().squeeze(1);
  // matched_gt refers to `boxes` as given (index 1), not to the usable subset (index 0).
  EXPECT_TRUE((t1.matched_gt.index_select(0, pos) == 1).all().item<bool>());
  EXPECT_NEAR(f.loss(th).box.item<double>(), 0.5 * f.loss(t1).box.item<double>(), 1e-6);
  EXPECT_NEAR(f.loss(th).dir.item<double>(), 0.5 * f.loss(t1).dir.item<double>(), 1e-6);
  // Unweighted targets are the weight-1 case exactly.
  const auto tn = lde::nn::assign_targets(f.anchors, boxes, none, f.c);
  EXPECT_EQ(f.loss(tn).total.item<double>(), f.loss(t1).total.item<double>());
  const std::vector<float> wrong{1.0f};
  EXPECT_THROW(lde::nn::assign_targets(f.anchors, boxes, none, f.c, wrong), lde::UsageError);
}

// --- AdaBN -------------------------------------------------------------------------------------

TEST(AdaBN, CumulativeRunningMeanIsTheExactMean) {
  torch::manual_seed(1);
  torch::nn::BatchNorm1d bn(3);
  torch::nn::Sequential seq(bn);
  ASSERT_EQ(lde::nn::reset_batchnorm_to_cumulative(*seq), 1);
  seq->train();
  std::vector<torch::Tensor> batches;
  torch::NoGradGuard ng;
  for (int i = 0; i < 5; ++i) {
    batches.push_back(torch::randn({8, 3}) * (i + 1) + 0.7 * i);
    (void)seq->forward(batches.back());
  }
  const auto exact = torch::cat(batches).mean(0);
  EXPECT_TRUE(torch::allclose(bn->running_mean, exact, 1e-5, 1e-6)) << bn->running_mean << exact;
}

TEST(AdaBN, ChangesOnlyBatchNormStatistics) {
  lde::nn::set_torch_threads(1);
  const fs::path dir = temp_dir("adabn");
  lde::adapt::AdaptInputs in;
  in.target = &domain("v2xsim");
  in.target_name = "sim:v2xsim (small)";
  in.model = source_model();
  in.out = dir / "adabn.pt";
  lde::adapt::AdaptOptions o;
  o.show_progress = false;
  o.limit = 6;
  const auto r = lde::adapt::adapt_detector(method("adabn"), in, o);
  ASSERT_EQ(r.history.size(), 1u);
  auto before = lde::nn::load_checkpoint(in.model).model;
  auto after = lde::nn::load_checkpoint(in.out).model;
  const auto pb = before->named_parameters(), pa = after->named_parameters();
  for (const auto& kv : pb) EXPECT_TRUE(torch::equal(kv.value(), pa[kv.key()])) << kv.key();
  int changed = 0;
  const auto bb = before->named_buffers(), ba = after->named_buffers();
  for (const auto& kv : bb) {
    if (kv.key().find("running_mean") != std::string::npos)
      changed += !torch::equal(kv.value(), ba[kv.key()]);
  }
  EXPECT_GT(changed, 0);
  fs::remove_all(dir);
}

// --- labels and their cache ------------------------------------------------------------------

TEST(Labels, FileRoundTripKeepsWeightsIgnoreAndProvenance) {
  const fs::path dir = temp_dir("roundtrip");
  lde::adapt::LabelSet s;
  s.provenance = {{"method", "cpd"}, {"input", {{"data", "sim:v2xsim"}, {"split", "train"}}}};
  s.frames.push_back({"s0",
                      3,
                      {Label{Box3D{1, 2, -1, 4, 2, 1.5, 0.2}, 0.8f, 0.3f, false},
                       Label{Box3D{9, 2, -1, 4, 2, 1.5, 0.2}, 0.4f, 1.0f, true}}});
  lde::adapt::write_label_set(s, dir / "l.json");
  const auto r = lde::adapt::read_label_set(dir / "l.json");
  ASSERT_EQ(r.size(), 2u);
  EXPECT_FLOAT_EQ(r.frames[0].labels[0].weight, 0.3f);
  EXPECT_TRUE(r.frames[0].labels[1].ignore);
  EXPECT_EQ(r.provenance["method"], "cpd");
  EXPECT_NO_THROW(lde::adapt::check_labels_match(r, "l.json", "sim:v2xsim", "adaptation"));
  EXPECT_THROW(lde::adapt::check_labels_match(r, "l.json", "sim:dair", "train"), lde::DataError);
  EXPECT_THROW(lde::adapt::check_labels_match(r, "l.json", "sim:v2xsim", "val"), lde::DataError);
  // A detections file without provenance is not a label file.
  lde::io::write_detections(lde::io::DetectionSet{}, dir / "plain.json");
  EXPECT_THROW(lde::adapt::read_label_set(dir / "plain.json"), lde::DataError);
  fs::remove_all(dir);
}

TEST(Labels, CacheIsReusedForTheSameModelAndInvalidatedByAnother) {
  lde::nn::set_torch_threads(1);
  const fs::path dir = temp_dir("cache");
  const lde::adapt::LabelCache cache(dir / "cache");
  lde::adapt::LabelInputs in;
  in.dataset = &domain("v2xsim");
  in.data_name = "sim:v2xsim:3 (small)";
  in.limit = 4;
  in.model = dir / "m.pt";
  in.show_progress = false;
  fs::copy_file(source_model(), in.model);
  lde::adapt::LabelOptions o;
  o.st_ignore = 0.0;  // keep every prediction: the count is the detections'
  const auto first = lde::adapt::make_labels(method("st"), in, o, &cache);
  std::vector<fs::path> entries;
  for (const auto& e : fs::recursive_directory_iterator(dir / "cache")) {
    if (e.is_regular_file()) entries.push_back(e.path());
  }
  ASSERT_EQ(entries.size(), 1u);
  // Mark the cached entry: a second call with other label options (a "schedule" change) reads it.
  auto cached = lde::io::read_detections(entries[0]);
  cached.frames.at(0).boxes.clear();
  lde::io::write_detections(cached, entries[0]);
  lde::adapt::LabelOptions other = o;
  other.st_positive = 0.9;
  const auto second = lde::adapt::make_labels(method("st"), in, other, &cache);
  EXPECT_EQ(second.frames.at(0).labels.size(), 0u);
  // Another model (one more training epoch) is another key: recomputed, not the marked entry.
  {
    auto c = tiny();
    lde::eval::GroundTruthOptions gt;
    gt.range = domain("source").info().bev_range;
    const lde::nn::DatasetSamples samples(domain("source"), "train", 2, gt);
    lde::nn::TrainRunOptions ro;
    ro.epochs = 1;
    ro.out = dir / "m2.pt";
    ro.range = gt.range;
    ro.show_progress = false;
    (void)lde::nn::train_detector(samples, c, ro, lde::nn::load_checkpoint(in.model).model);
    fs::copy_file(ro.out, in.model, fs::copy_options::overwrite_existing);
  }
  const auto third = lde::adapt::make_labels(method("st"), in, o, &cache);
  std::size_t n = 0;
  for (const auto& e : fs::recursive_directory_iterator(dir / "cache")) n += e.is_regular_file();
  EXPECT_EQ(n, 2u);
  EXPECT_EQ(third.provenance["model"]["fnv1a64"].get<std::string>().size(), 16u);
  EXPECT_NE(third.provenance["model"]["fnv1a64"], first.provenance["model"]["fnv1a64"]);
  fs::remove_all(dir);
}

TEST(Labels, CpMethodsNeedACpModel) {
  lde::adapt::LabelInputs in;
  in.dataset = &domain("v2xsim");
  in.data_name = "x";
  in.model = source_model();
  for (const char* m : {"lde", "lde-full", "cp4adaptation"}) {
    EXPECT_THROW(lde::adapt::make_labels(method(m), in, {}), lde::UsageError);
  }
  EXPECT_THROW(lde::adapt::make_labels(method("pretrained"), in, {}), lde::UsageError);
  lde::adapt::LabelOptions bad;
  bad.score_threshold = 1.5;
  EXPECT_THROW(lde::adapt::make_labels(method("upper-bound"), in, bad), lde::ConfigError);
}

// --- fine-tuning -------------------------------------------------------------------------------

lde::adapt::AdaptOptions small_run() {
  lde::adapt::AdaptOptions o;
  o.show_progress = false;
  o.epochs = 4;
  o.lr = 3e-3;
  o.val_split = "train";  // tiny data: the curve is measured on the adapted frames themselves
  o.val_limit = 8;
  o.limit = 8;
  o.augment = false;
  return o;
}

TEST(Adapt, UpperBoundBeatsPretrainedOnTinyData) {
  lde::nn::set_torch_threads(1);
  const fs::path dir = temp_dir("ub");
  lde::adapt::LabelInputs li;
  li.dataset = &domain("v2xsim");
  li.data_name = "sim:v2xsim (small)";
  li.limit = 8;
  const auto gt = lde::adapt::make_labels(method("upper-bound"), li, {});
  ASSERT_GT(gt.size(), 20u);
  lde::adapt::AdaptInputs in;
  in.target = li.dataset;
  in.target_name = li.data_name;
  in.model = source_model();
  in.labels = &gt;
  in.out = dir / "pre.pt";
  const auto pre = lde::adapt::adapt_detector(method("pretrained"), in, small_run());
  in.out = dir / "ub.pt";
  auto o = small_run();
  o.epochs =
      25;  // 200 steps: BN statistics (momentum 0.01) must move too before eval mode is right
  o.batch_size = 1;
  const auto ub = lde::adapt::adapt_detector(method("upper-bound"), in, o);
  ASSERT_EQ(ub.history.size(), 25u);
  const double ap_pre = pre.history.back().val["ap30"].get<double>();
  const double ap_ub = ub.history.back().val["ap30"].get<double>();
  EXPECT_GT(ap_ub, ap_pre + 0.05) << "pretrained " << ap_pre << ", upper bound " << ap_ub;
  EXPECT_LT(ub.history.back().mean_loss, ub.history.front().mean_loss);
  EXPECT_EQ(ub.history.front().labels_used, gt.size());
  // The record is on disk beside the checkpoint.
  const auto rec = nlohmann::json::parse(std::ifstream(dir / "ub.json"));
  EXPECT_EQ(rec["method"], "upper-bound");
  EXPECT_EQ(rec["history"].size(), 25u);
  EXPECT_TRUE(rec["finished"].get<bool>());
  fs::remove_all(dir);
}

TEST(Adapt, ResumedRunEndsWithTheSameWeights) {
  lde::nn::set_torch_threads(1);
  const fs::path dir = temp_dir("resume");
  lde::adapt::LabelInputs li;
  li.dataset = &domain("v2xsim");
  li.data_name = "sim:v2xsim (small)";
  li.limit = 6;
  auto labels = lde::adapt::make_labels(method("upper-bound"), li, {});
  // Scores spread over the curriculum's range, so that the epochs select different labels.
  int k = 0;
  for (auto& f : labels.frames) {
    for (auto& l : f.labels) l.score = 0.3f + 0.1f * static_cast<float>(k++ % 7);
  }
  lde::adapt::AdaptInputs in;
  in.target = li.dataset;
  in.target_name = li.data_name;
  in.model = source_model();
  in.labels = &labels;
  auto o = small_run();
  o.limit = 6;
  o.epochs = 3;
  o.schedule = {{1, 0.75}, {1, 0.5}, {1, 0.25}};
  o.augment = true;
  o.eval_each_epoch = false;
  in.out = dir / "full.pt";
  const auto full = lde::adapt::adapt_detector(method("lde"), in, o);
  ASSERT_FALSE(full.interrupted);
  in.out = dir / "part.pt";
  auto first = o;
  first.max_steps = 4;  // mid-epoch 2 (3 steps per epoch)
  ASSERT_TRUE(lde::adapt::adapt_detector(method("lde"), in, first).interrupted);
  auto rest = o;
  rest.resume = true;
  const auto resumed = lde::adapt::adapt_detector(method("lde"), in, rest);
  EXPECT_FALSE(resumed.interrupted);
  EXPECT_EQ(resumed.steps, full.steps);
  auto a = lde::nn::load_checkpoint(dir / "full.pt").model;
  auto b = lde::nn::load_checkpoint(dir / "part.pt").model;
  const auto pa = a->named_parameters(), pb = b->named_parameters();
  for (const auto& kv : pa) EXPECT_TRUE(torch::equal(kv.value(), pb[kv.key()])) << kv.key();
  // The curriculum's selection is recorded per epoch: fewer targets at τ_c = 0.75 than at 0.25.
  ASSERT_EQ(resumed.history.size(), 3u);
  EXPECT_LT(resumed.history[0].labels_used, resumed.history[2].labels_used);
  EXPECT_DOUBLE_EQ(resumed.history[1].tau, 0.5);
  fs::remove_all(dir);
}

TEST(Adapt, BadInputIsAClearError) {
  lde::adapt::AdaptInputs in;
  in.target = &domain("v2xsim");
  in.target_name = "x";
  in.model = source_model();
  in.out = temp_dir("bad") / "o.pt";
  EXPECT_THROW(lde::adapt::adapt_detector(method("lde"), in, small_run()),
               lde::UsageError);  // no labels
  auto o = small_run();
  o.lr = -1;
  EXPECT_THROW(lde::adapt::adapt_detector(method("pretrained"), in, o), lde::ConfigError);
  in.model = "/nonexistent/model.pt";
  EXPECT_THROW(lde::adapt::adapt_detector(method("pretrained"), in, small_run()), lde::Error);
  EXPECT_FALSE(fs::exists(in.out));
}

/// The source model keeping boxes down to score 0.02 (the tiny model's own scores are low), so that
/// self-training has labels and an ignored band to make.
fs::path low_threshold_model(const fs::path& out) {
  auto ck = lde::nn::load_checkpoint(source_model());
  auto config = ck.config;
  config.post.score_threshold = 0.02;
  lde::nn::PointPillars low(config);
  {
    torch::NoGradGuard no_grad;
    auto params = low->named_parameters();
    for (const auto& kv : ck.model->named_parameters()) params[kv.key()].copy_(kv.value());
    auto buffers = low->named_buffers();
    for (const auto& kv : ck.model->named_buffers()) buffers[kv.key()].copy_(kv.value());
  }
  lde::nn::save_checkpoint(out, low);
  return out;
}

// The worked example of docs/methods.md#adding-a-method: st-once is one file; its labels are st's
// first labels (the same detections through the same thresholds, one cache entry), and it
// fine-tunes on them with no regeneration (no OUT.st.json).
TEST(Registry, AMethodIsOneFile) {
  lde::nn::set_torch_threads(1);
  const fs::path dir = temp_dir("st_once");
  const lde::adapt::LabelCache cache(dir / "cache");
  lde::adapt::LabelInputs li;
  li.dataset = &domain("source");  // the source model's own domain: it detects there
  li.data_name = "sim:source:3 (small)";
  li.limit = 6;
  li.model = low_threshold_model(dir / "low.pt");
  li.show_progress = false;
  lde::adapt::LabelOptions lo;
  lo.st_positive = 0.05;
  lo.st_ignore = 0.02;
  const auto st = lde::adapt::make_labels(method("st"), li, lo, &cache);
  const auto once = lde::adapt::make_labels(method("st-once"), li, lo, &cache);
  EXPECT_EQ(once.provenance["method"], "st-once");
  ASSERT_EQ(once.frames.size(), st.frames.size());
  ASSERT_GT(once.size(), 0u);
  for (std::size_t f = 0; f < st.frames.size(); ++f) {
    ASSERT_EQ(once.frames[f].labels.size(), st.frames[f].labels.size());
    for (std::size_t k = 0; k < st.frames[f].labels.size(); ++k) {
      EXPECT_EQ(once.frames[f].labels[k].score, st.frames[f].labels[k].score);
      EXPECT_EQ(once.frames[f].labels[k].ignore, st.frames[f].labels[k].ignore);
    }
  }
  std::size_t entries = 0;
  for (const auto& e : fs::recursive_directory_iterator(dir / "cache"))
    entries += e.is_regular_file();
  EXPECT_EQ(entries, 1u);

  lde::adapt::AdaptInputs in;
  in.target = li.dataset;
  in.target_name = li.data_name;
  in.model = source_model();
  in.labels = &once;
  in.out = dir / "once.pt";
  auto o = small_run();
  o.limit = 6;
  o.epochs = 3;
  o.eval_each_epoch = false;
  const auto r = lde::adapt::adapt_detector(method("st-once"), in, o);
  ASSERT_EQ(r.history.size(), 3u);
  for (const auto& e : r.history) EXPECT_EQ(e.labels_used, r.history.front().labels_used);
  EXPECT_FALSE(fs::exists(dir / "once.st.json"));
  // Without its label set it is an error (st alone makes its own).
  in.labels = nullptr;
  EXPECT_THROW(lde::adapt::adapt_detector(method("st-once"), in, o), lde::UsageError);
  fs::remove_all(dir);
}

TEST(Labels, ResolveReadsAFileCheckedAgainstTheDataOrMakesThem) {
  const fs::path dir = temp_dir("resolve");
  lde::adapt::LabelInputs li;
  li.dataset = &domain("v2xsim");
  li.data_name = "sim:v2xsim (small)";
  li.limit = 4;
  const auto made = lde::adapt::resolve_labels(method("upper-bound"), li, {}, {});
  ASSERT_TRUE(made.has_value());
  EXPECT_GT(made->size(), 0u);
  EXPECT_FALSE(lde::adapt::resolve_labels(method("adabn"), li, {}, {}).has_value());
  lde::adapt::write_label_set(*made, dir / "ub.json");
  const auto read =
      lde::adapt::resolve_labels(method("upper-bound"), li, {}, {.file = dir / "ub.json"});
  ASSERT_TRUE(read.has_value());
  EXPECT_EQ(read->size(), made->size());
  // A file for other data, or for a method without labels, is an error naming it.
  lde::adapt::LabelInputs other = li;
  other.data_name = "sim:dair";
  EXPECT_THROW(
      lde::adapt::resolve_labels(method("upper-bound"), other, {}, {.file = dir / "ub.json"}),
      lde::DataError);
  EXPECT_THROW(lde::adapt::resolve_labels(method("pretrained"), li, {}, {.file = dir / "ub.json"}),
               lde::UsageError);
  fs::remove_all(dir);
}

}  // namespace
