// Training, checkpoints, resume and "learning works" on the tiny profile with hand-made frames:
// clouds of points on the surfaces of vehicle boxes over a flat ground.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <functional>
#include <fstream>
#include <numbers>
#include <random>
#include <stdexcept>
#include <thread>
#include <vector>

#include <zlib.h>

#include "lde/core/error.hpp"
#include "lde/eval/ap.hpp"
#include "lde/nn/batchnorm.hpp"
#include "lde/nn/checkpoint.hpp"
#include "lde/nn/detector.hpp"
#include "lde/nn/tensor.hpp"
#include "lde/nn/train.hpp"
#include "../../src/nn/train_loop.hpp"

namespace {

using lde::core::Box3D;
namespace fs = std::filesystem;

const lde::core::BevRange kRange{-25.6, 25.6, -25.6, 25.6};

lde::nn::DetectorConfig tiny() {
  return lde::nn::load_config(fs::path(LDE_SOURCE_DIR) / "configs" / "profiles" / "tiny.yaml");
}

fs::path temp_dir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("lde_test_nn_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

// Points on the four sides and the top of a box, plus ground points, sensor at the origin 1.9 m up.
lde::nn::TrainSample make_frame(unsigned seed, int cars) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  lde::nn::TrainSample s;
  s.key = "synthetic/" + std::to_string(seed);
  const double ground = -1.9;
  for (double x = -25; x < 25; x += 0.9) {
    for (double y = -25; y < 25; y += 0.9) {
      s.cloud.push_back(float(x + 0.3 * u(rng)), float(y + 0.3 * u(rng)), float(ground + 0.02 * u(rng)), 0.2f);
    }
  }
  int tries = 0;
  while (static_cast<int>(s.boxes.size()) < cars && tries++ < 1000) {
    Box3D b{-20 + 40 * u(rng), -20 + 40 * u(rng), 0, 4.2 + 0.5 * u(rng), 1.75 + 0.2 * u(rng),
            1.4 + 0.2 * u(rng), -std::numbers::pi + 2 * std::numbers::pi * u(rng)};
    b.z = ground + b.h / 2;
    bool far = std::hypot(b.x, b.y) > 4;
    for (const auto& o : s.boxes) far = far && std::hypot(b.x - o.x, b.y - o.y) > 9;
    if (!far) continue;
    s.boxes.push_back(b);
    const double c = std::cos(b.yaw), sn = std::sin(b.yaw);
    for (int i = 0; i < 500; ++i) {
      // Local coordinates on the surface: a side (prob 0.8) or the top.
      double lx, ly, lz;
      const double r = u(rng);
      if (r < 0.8) {
        const int side = static_cast<int>(u(rng) * 4);
        const double t = u(rng) - 0.5;
        lz = (u(rng) - 0.5) * b.h;
        if (side < 2) {
          lx = (side == 0 ? 0.5 : -0.5) * b.l;
          ly = t * b.w;
        } else {
          lx = t * b.l;
          ly = (side == 2 ? 0.5 : -0.5) * b.w;
        }
      } else {
        lx = (u(rng) - 0.5) * b.l;
        ly = (u(rng) - 0.5) * b.w;
        lz = 0.5 * b.h;
      }
      s.cloud.push_back(float(b.x + c * lx - sn * ly), float(b.y + sn * lx + c * ly),
                        float(b.z + lz), 0.6f);
    }
  }
  return s;
}

std::vector<lde::nn::TrainSample> frames(int n, unsigned seed0, int cars = 4) {
  std::vector<lde::nn::TrainSample> v;
  for (int i = 0; i < n; ++i) v.push_back(make_frame(seed0 + i, cars));
  return v;
}

double ap_at(lde::nn::Detector& det, const std::vector<lde::nn::TrainSample>& samples, double iou) {
  std::vector<lde::eval::EvalFrame> ev;
  for (const auto& s : samples) {
    lde::eval::EvalFrame f;
    f.gt = s.boxes;
    for (const auto& d : det.detect(s.cloud, kRange)) {
      f.detections.push_back(d.box);
      f.scores.push_back(d.score);
    }
    ev.push_back(std::move(f));
  }
  lde::eval::EvalOptions o;
  o.iou_thresholds = {iou};
  o.bands.clear();
  const auto r = lde::eval::evaluate(ev, o);
  return r.overall.thresholds.at(0).ap.value_or(0.0);
}

lde::nn::TrainRunOptions run_options(const fs::path& out, int epochs) {
  lde::nn::TrainRunOptions o;
  o.epochs = epochs;
  o.out = out;
  o.range = kRange;
  o.show_progress = false;
  return o;
}

TEST(Augment, MovesCloudAndBoxesTogether) {
  auto s = make_frame(3, 2);
  const auto before = s;
  lde::nn::AugmentOptions o;
  std::mt19937_64 rng(5);
  lde::nn::augment(s, o, rng);
  ASSERT_EQ(s.cloud.size(), before.cloud.size());
  // Points that were inside a box are inside the transformed box (up to float rounding).
  for (std::size_t bi = 0; bi < s.boxes.size(); ++bi) {
    int inside_before = 0, inside_after = 0;
    for (std::size_t i = 0; i < s.cloud.size(); ++i) {
      inside_before += before.boxes[bi].scaled(1.01).contains(before.cloud.point(i).cast<double>());
      inside_after += s.boxes[bi].scaled(1.01).contains(s.cloud.point(i).cast<double>());
    }
    EXPECT_GT(inside_before, 300);
    EXPECT_EQ(inside_after, inside_before);
    EXPECT_NE(s.boxes[bi].x, before.boxes[bi].x);
    EXPECT_GE(s.boxes[bi].l / before.boxes[bi].l, 0.95 - 1e-9);
    EXPECT_LE(s.boxes[bi].l / before.boxes[bi].l, 1.05 + 1e-9);
  }
}

TEST(Training, LearningWorksTinyOverfitsToHighAp) {
  lde::nn::set_torch_threads(0);
  auto c = tiny();
  c.train.augment.enabled = false;
  c.train.batch_size = 2;
  c.train.lr = 0.003;
  c.train.checkpoint_every_steps = 1000;
  const auto data = frames(4, 100);
  const lde::nn::VectorSamples samples(data);
  const fs::path dir = temp_dir("learn");
  auto opt = run_options(dir / "model.pt", 90);
  const auto r = lde::nn::train_detector(samples, c, opt);
  ASSERT_EQ(r.losses.size(), 180u);
  EXPECT_LT(r.losses.back(), 0.3 * r.losses.front());
  // BN running statistics move with momentum 0.01 (OpenPCDet): after only 180 steps they still
  // carry ~16 % of their initial values, so recompute them as an exact average over the training
  // frames (AdaBN-style, no gradients) before evaluating in eval mode.
  auto loaded = lde::nn::load_checkpoint(dir / "model.pt");
  {
    torch::NoGradGuard ng;
    ASSERT_GT(lde::nn::reset_batchnorm_to_cumulative(*loaded.model), 0);
    loaded.model->train();
    const auto grid = lde::nn::pillar_grid(kRange, c);
    for (const auto& s : data) {
      std::vector<lde::nn::Pillars> p{lde::nn::pillarize(s.cloud, grid, c.pillar)};
      (void)loaded.model->forward(lde::nn::collate(p));
    }
  }
  lde::nn::Detector det(loaded.model);
  const double ap50 = ap_at(det, data, 0.5);
  const double ap30 = ap_at(det, data, 0.3);
  EXPECT_GE(ap50, 0.9) << "AP@0.3 " << ap30;
  EXPECT_GE(ap30, ap50);
  fs::remove_all(dir);
}

TEST(Training, CheckpointRoundTripGivesIdenticalOutputs) {
  lde::nn::set_torch_threads(0);
  auto c = tiny();
  c.train.batch_size = 2;
  const auto data = frames(2, 7);
  const lde::nn::VectorSamples samples(data);
  const fs::path dir = temp_dir("ckpt");
  const auto r = lde::nn::train_detector(samples, c, run_options(dir / "m.pt", 2));
  ASSERT_EQ(r.state.epoch, 2);
  auto loaded = lde::nn::load_checkpoint(dir / "m.pt");
  ASSERT_TRUE(loaded.state.has_value());
  EXPECT_EQ(loaded.state->step, 2);
  EXPECT_EQ(loaded.format_version, lde::nn::kCheckpointFormatVersion);
  EXPECT_EQ(lde::nn::to_yaml(loaded.config), lde::nn::to_yaml(c));
  // Save the loaded model again and reload: bit-identical outputs, BN statistics included.
  lde::nn::save_checkpoint(dir / "m2.pt", loaded.model);
  auto again = lde::nn::load_checkpoint(dir / "m2.pt");
  EXPECT_FALSE(again.state.has_value());
  const auto grid = lde::nn::pillar_grid(kRange, c);
  std::vector<lde::nn::Pillars> p{lde::nn::pillarize(data[0].cloud, grid, c.pillar)};
  const auto batch = lde::nn::collate(p);
  torch::NoGradGuard ng;
  const auto a = loaded.model->forward(batch);
  const auto b = again.model->forward(batch);
  EXPECT_TRUE(torch::equal(a.cls, b.cls));
  EXPECT_TRUE(torch::equal(a.box, b.box));
  EXPECT_TRUE(torch::equal(a.dir, b.dir));
  // The BN running statistics moved away from their initial values during training.
  EXPECT_GT(loaded.model->vfe->pfn_layers->at<lde::nn::PFNLayerImpl>(0).norm->running_mean.abs().sum().item<double>(), 0.0);
  fs::remove_all(dir);
}

TEST(Training, ResumeContinuesWithTheSameLosses) {
  lde::nn::set_torch_threads(1);
  auto c = tiny();
  c.train.batch_size = 2;
  c.train.seed = 11;
  c.train.augment.enabled = true;  // the augmentation draws must replay too
  const auto data = frames(5, 40, 3);  // 3 steps per epoch (the last one a single frame)
  const lde::nn::VectorSamples samples(data);
  const fs::path dir = temp_dir("resume");
  const auto full = lde::nn::train_detector(samples, c, run_options(dir / "full.pt", 3));
  ASSERT_EQ(full.losses.size(), 9u);

  auto first = run_options(dir / "part.pt", 3);
  first.max_steps = 4;  // stops in the middle of epoch 2
  const auto a = lde::nn::train_detector(samples, c, first);
  EXPECT_TRUE(a.interrupted);
  EXPECT_EQ(a.stop, lde::nn::StopReason::max_steps);
  EXPECT_EQ(lde::nn::describe_stop(a, first), "stopped at --max-steps 4: step 4, in epoch 2/3");
  ASSERT_EQ(a.losses.size(), 4u);
  auto second = run_options(dir / "part.pt", 3);
  second.resume = true;
  const auto b = lde::nn::train_detector(samples, c, second);
  ASSERT_EQ(b.losses.size(), 5u);
  EXPECT_FALSE(b.interrupted);
  EXPECT_EQ(b.stop, lde::nn::StopReason::completed);
  EXPECT_EQ(lde::nn::describe_stop(b, second), "trained to step 9, after epoch 3/3");
  EXPECT_EQ(b.state.step, 9);
  for (std::size_t i = 0; i < 4; ++i) EXPECT_DOUBLE_EQ(a.losses[i], full.losses[i]) << i;
  for (std::size_t i = 0; i < 5; ++i) {
    EXPECT_NEAR(b.losses[i], full.losses[4 + i], 1e-5 * std::abs(full.losses[4 + i])) << i;
  }
  // Resuming with another architecture is refused.
  auto other = c;
  other.pfn.out_channels = 8;
  EXPECT_THROW((void)lde::nn::train_detector(samples, other, second), lde::DataError);
  lde::nn::set_torch_threads(0);
  fs::remove_all(dir);
}

// Every tensor of `a` equals the one of the same name in `b`, bit for bit (NaN never equals).
::testing::AssertionResult bit_identical(const torch::OrderedDict<std::string, torch::Tensor>& a,
                                         const torch::OrderedDict<std::string, torch::Tensor>& b) {
  if (a.size() != b.size()) return ::testing::AssertionFailure() << a.size() << " vs " << b.size() << " tensors";
  for (const auto& kv : a) {
    const torch::Tensor* o = b.find(kv.key());
    if (o == nullptr) return ::testing::AssertionFailure() << kv.key() << " missing";
    if (!torch::equal(kv.value(), *o)) {
      return ::testing::AssertionFailure()
             << kv.key() << " differs by up to " << (kv.value() - *o).abs().max().item<double>();
    }
  }
  return ::testing::AssertionSuccess();
}

TEST(Training, ResumedRunEndsBitIdenticalToAnUninterruptedOne) {
  // K steps, a checkpoint, a fresh process's reload (new model, new optimizer from the file),
  // M more steps == K + M steps in one go: every parameter, buffer and Adam moment bit for bit.
  // A reload must not change how the model computes (memory format of the weights or of the
  // optimizer state, a BN left in eval mode): the backbone runs channels-last.
  lde::nn::set_torch_threads(1);
  auto c = tiny();
  c.train.batch_size = 2;
  c.train.seed = 5;
  c.train.augment.enabled = true;
  c.train.checkpoint_every_steps = 1000;  // only the stop and the epoch ends write
  const auto data = frames(5, 90, 3);  // 3 steps per epoch
  const lde::nn::VectorSamples samples(data);
  const fs::path dir = temp_dir("bit_resume");
  const auto whole = lde::nn::train_detector(samples, c, run_options(dir / "whole.pt", 2));
  auto part = run_options(dir / "parts.pt", 2);
  part.max_steps = 2;  // K = 2: mid-epoch 1
  (void)lde::nn::train_detector(samples, c, part);
  part.max_steps = 0;
  part.resume = true;  // M = 4, across an epoch end
  const auto rest = lde::nn::train_detector(samples, c, part);
  ASSERT_EQ(whole.losses.size(), 6u);
  ASSERT_EQ(rest.losses.size(), 4u);
  for (std::size_t i = 0; i < 4; ++i) EXPECT_EQ(rest.losses[i], whole.losses[2 + i]) << i;
  const auto a = lde::nn::load_checkpoint(dir / "whole.pt", &c);
  const auto b = lde::nn::load_checkpoint(dir / "parts.pt", &c);
  ASSERT_TRUE(a.state && b.state);
  EXPECT_EQ(b.state->step, 6);
  EXPECT_TRUE(bit_identical(a.model->named_parameters(), b.model->named_parameters()));
  EXPECT_TRUE(bit_identical(a.model->named_buffers(), b.model->named_buffers()));
  // The Adam moments and step counts too (what the next resume would continue from).
  auto moments = [&](const fs::path& ck, lde::nn::PointPillars& m) {
    torch::optim::Adam opt(m->parameters(), torch::optim::AdamOptions(c.train.lr));
    lde::nn::load_optimizer_state(ck, opt);
    torch::OrderedDict<std::string, torch::Tensor> out;
    std::size_t i = 0;
    for (const auto& p : m->named_parameters()) {
      const auto it = opt.state().find(c10::guts::to_string(p.value().unsafeGetTensorImpl()));
      if (it == opt.state().end()) continue;
      const auto& st = static_cast<torch::optim::AdamParamState&>(*it->second);
      out.insert(p.key() + ".exp_avg", st.exp_avg());
      out.insert(p.key() + ".exp_avg_sq", st.exp_avg_sq());
      out.insert(p.key() + ".step", torch::tensor(st.step(), torch::kInt64));
      ++i;
    }
    EXPECT_EQ(i, m->parameters().size());
    return out;
  };
  auto ma = a.model, mb = b.model;
  EXPECT_TRUE(bit_identical(moments(dir / "whole.pt", ma), moments(dir / "parts.pt", mb)));
  lde::nn::set_torch_threads(0);
  fs::remove_all(dir);
}

TEST(Training, PreciseBatchNormRecomputesTheStatisticsAfterTheLastEpoch) {
  // --precise-bn: the same weights as a run without it, and BatchNorm statistics that are the exact
  // average over the first N samples (unaugmented, in batches of the training size), not the
  // running averages; each layer's momentum is restored afterwards.
  lde::nn::set_torch_threads(1);
  auto c = tiny();
  c.train.batch_size = 2;
  c.train.seed = 7;
  const auto data = frames(5, 120, 3);
  const lde::nn::VectorSamples samples(data);
  const fs::path dir = temp_dir("precise_bn");
  (void)lde::nn::train_detector(samples, c, run_options(dir / "plain.pt", 2));
  auto o = run_options(dir / "precise.pt", 2);
  o.precise_bn_samples = 4;
  (void)lde::nn::train_detector(samples, c, o);
  const auto plain = lde::nn::load_checkpoint(dir / "plain.pt", &c);
  const auto precise = lde::nn::load_checkpoint(dir / "precise.pt", &c);
  EXPECT_TRUE(bit_identical(plain.model->named_parameters(), precise.model->named_parameters()));
  EXPECT_FALSE(bit_identical(plain.model->named_buffers(), precise.model->named_buffers()));
  // The reference: the plain model's statistics recomputed by hand over samples 0..3.
  auto ref = plain.model;
  const auto grid = lde::nn::pillar_grid(kRange, c);
  const int layers = lde::nn::recompute_batchnorm(*ref, [&] {
    for (std::size_t b = 0; b < 4; b += 2) {
      std::vector<lde::nn::Pillars> pillars;
      for (std::size_t i = b; i < b + 2; ++i) pillars.push_back(lde::nn::pillarize(samples.sample(i).cloud, grid, c.pillar));
      (void)ref->forward(lde::nn::collate(pillars));
    }
  });
  EXPECT_GT(layers, 5);
  EXPECT_FALSE(ref->is_training());  // the mode it had (a loaded checkpoint is in eval mode)
  for (const auto& m : ref->modules()) {
    if (const auto* bn = m->as<torch::nn::BatchNorm2dImpl>()) {
      ASSERT_TRUE(bn->options.momentum().has_value());
      EXPECT_DOUBLE_EQ(*bn->options.momentum(), 0.01);
    }
  }
  const auto got = precise.model->named_buffers(), want = ref->named_buffers();
  for (const auto& kv : want) {
    if (kv.key().find("num_batches_tracked") != std::string::npos) continue;
    EXPECT_TRUE(torch::allclose(got[kv.key()], kv.value(), 1e-6, 1e-7)) << kv.key();
  }
  lde::nn::set_torch_threads(0);
  fs::remove_all(dir);
}

TEST(Training, ResumeKeepsTheStoredLearningRateUnlessOneIsGiven) {
  // LibTorch's Adam archive keeps the moments, not the rate: the TrainState does. A resumed run
  // keeps its rate (not the profile's); TrainRunOptions::resume_lr (--resume --lr) replaces it.
  auto c = tiny();
  c.train.lr = 1e-3;
  const auto data = frames(4, 70, 2);
  const lde::nn::VectorSamples samples(data);
  const fs::path dir = temp_dir("resume_lr");
  const fs::path ck = dir / "m.pt";
  auto stored_lr = [&] { return lde::nn::load_checkpoint(ck).state.value().lr; };
  std::vector<double> used;  // the optimizer's rate at every step
  auto o = run_options(ck, 5);
  o.on_step = [&](const lde::nn::StepReport& r) { used.push_back(r.lr); };
  o.max_steps = 1;
  (void)lde::nn::train_detector(samples, c, o);
  EXPECT_DOUBLE_EQ(stored_lr(), 1e-3);
  auto profile_changed = c;
  profile_changed.train.lr = 7e-3;  // a plain resume ignores the profile's rate
  o.resume = true;
  o.max_steps = 2;
  (void)lde::nn::train_detector(samples, profile_changed, o);
  EXPECT_DOUBLE_EQ(stored_lr(), 1e-3);
  o.max_steps = 3;
  o.resume_lr = 2e-4;
  const auto r = lde::nn::train_detector(samples, c, o);
  EXPECT_EQ(r.state.step, 3);
  EXPECT_DOUBLE_EQ(stored_lr(), 2e-4);
  EXPECT_EQ(used, (std::vector<double>{1e-3, 1e-3, 2e-4}));
  fs::remove_all(dir);
}

TEST(Training, StopFlagSavesAndReturns) {
  auto c = tiny();
  const auto data = frames(4, 60, 2);
  const lde::nn::VectorSamples samples(data);
  const fs::path dir = temp_dir("stop");
  std::atomic<bool> stop{false};
  auto o = run_options(dir / "m.pt", 5);
  o.stop = &stop;
  o.on_step = [&](const lde::nn::StepReport& r) {
    if (r.step == 1) stop.store(true);
  };
  const auto r = lde::nn::train_detector(samples, c, o);
  EXPECT_TRUE(r.interrupted);
  EXPECT_EQ(r.stop, lde::nn::StopReason::stop_requested);
  EXPECT_EQ(r.state.step, 1);
  const auto ck = lde::nn::load_checkpoint(dir / "m.pt");
  ASSERT_TRUE(ck.state.has_value());
  EXPECT_EQ(ck.state->step, 1);
  EXPECT_EQ(ck.state->step_in_epoch, 1);
  fs::remove_all(dir);
}

TEST(Training, TimeBoxStopsWithACheckpointAndSaysSo) {
  auto c = tiny();
  const auto data = frames(4, 61, 2);  // 2 steps per epoch
  const lde::nn::VectorSamples samples(data);
  const fs::path dir = temp_dir("timebox");
  auto o = run_options(dir / "m.pt", 200);
  o.max_seconds = 1e-6;  // over before the first step ends: the loop stops after it
  const auto r = lde::nn::train_detector(samples, c, o);
  EXPECT_TRUE(r.interrupted);
  EXPECT_EQ(r.stop, lde::nn::StopReason::time_box);
  EXPECT_EQ(r.state.step, 1);
  EXPECT_EQ(lde::nn::describe_stop(r, o),
            "stopped on its 0.0s time box (--max-minutes) at step 1, in epoch 1/200");
  const auto ck = lde::nn::load_checkpoint(dir / "m.pt");
  ASSERT_TRUE(ck.state.has_value());
  EXPECT_EQ(ck.state->step, 1);
  fs::remove_all(dir);
}

TEST(Training, StartLineNamesTheLimitThatBinds) {
  lde::nn::TrainRunOptions o;
  o.epochs = 200;
  EXPECT_EQ(lde::nn::describe_run_limits(0, 400, o), "steps 1..80000 (200 epochs of 400 steps)");
  o.max_steps = 1000;
  EXPECT_EQ(lde::nn::describe_run_limits(410, 400, o),
            "steps 411..1000 (--max-steps binds; 200 epochs would be 80000 steps)");
  o.max_steps = 90000;  // beyond the epochs: the epochs bind
  EXPECT_EQ(lde::nn::describe_run_limits(0, 400, o), "steps 1..80000 (200 epochs of 400 steps)");
  o.max_steps = 0;
  o.max_seconds = 180;  // 80000 steps in 3 minutes need 444 steps/s
  EXPECT_EQ(lde::nn::describe_run_limits(0, 400, o),
            "steps 1..80000 (200 epochs of 400 steps) or a 3m00s time box (--max-minutes), "
            "whichever comes first: the time box binds below 444 steps/s");
  EXPECT_EQ(lde::nn::describe_run_limits(80000, 400, o),
            "nothing to do: the run is at step 80000, its epochs' end at step 80000");
}

TEST(Training, DivergenceKeepsTheLastGoodCheckpoint) {
  auto c = tiny();
  c.train.lr = 1e30;  // the first step blows the weights up
  c.train.grad_clip_norm = 0;
  c.train.checkpoint_every_steps = 1;
  c.train.augment.enabled = false;
  const auto data = frames(6, 80, 2);
  const lde::nn::VectorSamples samples(data);
  const fs::path dir = temp_dir("nan");
  try {
    (void)lde::nn::train_detector(samples, c, run_options(dir / "m.pt", 1));
    ADD_FAILURE() << "no divergence error";
  } catch (const lde::Error& e) {
    EXPECT_NE(std::string(e.what()).find("diverged"), std::string::npos) << e.what();
  }
  const auto ck = lde::nn::load_checkpoint(dir / "m.pt");
  ASSERT_TRUE(ck.state.has_value());
  EXPECT_GE(ck.state->step, 1);
  EXPECT_LT(ck.state->step, 3);
  fs::remove_all(dir);
}

TEST(Checkpoint, CorruptTruncatedAndForeignFilesAreClearErrors) {
  auto c = tiny();
  const fs::path dir = temp_dir("corrupt");
  lde::nn::PointPillars m(c);
  lde::nn::save_checkpoint(dir / "good.pt", m);
  EXPECT_NO_THROW((void)lde::nn::load_checkpoint(dir / "good.pt"));
  EXPECT_THROW((void)lde::nn::load_checkpoint(dir / "missing.pt"), lde::IoError);
  {
    std::ofstream(dir / "garbage.pt") << "this is not a checkpoint";
  }
  EXPECT_THROW((void)lde::nn::load_checkpoint(dir / "garbage.pt"), lde::DataError);
  {
    std::ofstream(dir / "empty.pt");
  }
  EXPECT_THROW((void)lde::nn::load_checkpoint(dir / "empty.pt"), lde::DataError);
  {
    std::ifstream in(dir / "good.pt", std::ios::binary);
    std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    std::ofstream(dir / "truncated.pt", std::ios::binary) << bytes.substr(0, bytes.size() / 2);
  }
  EXPECT_THROW((void)lde::nn::load_checkpoint(dir / "truncated.pt"), lde::DataError);
  // A valid archive that is not an LDE checkpoint.
  {
    torch::serialize::OutputArchive ar;
    ar.write("something", torch::ones({2}));
    ar.save_to((dir / "foreign.pt").string());
  }
  EXPECT_THROW((void)lde::nn::load_checkpoint(dir / "foreign.pt"), lde::DataError);
  // A checkpoint of another profile, asked for as tiny.
  auto quick = lde::nn::load_config(fs::path(LDE_SOURCE_DIR) / "configs" / "profiles" / "quick.yaml");
  try {
    (void)lde::nn::load_checkpoint(dir / "good.pt", &quick);
    ADD_FAILURE() << "no error for another profile";
  } catch (const lde::DataError& e) {
    EXPECT_EQ(e.field(), "lde_config");
    EXPECT_NE(std::string(e.what()).find("quick"), std::string::npos) << e.what();
  }
  // No training state: not resumable, and no optimizer state to load.
  torch::optim::Adam adam(m->parameters());
  EXPECT_THROW(lde::nn::load_optimizer_state(dir / "good.pt", adam), lde::DataError);
  fs::remove_all(dir);
}

/// Rewrites the stored record `name` of a zip in place (same length) and fixes its CRC-32 where the
/// zip keeps it (central directory, local header, data descriptor), as another tool's damage would
/// leave it: LibTorch's own CRC check then passes, and only the archive check stands between the
/// file and its loader.
void patch_record(std::string& zip, const std::string& name, const std::function<void(std::string&)>& edit) {
  auto le = [&](std::size_t at, int n) {
    std::uint64_t v = 0;
    for (int i = n - 1; i >= 0; --i) v = v << 8 | std::uint8_t(zip[at + i]);
    return static_cast<std::size_t>(v);
  };
  auto put32 = [&](std::size_t at, std::uint32_t v) {
    for (int i = 0; i < 4; ++i) zip[at + i] = char((v >> (8 * i)) & 0xff);
  };
  std::size_t cd = std::string::npos;
  for (std::size_t p = 0; (p = zip.find("PK\x01\x02", p)) != std::string::npos; ++p)
    if (le(p + 28, 2) == name.size() && zip.compare(p + 46, name.size(), name) == 0) {
      cd = p;
      break;
    }
  ASSERT_NE(cd, std::string::npos) << name;
  ASSERT_EQ(le(cd + 10, 2), 0u) << "record is compressed";
  const std::size_t size = le(cd + 24, 4), local = le(cd + 42, 4);
  const std::size_t data = local + 30 + le(local + 26, 2) + le(local + 28, 2);
  std::string record = zip.substr(data, size);
  edit(record);
  ASSERT_EQ(record.size(), size);
  zip.replace(data, size, record);
  const auto crc = static_cast<std::uint32_t>(crc32(0, reinterpret_cast<const Bytef*>(record.data()), record.size()));
  put32(cd + 16, crc);
  if (le(local + 6, 2) & 0x08) {  // sizes and CRC in a data descriptor after the data
    put32(zip.compare(data + size, 4, "PK\x07\x08") == 0 ? data + size + 4 : data + size, crc);
  } else {
    put32(local + 14, crc);
  }
}

TEST(Checkpoint, DamagedStorageSizeOrMemoIndexWithValidCrcAreDataErrorsNotCrashes) {
  // The malformed-file campaign's two LibTorch failures (docs/reliability.md), on a real
  // checkpoint: a pickle declaring more elements than a storage's record holds (LibTorch read
  // past it: #221 SIGSEGV) and a memo index of 1.4e9 (LibTorch sized its memo table by it: #740).
  const fs::path dir = temp_dir("damaged");
  lde::nn::PointPillars m(tiny());
  lde::nn::save_checkpoint(dir / "good.pt", m);
  std::string good;
  {
    std::ifstream in(dir / "good.pt", std::ios::binary);
    good.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  }
  auto load_error = [&](const std::string& bytes) -> std::pair<std::string, std::string> {
    std::ofstream(dir / "bad.pt", std::ios::binary) << bytes;
    try {
      (void)lde::nn::load_checkpoint(dir / "bad.pt");
    } catch (const lde::DataError& e) {
      return {e.field(), e.what()};
    }
    return {"(loaded)", ""};
  };

  std::string bytes = good;
  patch_record(bytes, "archive/data.pkl", [](std::string& pkl) {
    // The first storage's persistent id ends ... 'cpu' BINPUT n BININT1 numel TUPLE BINPERSID.
    const auto at = pkl.find("cpu");
    ASSERT_NE(at, std::string::npos);
    ASSERT_EQ(pkl[at + 3], 'q');
    ASSERT_EQ(pkl[at + 5], 'K');
    pkl[at + 6] = char(std::uint8_t(pkl[at + 6]) + 40);
  });
  auto [field, what] = load_error(bytes);
  EXPECT_EQ(field, "data/0") << what;
  EXPECT_NE(what.find("record holds"), std::string::npos) << what;

  // A training checkpoint (Adam's moments too) has more than 256 memo entries, so LONG_BINPUTs.
  {
    torch::optim::Adam adam(m->parameters());
    auto loss = torch::zeros({});
    for (const auto& p : m->parameters()) loss = loss + p.sum();
    loss.backward();
    adam.step();
    lde::nn::TrainState state;
    lde::nn::save_checkpoint(dir / "train.pt", m, &adam, &state);
    std::ifstream in(dir / "train.pt", std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  }
  patch_record(bytes, "archive/data.pkl", [](std::string& pkl) {
    const std::string put256("r\x00\x01\x00\x00", 5);  // LONG_BINPUT 256
    const auto at = pkl.find(put256);
    ASSERT_NE(at, std::string::npos) << "the pickle has fewer than 257 memo entries";
    pkl.replace(at, 5, std::string("r\x68\x01\x00\x54", 5));  // LONG_BINPUT 1409286504
  });
  std::tie(field, what) = load_error(bytes);
  EXPECT_EQ(field, "data.pkl") << what;
  EXPECT_NE(what.find("memo index 1409286504"), std::string::npos) << what;
  EXPECT_NO_THROW((void)lde::nn::load_checkpoint(dir / "good.pt"));
  fs::remove_all(dir);
}

// The training loop's loader: one thread for the whole run (a fresh thread per batch re-created
// LibTorch's thread pools every step), tasks in submission order, exceptions through the future,
// and what is queued when it goes out of scope still runs.
TEST(TrainLoop, LoaderRunsEveryBatchInOrderOnOneThread) {
  std::vector<std::thread::id> ran_on;
  std::vector<int> order;
  {
    lde::nn::detail::BatchLoader<int> loader;
    std::vector<std::future<int>> results;
    for (int i = 0; i < 6; ++i) {
      results.push_back(loader.submit([&, i] {
        ran_on.push_back(std::this_thread::get_id());
        order.push_back(i);
        return i * i;
      }));
    }
    for (int i = 0; i < 6; ++i) EXPECT_EQ(results[static_cast<std::size_t>(i)].get(), i * i);
    auto failing = loader.submit([]() -> int { throw std::runtime_error("bad frame"); });
    EXPECT_THROW(failing.get(), std::runtime_error);
    // Queued but never waited for: runs before the loader stops.
    for (int i = 6; i < 9; ++i) {
      (void)loader.submit([&, i] {
        ran_on.push_back(std::this_thread::get_id());
        order.push_back(i);
        return i;
      });
    }
  }
  ASSERT_EQ(order.size(), 9u);
  for (int i = 0; i < 9; ++i) EXPECT_EQ(order[static_cast<std::size_t>(i)], i);
  for (const auto& id : ran_on) {
    EXPECT_EQ(id, ran_on.front());
    EXPECT_NE(id, std::this_thread::get_id());
  }
}

}  // namespace
