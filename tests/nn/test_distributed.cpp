// Data-parallel training (lde/nn/distributed.hpp): DistributedSampler shards, the rendezvous
// options, and two ranks on 127.0.0.1 (threads of this process, each its own Gloo rank) against
// one process that computes the two half-batches and averages their gradients.
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <exception>
#include <filesystem>
#include <numbers>
#include <random>
#include <set>
#include <thread>

#include "lde/core/error.hpp"
#include "lde/nn/checkpoint.hpp"
#include "lde/nn/distributed.hpp"
#include "lde/nn/train.hpp"
// The loop's seeded epoch plan: the reference below draws the very order the trainer draws.
#include "../../src/nn/train_loop.hpp"

namespace {

namespace fs = std::filesystem;
using lde::nn::Distributed;
using lde::nn::DistributedOptions;

const lde::core::BevRange kRange{-25.6, 25.6, -25.6, 25.6};

lde::nn::DetectorConfig tiny() {
  return lde::nn::load_config(fs::path(LDE_SOURCE_DIR) / "configs" / "profiles" / "tiny.yaml");
}

fs::path temp_dir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("lde_test_dist_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

int free_port() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t len = sizeof(addr);
  EXPECT_EQ(::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)), 0);
  EXPECT_EQ(::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len), 0);
  ::close(fd);
  return ntohs(addr.sin_port);
}

// Ground points and a few box-shaped cars (points on their sides and tops), sensor at the origin.
lde::nn::TrainSample make_frame(unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  lde::nn::TrainSample s;
  s.key = "synthetic/" + std::to_string(seed);
  const double ground = -1.9;
  for (double x = -25; x < 25; x += 1.1) {
    for (double y = -25; y < 25; y += 1.1) {
      s.cloud.push_back(float(x + 0.3 * u(rng)), float(y + 0.3 * u(rng)), float(ground + 0.02 * u(rng)), 0.2f);
    }
  }
  for (int k = 0; k < 3; ++k) {
    lde::core::Box3D b{-18 + 12 * k + 3 * u(rng), -15 + 30 * u(rng), 0, 4.3, 1.8, 1.5,
                       -std::numbers::pi + 2 * std::numbers::pi * u(rng)};
    b.z = ground + b.h / 2;
    s.boxes.push_back(b);
    const double c = std::cos(b.yaw), sn = std::sin(b.yaw);
    for (int i = 0; i < 300; ++i) {
      const double lx = (u(rng) - 0.5) * b.l, ly = (u(rng) < 0.5 ? -0.5 : 0.5) * b.w;
      const double lz = (u(rng) - 0.5) * b.h;
      s.cloud.push_back(float(b.x + c * lx - sn * ly), float(b.y + sn * lx + c * ly), float(b.z + lz), 0.6f);
    }
  }
  return s;
}

std::vector<lde::nn::TrainSample> frames(int n) {
  std::vector<lde::nn::TrainSample> v;
  for (int i = 0; i < n; ++i) v.push_back(make_frame(100 + i));
  return v;
}

/// Runs f(rank, group) on `world` threads, each a rank of one Gloo group on 127.0.0.1; rethrows the
/// first exception.
template <class F>
void run_ranks(int world, double timeout_s, F&& f) {
  const int port = free_port();
  std::vector<std::exception_ptr> errors(world);
  std::vector<std::thread> threads;
  for (int r = 0; r < world; ++r) {
    threads.emplace_back([&, r] {
      try {
        DistributedOptions o;
        o.master_addr = "127.0.0.1";
        o.master_port = port;
        o.world_size = world;
        o.rank = r;
        o.timeout_s = timeout_s;
        Distributed group(o);
        f(r, group);
      } catch (...) {
        errors[r] = std::current_exception();
      }
    });
  }
  for (auto& t : threads) t.join();
  for (auto& e : errors) {
    if (e) std::rethrow_exception(e);
  }
}

/// Intra-op threads at 1 for the test (reproducible sums), restored after.
struct OneThread {
  int before = torch::get_num_threads();
  OneThread() { torch::set_num_threads(1); }
  ~OneThread() { torch::set_num_threads(before); }
};

void copy_weights(lde::nn::PointPillars& from, lde::nn::PointPillars& to) {
  torch::NoGradGuard g;
  auto a = from->parameters(), b = to->parameters();
  for (std::size_t i = 0; i < a.size(); ++i) b[i].copy_(a[i]);
  auto x = from->buffers(), y = to->buffers();
  for (std::size_t i = 0; i < x.size(); ++i) y[i].copy_(x[i]);
}

double max_abs_diff(const std::vector<torch::Tensor>& a, const std::vector<torch::Tensor>& b) {
  double m = 0;
  for (std::size_t i = 0; i < a.size(); ++i) m = std::max(m, (a[i] - b[i]).abs().max().item<double>());
  return m;
}

bool bit_identical(const std::vector<torch::Tensor>& a, const std::vector<torch::Tensor>& b) {
  if (a.size() != b.size()) return false;
  for (std::size_t i = 0; i < a.size(); ++i) {
    if (!torch::equal(a[i], b[i])) return false;
  }
  return true;
}

}  // namespace

TEST(Distributed, ShardsAreEqualSizedDisjointAndCoverTheEpoch) {
  for (std::size_t n : {1u, 2u, 7u, 8u, 9u, 100u}) {
    for (int world : {1, 2, 3, 4}) {
      const std::size_t per_rank = (n + world - 1) / world;
      std::vector<int> seen(n, 0);
      for (int r = 0; r < world; ++r) {
        const auto pos = lde::nn::shard_positions(n, r, world);
        ASSERT_EQ(pos.size(), per_rank) << "n " << n << " world " << world;  // equal steps per rank
        for (auto q : pos) {
          ASSERT_LT(q, n);
          ++seen[q];
        }
      }
      // Every position read; only DistributedSampler's padding (the order's first
      // per_rank*world - n positions, the order repeated when n < world) is read again.
      const std::size_t total = per_rank * world;
      for (std::size_t q = 0; q < n; ++q) {
        const int expected = static_cast<int>(total / n + (q < total % n ? 1 : 0));
        EXPECT_EQ(seen[q], expected) << n << " " << world << " " << q;
        if (n >= static_cast<std::size_t>(world)) {
          EXPECT_LE(seen[q], 2);
        }
      }
    }
  }
  // torch's DistributedSampler for 5 samples over 2 ranks: [0, 2, 4] and [1, 3, 0].
  EXPECT_EQ(lde::nn::shard_positions(5, 0, 2), (std::vector<std::size_t>{0, 2, 4}));
  EXPECT_EQ(lde::nn::shard_positions(5, 1, 2), (std::vector<std::size_t>{1, 3, 0}));
  EXPECT_THROW((void)lde::nn::shard_positions(5, 2, 2), lde::UsageError);
}

TEST(Distributed, RendezvousOptionsFromTheEnvironmentAndUrl) {
  ::unsetenv("WORLD_SIZE");
  EXPECT_FALSE(lde::nn::distributed_from_env().has_value());
  ::setenv("WORLD_SIZE", "4", 1);
  ::setenv("RANK", "3", 1);
  ::setenv("LOCAL_RANK", "1", 1);
  ::setenv("MASTER_ADDR", "10.1.2.3", 1);
  ::setenv("MASTER_PORT", "29511", 1);
  auto o = lde::nn::distributed_from_env();
  ASSERT_TRUE(o.has_value());
  EXPECT_EQ(o->world_size, 4);
  EXPECT_EQ(o->rank, 3);
  EXPECT_EQ(o->local_rank, 1);
  EXPECT_EQ(o->master_addr, "10.1.2.3");
  EXPECT_EQ(o->master_port, 29511);
  ::setenv("RANK", "4", 1);  // outside the world
  EXPECT_THROW((void)lde::nn::distributed_from_env(), lde::UsageError);
  ::setenv("RANK", "x1", 1);
  try {
    (void)lde::nn::distributed_from_env();
    ADD_FAILURE() << "no error for RANK=x1";
  } catch (const lde::UsageError& e) {
    EXPECT_NE(std::string(e.what()).find("RANK"), std::string::npos) << e.what();
  }
  ::setenv("RANK", "0", 1);
  ::unsetenv("MASTER_PORT");
  EXPECT_THROW((void)lde::nn::distributed_from_env(), lde::UsageError);
  for (const char* v : {"WORLD_SIZE", "RANK", "LOCAL_RANK", "MASTER_ADDR"}) ::unsetenv(v);

  DistributedOptions d;
  lde::nn::parse_dist_url("tcp://node7.cluster:23456", d);
  EXPECT_EQ(d.master_addr, "node7.cluster");
  EXPECT_EQ(d.master_port, 23456);
  EXPECT_THROW(lde::nn::parse_dist_url("node7:23456", d), lde::UsageError);
  EXPECT_THROW(lde::nn::parse_dist_url("tcp://node7", d), lde::UsageError);
  EXPECT_THROW(lde::nn::parse_dist_url("tcp://node7:x", d), lde::UsageError);
}

TEST(Distributed, CollectivesAverageBroadcastAndAgree) {
  if (!lde::nn::distributed_available()) GTEST_SKIP() << "built without c10d/Gloo (libgloo-dev)";
  std::vector<std::vector<torch::Tensor>> params(2);
  std::vector<double> losses(2);
  std::vector<int> any_false(2), any_true(2);
  run_ranks(2, 30, [&](int r, Distributed& d) {
    // Rank-specific values; the second parameter has a gradient on rank 1 only, the third on none.
    auto a = torch::full({3, 2}, 1.0f + r).requires_grad_();
    auto b = torch::full({5}, 7.0f * (r + 1)).requires_grad_();
    auto c = torch::zeros({2}).requires_grad_();
    a.mutable_grad() = torch::arange(6, torch::kFloat32).reshape({3, 2}) * (r + 1);
    if (r == 1) b.mutable_grad() = torch::full({5}, 4.0f);
    d.broadcast({a, b});
    losses[r] = d.average_gradients({a, b, c}, /*loss=*/1.0 + 2.0 * r);
    any_false[r] = d.any(false);
    any_true[r] = d.any(r == 1);
    d.check_same(42, "a constant");
    params[r] = {a.detach().clone(), b.detach().clone(), a.grad().clone(), b.grad().clone()};
    EXPECT_FALSE(c.grad().defined());  // missing on every rank: stays missing
    EXPECT_THROW(d.check_same(r, "the rank"), lde::Error);
  });
  for (int r = 0; r < 2; ++r) {
    EXPECT_TRUE(torch::equal(params[r][0], torch::full({3, 2}, 1.0f))) << "broadcast from rank 0";
    EXPECT_TRUE(torch::equal(params[r][1], torch::full({5}, 7.0f)));
    EXPECT_TRUE(torch::allclose(params[r][2], torch::arange(6, torch::kFloat32).reshape({3, 2}) * 1.5));
    EXPECT_TRUE(torch::allclose(params[r][3], torch::full({5}, 2.0f)));  // (0 + 4) / 2
    EXPECT_DOUBLE_EQ(losses[r], 2.0);
    EXPECT_EQ(any_false[r], 0);
    EXPECT_EQ(any_true[r], 1);
  }
}

TEST(Distributed, ARankThatLeavesOrHangsFailsTheOtherWithinTheTimeout) {
  if (!lde::nn::distributed_available()) GTEST_SKIP() << "built without c10d/Gloo (libgloo-dev)";
  for (const bool hang : {false, true}) {
    std::string message;
    const auto t0 = std::chrono::steady_clock::now();
    double failed_after_s = 0;
    run_ranks(2, /*timeout_s=*/2.0, [&](int r, Distributed& d) {
      d.barrier();
      if (r == 1) {
        // Leaves (its group closes its connections) or stops answering for longer than the timeout.
        if (hang) std::this_thread::sleep_for(std::chrono::milliseconds(4500));
        return;
      }
      auto p = torch::ones({1000}).requires_grad_();
      p.mutable_grad() = torch::ones({1000});
      try {
        (void)d.average_gradients({p}, 1.0);
        ADD_FAILURE() << "the all-reduce did not fail (hang " << hang << ")";
      } catch (const lde::Error& e) {
        message = e.what();
        failed_after_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      }
    });
    EXPECT_NE(message.find("gradient all-reduce"), std::string::npos) << message;
    EXPECT_NE(message.find("rank 0 of 2"), std::string::npos) << message;
    EXPECT_LT(failed_after_s, 4.0) << "not within the 2 s timeout: " << message;  // a hang guard
  }
}

// The acceptance test: two ranks, K steps, bit-identical parameters on both, equal within
// 1e-5 to one process that computes both ranks' half-batches and averages their gradients.
TEST(Distributed, TwoRanksMatchOneProcessAveragingTheHalfBatches) {
  if (!lde::nn::distributed_available()) GTEST_SKIP() << "built without c10d/Gloo (libgloo-dev)";
  OneThread one_thread;
  lde::nn::DetectorConfig config = tiny();
  config.train.batch_size = 2;  // per rank
  const int n = 9;              // odd: rank 1's shard ends with DistributedSampler's padding
  const lde::nn::VectorSamples samples(frames(n));
  const fs::path dir = temp_dir("equal");

  // Different initial weights per rank: rank 0's must win (broadcast at the start).
  torch::manual_seed(1);
  lde::nn::PointPillars m0(config);
  torch::manual_seed(2);
  lde::nn::PointPillars m1(config);
  lde::nn::PointPillars ref(config);
  copy_weights(m0, ref);
  std::vector<lde::nn::PointPillars> models{m0, m1};

  const int epochs = 2;
  std::vector<lde::nn::TrainResult> results(2);
  run_ranks(2, 60, [&](int r, Distributed& d) {
    lde::nn::TrainRunOptions o;
    o.epochs = epochs;
    o.out = dir / "dist.pt";
    o.range = kRange;
    o.show_progress = false;
    o.distributed = &d;
    results[r] = lde::nn::train_detector(samples, config, o, models[r]);
  });
  // ceil(9 / 2) = 5 samples per rank, batches of 2: 3 steps per epoch.
  ASSERT_EQ(results[0].state.step, 3 * epochs);
  ASSERT_EQ(results[1].state.step, 3 * epochs);
  EXPECT_EQ(results[0].state.world_size, 2);
  EXPECT_TRUE(bit_identical(m0->parameters(), m1->parameters())) << "the ranks' parameters differ";
  EXPECT_EQ(results[0].losses, results[1].losses);  // the mean loss over the ranks, on both

  // The reference: the same seeded plans, each rank's half-batch forward and backward separately,
  // gradients averaged, clipped, one Adam step.
  const auto& tc = config.train;
  std::mt19937_64 rng(tc.seed);
  torch::optim::Adam opt(ref->parameters(), torch::optim::AdamOptions(tc.lr).weight_decay(tc.weight_decay));
  const auto grid = lde::nn::pillar_grid(kRange, config);
  const auto anchors = lde::nn::make_anchors(grid, config);
  const auto params = ref->parameters();
  std::vector<double> ref_losses;
  ref->train();
  for (int e = 0; e < epochs; ++e) {
    const auto plan = lde::nn::detail::plan_epoch(n, rng);
    std::vector<std::vector<std::size_t>> shard{lde::nn::shard_positions(n, 0, 2),
                                                lde::nn::shard_positions(n, 1, 2)};
    for (std::size_t s = 0; s < 3; ++s) {
      std::vector<torch::Tensor> sum(params.size());
      double loss_sum = 0;
      for (int r = 0; r < 2; ++r) {
        std::vector<lde::nn::Pillars> pillars;
        std::vector<lde::nn::AnchorTargets> targets;
        for (std::size_t k = 2 * s; k < std::min<std::size_t>(shard[r].size(), 2 * s + 2); ++k) {
          const std::size_t q = shard[r][k];
          lde::nn::TrainSample sample = samples.sample(plan.order[q]);
          std::mt19937_64 aug(plan.seed[q]);
          lde::nn::augment(sample, tc.augment, aug);
          pillars.push_back(lde::nn::pillarize(sample.cloud, grid, config.pillar));
          targets.push_back(lde::nn::assign_targets(anchors, sample.boxes, sample.ignored, config));
        }
        opt.zero_grad();
        const auto out = ref->forward(lde::nn::collate(pillars));
        const auto loss = lde::nn::detection_loss(out, lde::nn::stack_targets(targets), config.loss);
        loss.total.backward();
        loss_sum += loss.total.item<double>();
        for (std::size_t i = 0; i < params.size(); ++i) {
          sum[i] = sum[i].defined() ? sum[i] + params[i].grad() : params[i].grad().clone();
        }
      }
      for (std::size_t i = 0; i < params.size(); ++i) params[i].mutable_grad().copy_(sum[i] / 2.0);
      torch::nn::utils::clip_grad_norm_(params, tc.grad_clip_norm);
      opt.step();
      ref_losses.push_back(loss_sum / 2.0);
    }
  }
  ASSERT_TRUE(tc.augment.enabled);  // the per-position seeds were exercised
  EXPECT_LT(max_abs_diff(m0->parameters(), ref->parameters()), 1e-5);
  ASSERT_EQ(ref_losses.size(), results[0].losses.size());
  for (std::size_t i = 0; i < ref_losses.size(); ++i) EXPECT_NEAR(results[0].losses[i], ref_losses[i], 1e-5);
  // The checkpoint is rank 0's (the only writer) and holds its weights.
  const auto ck = lde::nn::load_checkpoint(dir / "dist.pt", &config);
  EXPECT_TRUE(bit_identical(ck.model->parameters(), m0->parameters()));
  fs::remove_all(dir);
}

TEST(Distributed, ResumedRunEndsLikeAnUninterruptedOne) {
  if (!lde::nn::distributed_available()) GTEST_SKIP() << "built without c10d/Gloo (libgloo-dev)";
  OneThread one_thread;
  lde::nn::DetectorConfig config = tiny();
  config.train.batch_size = 1;
  const lde::nn::VectorSamples samples(frames(6));  // 3 steps per rank and epoch
  const fs::path dir = temp_dir("resume");
  auto train = [&](const fs::path& out, std::int64_t max_steps, bool resume) {
    run_ranks(2, 60, [&](int r, Distributed& d) {
      lde::nn::TrainRunOptions o;
      o.epochs = 2;
      o.out = out;
      o.range = kRange;
      o.show_progress = false;
      o.max_steps = max_steps;
      o.resume = resume;
      o.distributed = &d;
      torch::manual_seed(static_cast<std::uint64_t>(10 + r));  // rank 0's fresh weights must win
      (void)lde::nn::train_detector(samples, config, o, lde::nn::PointPillars(config));
    });
  };
  train(dir / "whole.pt", 0, false);
  train(dir / "parts.pt", 4, false);  // stops mid-epoch 2
  {
    // A mid-epoch checkpoint of 2 ranks does not continue in one process.
    lde::nn::TrainRunOptions o;
    o.epochs = 2;
    o.out = dir / "parts.pt";
    o.range = kRange;
    o.show_progress = false;
    o.resume = true;
    EXPECT_THROW((void)lde::nn::train_detector(samples, config, o), lde::UsageError);
  }
  train(dir / "parts.pt", 0, true);
  const auto whole = lde::nn::load_checkpoint(dir / "whole.pt", &config);
  const auto parts = lde::nn::load_checkpoint(dir / "parts.pt", &config);
  ASSERT_TRUE(whole.state && parts.state);
  EXPECT_EQ(parts.state->step, 6);
  EXPECT_EQ(parts.state->step, whole.state->step);
  EXPECT_TRUE(bit_identical(whole.model->parameters(), parts.model->parameters()));
  EXPECT_TRUE(bit_identical(whole.model->buffers(), parts.model->buffers()));
  fs::remove_all(dir);
}
