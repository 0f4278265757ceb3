// Data-parallel training (lde/nn/distributed.hpp): DistributedSampler shards, the rendezvous
// options, the collectives (two ranks as threads of this process, each its own Gloo rank), and
// training: two ranks on 127.0.0.1 as two processes (this binary started again in its rank mode,
// main() below, with torchrun's environment) against one process that computes the two
// half-batches and averages their gradients, and a resumed run against an uninterrupted one.
//
// Training ranks are processes, not threads: LibTorch's RNG (which initialises the weights), its
// thread pool size and the Gloo groups are per process, as they are for `lde launch`. Two ranks
// as threads of one process drew their initial weights from one global generator, reseeded by
// both (the trainer seeds it in begin_run), so rank 0's weights depended on the interleaving and
// the resumed run failed about half the time.
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <signal.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <filesystem>
#include <map>
#include <numbers>
#include <random>
#include <set>
#include <string_view>
#include <thread>

#include "lde/core/error.hpp"
#include "lde/nn/batchnorm.hpp"
#include "lde/nn/checkpoint.hpp"
#include "lde/nn/distributed.hpp"
#include "lde/nn/tensor.hpp"
#include "lde/nn/torch_log.hpp"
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

// ---------------------------------------------------------------------------------------------
// Training ranks as processes

constexpr std::string_view kRankMode = "--lde-test-train-rank";  // argv[1] of a rank process

/// One rank's training run: the key=value arguments of a rank process.
struct RankRun {
  int frames = 6;          // synthetic frames make_frame(100 ...)
  int batch_size = 1;      // per rank
  int epochs = 2;
  std::int64_t max_steps = 0;
  bool resume = false;
  bool sync_bn = true;     // TrainRunOptions::sync_batchnorm
  unsigned init_seed = 1;  // torch::manual_seed(init_seed + rank) before the rank's fresh model
  fs::path out;            // the checkpoint (rank 0 alone writes it)
  fs::path dump;           // rank r writes what it trained to dump_path(dump, r)

  [[nodiscard]] std::vector<std::string> args() const {
    return {"frames=" + std::to_string(frames), "batch_size=" + std::to_string(batch_size),
            "epochs=" + std::to_string(epochs), "max_steps=" + std::to_string(max_steps),
            std::string("resume=") + (resume ? "1" : "0"), std::string("sync_bn=") + (sync_bn ? "1" : "0"),
            "init_seed=" + std::to_string(init_seed),
            "out=" + out.string(), "dump=" + dump.string()};
  }
};

fs::path dump_path(const fs::path& dump, int rank) {
  return dump.string() + ".rank" + std::to_string(rank);
}

/// What a rank process trained: its final parameters and buffers, the losses of its steps, the
/// step and world size of its final state.
struct RankDump {
  std::vector<torch::Tensor> parameters, buffers;
  std::vector<double> losses;
  std::int64_t step = 0, world_size = 0;
};

RankDump load_dump(const fs::path& dump, int rank) {
  std::vector<torch::Tensor> t;
  torch::load(t, dump_path(dump, rank).string());
  // [counts (4: parameters, buffers, step, world size), parameters..., buffers..., losses]
  const auto counts = t.at(0);
  const auto np = counts[0].item<std::int64_t>(), nb = counts[1].item<std::int64_t>();
  RankDump d;
  d.parameters.assign(t.begin() + 1, t.begin() + 1 + np);
  d.buffers.assign(t.begin() + 1 + np, t.begin() + 1 + np + nb);
  const auto losses = t.at(static_cast<std::size_t>(1 + np + nb));
  d.losses.assign(losses.data_ptr<double>(), losses.data_ptr<double>() + losses.numel());
  d.step = counts[2].item<std::int64_t>();
  d.world_size = counts[3].item<std::int64_t>();
  return d;
}

/// The rank process (main() with argv[1] == kRankMode): joins the group from torchrun's
/// environment, trains the RankRun of argv[2...], dumps. Exit code 0, or 1 with the error.
int train_rank_main(int argc, char** argv) {
  try {
    std::map<std::string, std::string> kv;
    for (int i = 2; i < argc; ++i) {
      const std::string a = argv[i];
      const auto eq = a.find('=');
      if (eq == std::string::npos) throw lde::UsageError("'" + a + "' is not key=value");
      kv[a.substr(0, eq)] = a.substr(eq + 1);
    }
    RankRun run;
    run.frames = std::stoi(kv.at("frames"));
    run.batch_size = std::stoi(kv.at("batch_size"));
    run.epochs = std::stoi(kv.at("epochs"));
    run.max_steps = std::stoll(kv.at("max_steps"));
    run.resume = kv.at("resume") == "1";
    run.sync_bn = kv.at("sync_bn") == "1";
    run.init_seed = static_cast<unsigned>(std::stoul(kv.at("init_seed")));
    run.out = kv.at("out");
    run.dump = kv.at("dump");

    lde::nn::init_torch_logging();
    (void)lde::nn::set_torch_threads(1);  // reproducible sums
    const auto env = lde::nn::distributed_from_env();
    if (!env) throw lde::UsageError("WORLD_SIZE is not set");
    Distributed group(*env);
    lde::nn::DetectorConfig config = tiny();
    config.train.batch_size = run.batch_size;
    const lde::nn::VectorSamples samples(frames(run.frames));
    lde::nn::TrainRunOptions o;
    o.epochs = run.epochs;
    o.out = run.out;
    o.range = kRange;
    o.show_progress = false;
    o.max_steps = run.max_steps;
    o.resume = run.resume;
    o.distributed = &group;
    o.sync_batchnorm = run.sync_bn;
    // The model trained is this fresh one, or the checkpoint's when resuming: its tensors, taken
    // when the loop starts an epoch, are the ones the optimizer updates in place.
    std::vector<torch::Tensor> parameters, buffers;
    o.on_epoch_begin = [&](const lde::nn::EpochEvent& ev) {
      parameters = ev.model->parameters();
      buffers = ev.model->buffers();
    };
    // Different fresh weights per rank: rank 0's must win (broadcast at the start).
    torch::manual_seed(run.init_seed + static_cast<unsigned>(group.rank()));
    const lde::nn::TrainResult result =
        lde::nn::train_detector(samples, config, o, lde::nn::PointPillars(config));

    const std::vector<std::int64_t> counts{static_cast<std::int64_t>(parameters.size()),
                                           static_cast<std::int64_t>(buffers.size()),
                                           static_cast<std::int64_t>(result.state.step),
                                           static_cast<std::int64_t>(result.state.world_size)};
    std::vector<torch::Tensor> t{torch::tensor(counts, torch::kInt64)};
    for (const auto& p : parameters) t.push_back(p.detach().clone());
    for (const auto& b : buffers) t.push_back(b.detach().clone());
    t.push_back(torch::tensor(result.losses, torch::kFloat64));
    torch::save(t, dump_path(run.dump, group.rank()).string());
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "test rank process: %s\n", e.what());
    return 1;
  }
}

/// Starts `world` rank processes of `run` (this binary in its rank mode) with torchrun's
/// environment on 127.0.0.1 and waits for them; kills them all when one fails or after
/// `timeout_s`. Returns "" when every rank exited with 0, else what went wrong.
std::string run_rank_processes(int world, const RankRun& run, double timeout_s = 50) {
  const std::string exe = fs::read_symlink("/proc/self/exe").string();
  const std::string port = std::to_string(free_port());
  std::vector<pid_t> pids;
  for (int r = 0; r < world; ++r) {
    std::vector<std::string> args{exe, std::string(kRankMode)};
    for (auto& a : run.args()) args.push_back(a);
    std::vector<std::string> env;
    for (char** e = environ; *e; ++e) {
      const std::string_view v(*e);
      const bool ours = v.starts_with("MASTER_ADDR=") || v.starts_with("MASTER_PORT=") ||
                        v.starts_with("WORLD_SIZE=") || v.starts_with("RANK=") ||
                        v.starts_with("LOCAL_RANK=");
      if (!ours) env.emplace_back(v);
    }
    for (const auto& kv : {std::pair<const char*, std::string>{"MASTER_ADDR", "127.0.0.1"},
                           {"MASTER_PORT", port}, {"WORLD_SIZE", std::to_string(world)},
                           {"RANK", std::to_string(r)}, {"LOCAL_RANK", std::to_string(r)}}) {
      env.push_back(std::string(kv.first) + "=" + kv.second);
    }
    std::vector<char*> argv, envp;
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    for (auto& e : env) envp.push_back(e.data());
    envp.push_back(nullptr);
    pid_t pid = 0;
    if (const int err = ::posix_spawn(&pid, exe.c_str(), nullptr, nullptr, argv.data(), envp.data())) {
      for (const auto p : pids) ::kill(p, SIGKILL);
      for (const auto p : pids) ::waitpid(p, nullptr, 0);
      return "posix_spawn: " + std::string(std::strerror(err));
    }
    pids.push_back(pid);
  }
  std::string failure;
  std::vector<bool> done(pids.size(), false);
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  for (std::size_t left = pids.size(); left > 0;) {
    for (std::size_t r = 0; r < pids.size(); ++r) {
      int status = 0;
      if (done[r] || ::waitpid(pids[r], &status, WNOHANG) != pids[r]) continue;
      done[r] = true;
      --left;
      if (!(WIFEXITED(status) && WEXITSTATUS(status) == 0) && failure.empty()) {
        failure = "rank " + std::to_string(r) + " ended with status " + std::to_string(status);
      }
    }
    const bool late = std::chrono::steady_clock::now() > deadline;
    if (late && failure.empty()) failure = "the ranks did not finish within " + std::to_string(timeout_s) + " s";
    if (!failure.empty()) {
      for (std::size_t r = 0; r < pids.size(); ++r) {
        if (!done[r]) ::kill(pids[r], SIGKILL);
      }
      for (std::size_t r = 0; r < pids.size(); ++r) {
        if (!done[r]) ::waitpid(pids[r], nullptr, 0);
      }
      return failure;
    }
    if (left > 0) std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return failure;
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
// 1e-5 to one process that computes both ranks' half-batches and averages their gradients — with
// BatchNorm local to each rank (--local-bn), which is what makes the half-batches separate.
TEST(Distributed, TwoRanksMatchOneProcessAveragingTheHalfBatches) {
  if (!lde::nn::distributed_available()) GTEST_SKIP() << "built without c10d/Gloo (libgloo-dev)";
  OneThread one_thread;
  lde::nn::DetectorConfig config = tiny();
  config.train.batch_size = 2;  // per rank
  const int n = 9;              // odd: rank 1's shard ends with DistributedSampler's padding
  const lde::nn::VectorSamples samples(frames(n));
  const fs::path dir = temp_dir("equal");

  const int epochs = 2;
  RankRun run;
  run.frames = n;
  run.batch_size = 2;
  run.epochs = epochs;
  run.init_seed = 1;  // rank r's fresh weights from seed 1 + r: rank 0's must win
  run.sync_bn = false;
  run.out = dir / "dist.pt";
  run.dump = dir / "dump";
  ASSERT_EQ(run_rank_processes(2, run), "");
  const RankDump d0 = load_dump(run.dump, 0), d1 = load_dump(run.dump, 1);
  // ceil(9 / 2) = 5 samples per rank, batches of 2: 3 steps per epoch.
  ASSERT_EQ(d0.step, 3 * epochs);
  ASSERT_EQ(d1.step, 3 * epochs);
  EXPECT_EQ(d0.world_size, 2);
  EXPECT_TRUE(bit_identical(d0.parameters, d1.parameters)) << "the ranks' parameters differ";
  EXPECT_EQ(d0.losses, d1.losses);  // the mean loss over the ranks, on both

  // Rank 0's initial weights, drawn as it drew them.
  torch::manual_seed(1);
  lde::nn::PointPillars ref(config);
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
  EXPECT_LT(max_abs_diff(d0.parameters, ref->parameters()), 1e-5);
  ASSERT_EQ(ref_losses.size(), d0.losses.size());
  for (std::size_t i = 0; i < ref_losses.size(); ++i) EXPECT_NEAR(d0.losses[i], ref_losses[i], 1e-5);
  // The checkpoint is rank 0's (the only writer) and holds its weights.
  const auto ck = lde::nn::load_checkpoint(dir / "dist.pt", &config);
  EXPECT_TRUE(bit_identical(ck.model->parameters(), d0.parameters));
  EXPECT_TRUE(bit_identical(ck.model->buffers(), d0.buffers));
  fs::remove_all(dir);
}

// SyncBN against one BatchNorm over the ranks' inputs concatenated: outputs, input and parameter
// gradients, running statistics; BN1d with unequal row counts (one rank empty in the second case)
// and BN2d in channels-last, as the PFN and the backbone run it.
TEST(Distributed, SyncBatchNormIsOneBatchNormOverAllRanks) {
  if (!lde::nn::distributed_available()) GTEST_SKIP() << "built without c10d/Gloo (libgloo-dev)";
  OneThread one_thread;
  torch::manual_seed(3);
  struct Case {
    std::string name;
    std::vector<torch::Tensor> x;  // per rank
  };
  const int c = 4;
  std::vector<Case> cases{
      {"bn1d", {torch::randn({3, c}) * 2 + 5, torch::randn({5, c}) * 0.5 - 1}},
      {"bn1d, rank 1 empty", {torch::randn({6, c}) + 3, torch::zeros({0, c})}},
      {"bn2d channels-last",
       {(torch::randn({1, c, 5, 6}) + 2).contiguous(torch::MemoryFormat::ChannelsLast),
        (torch::randn({2, c, 5, 6}) * 3).contiguous(torch::MemoryFormat::ChannelsLast)}},
  };
  for (const auto& k : cases) {
    SCOPED_TRACE(k.name);
    const bool is2d = k.x[0].dim() == 4;
    std::vector<torch::Tensor> w_out;  // the loss of rank r: Σ y_r · w_out[r]
    for (const auto& x : k.x) w_out.push_back(torch::randn(x.sizes()));
    auto make_bn = [&](auto& holder) {
      holder->weight.data().copy_(torch::linspace(0.5, 2.0, c));
      holder->bias.data().copy_(torch::linspace(-1.0, 1.0, c));
      holder->running_mean.fill_(0.3);
      holder->running_var.fill_(2.0);
    };
    struct Out {
      torch::Tensor y, dx, dw, db, mean, var;
    };
    std::vector<Out> ranks(2);
    run_ranks(2, 30, [&](int r, Distributed& group) {
      const lde::nn::SyncBatchNormScope scope(group);
      const auto x = k.x[static_cast<std::size_t>(r)].clone().requires_grad_(true);
      torch::Tensor y, w, b, mean, var;
      if (is2d) {
        torch::nn::BatchNorm2d bn(torch::nn::BatchNorm2dOptions(c).eps(1e-3).momentum(0.1));
        make_bn(bn);
        y = lde::nn::batch_norm(*bn, x);
        (y * w_out[static_cast<std::size_t>(r)]).sum().backward();
        w = bn->weight.grad(), b = bn->bias.grad(), mean = bn->running_mean, var = bn->running_var;
      } else {
        torch::nn::BatchNorm1d bn(torch::nn::BatchNorm1dOptions(c).eps(1e-3).momentum(0.1));
        make_bn(bn);
        y = lde::nn::batch_norm(*bn, x);
        (y * w_out[static_cast<std::size_t>(r)]).sum().backward();
        w = bn->weight.grad(), b = bn->bias.grad(), mean = bn->running_mean, var = bn->running_var;
      }
      EXPECT_EQ(y.is_contiguous(torch::MemoryFormat::ChannelsLast), is2d);
      ranks[static_cast<std::size_t>(r)] = {y.detach(), x.grad(), w, b, mean.clone(), var.clone()};
    });
    // The reference: LibTorch's own BatchNorm over both ranks' inputs, the sum of both losses.
    const auto x = torch::cat({k.x[0], k.x[1]}).requires_grad_(true);
    torch::Tensor y, dw, db, mean, var;
    const auto loss_of = [&](const torch::Tensor& out) {
      const auto n0 = k.x[0].size(0);
      return (out.narrow(0, 0, n0) * w_out[0]).sum() + (out.narrow(0, n0, out.size(0) - n0) * w_out[1]).sum();
    };
    if (is2d) {
      torch::nn::BatchNorm2d bn(torch::nn::BatchNorm2dOptions(c).eps(1e-3).momentum(0.1));
      make_bn(bn);
      y = bn->forward(x);
      loss_of(y).backward();
      dw = bn->weight.grad(), db = bn->bias.grad(), mean = bn->running_mean, var = bn->running_var;
    } else {
      torch::nn::BatchNorm1d bn(torch::nn::BatchNorm1dOptions(c).eps(1e-3).momentum(0.1));
      make_bn(bn);
      y = bn->forward(x);
      loss_of(y).backward();
      dw = bn->weight.grad(), db = bn->bias.grad(), mean = bn->running_mean, var = bn->running_var;
    }
    const auto n0 = k.x[0].size(0);
    const auto yy = torch::cat({ranks[0].y, ranks[1].y});
    const auto dx = torch::cat({ranks[0].dx, ranks[1].dx});
    EXPECT_LT((yy - y).abs().max().item<double>(), 1e-5);
    EXPECT_LT((dx - x.grad()).abs().max().item<double>(), 1e-5);
    // Each rank keeps its own loss's weight and bias gradients: their sum is the whole loss's.
    EXPECT_LT((ranks[0].dw + ranks[1].dw - dw).abs().max().item<double>(), 1e-5);
    EXPECT_LT((ranks[0].db + ranks[1].db - db).abs().max().item<double>(), 1e-5);
    for (const auto& rk : ranks) {
      EXPECT_LT((rk.mean - mean).abs().max().item<double>(), 1e-6);
      EXPECT_LT((rk.var - var).abs().max().item<double>(), 1e-5);
    }
    EXPECT_GT(n0, 0);
  }
}

// The detector's gradient under SyncBN: two ranks (threads), two frames each, gradients averaged,
// against one model computing the four frames as one batch — the same gradient, up to rounding.
TEST(Distributed, SyncBatchNormGivesTheWholeBatchGradient) {
  if (!lde::nn::distributed_available()) GTEST_SKIP() << "built without c10d/Gloo (libgloo-dev)";
  OneThread one_thread;
  const lde::nn::DetectorConfig config = tiny();
  const auto grid = lde::nn::pillar_grid(kRange, config);
  const auto anchors = lde::nn::make_anchors(grid, config);
  const auto samples = frames(4);
  std::vector<lde::nn::Pillars> pillars;
  std::vector<lde::nn::AnchorTargets> targets;
  for (const auto& f : samples) {
    pillars.push_back(lde::nn::pillarize(f.cloud, grid, config.pillar));
    targets.push_back(lde::nn::assign_targets(anchors, f.boxes, f.ignored, config));
  }
  auto gradients = [&](lde::nn::PointPillars& model, std::size_t first, std::size_t count) {
    model->train();
    model->zero_grad();
    const auto out = model->forward(lde::nn::collate(std::span(pillars).subspan(first, count)));
    const auto loss = lde::nn::detection_loss(out, lde::nn::stack_targets(std::span(targets).subspan(first, count)),
                                              config.loss);
    loss.total.backward();
    return loss.total.item<double>();
  };
  std::vector<lde::nn::PointPillars> models;
  for (int k = 0; k < 3; ++k) {
    torch::manual_seed(5);
    models.emplace_back(config);
  }
  const double whole_loss = gradients(models[2], 0, 4);
  std::vector<double> mean_loss(2);
  run_ranks(2, 30, [&](int r, Distributed& group) {
    auto& model = models[static_cast<std::size_t>(r)];
    double loss = 0;
    {
      const lde::nn::SyncBatchNormScope scope(group);
      loss = gradients(model, 2 * static_cast<std::size_t>(r), 2);
    }
    mean_loss[static_cast<std::size_t>(r)] = group.average_gradients(model->parameters(), loss);
    std::int64_t layers = 0;  // one all-reduce per BN layer in forward, one in backward
    for (const auto& m : model->modules()) {
      layers += m->as<torch::nn::BatchNorm1dImpl>() || m->as<torch::nn::BatchNorm2dImpl>() ? 1 : 0;
    }
    EXPECT_GT(layers, 5);
    EXPECT_EQ(group.batchnorm_stats().calls, 2 * layers);
  });
  EXPECT_NEAR(mean_loss[0], whole_loss, 1e-5);
  EXPECT_EQ(mean_loss[0], mean_loss[1]);
  const auto p0 = models[0]->named_parameters(), p1 = models[1]->named_parameters();
  const auto ref = models[2]->named_parameters();
  for (const auto& kv : ref) {
    SCOPED_TRACE(kv.key());
    const auto& g = kv.value().grad();
    ASSERT_TRUE(g.defined());
    EXPECT_TRUE(torch::equal(p0[kv.key()].grad(), p1[kv.key()].grad()));
    const double scale = std::max(1e-6, g.abs().max().item<double>());
    EXPECT_LT((p0[kv.key()].grad() - g).abs().max().item<double>() / scale, 2e-5);  // 6e-6 seen
  }
}

// SyncBN (the default): two ranks × batch 2 end where one process with batch 4 ends — the same
// frames per step (DistributedSampler's interleaved shards of the one seeded order), the same
// normalisation, the same per-frame loss.
TEST(Distributed, TwoRanksWithSyncBatchNormMatchOneProcessWithTheWholeBatch) {
  if (!lde::nn::distributed_available()) GTEST_SKIP() << "built without c10d/Gloo (libgloo-dev)";
  OneThread one_thread;
  const int n = 8, epochs = 2;  // 4 frames a step: 2 steps per epoch, no padding
  const fs::path dir = temp_dir("syncbn");
  RankRun run;
  run.frames = n;
  run.batch_size = 2;
  run.epochs = epochs;
  run.init_seed = 1;
  run.out = dir / "dist.pt";
  run.dump = dir / "dump";
  ASSERT_EQ(run_rank_processes(2, run), "");
  const RankDump d0 = load_dump(run.dump, 0), d1 = load_dump(run.dump, 1);
  ASSERT_EQ(d0.step, 2 * epochs);
  EXPECT_TRUE(bit_identical(d0.parameters, d1.parameters)) << "the ranks' parameters differ";
  EXPECT_TRUE(bit_identical(d0.buffers, d1.buffers)) << "the ranks' BatchNorm statistics differ";

  lde::nn::DetectorConfig config = tiny();
  config.train.batch_size = 4;
  torch::manual_seed(1);  // rank 0's initial weights
  lde::nn::PointPillars model(config);
  lde::nn::TrainRunOptions o;
  o.epochs = epochs;
  o.out = dir / "one.pt";
  o.range = kRange;
  o.show_progress = false;
  const lde::nn::TrainResult one = lde::nn::train_detector(lde::nn::VectorSamples(frames(n)), config, o, model);
  ASSERT_EQ(one.losses.size(), d0.losses.size());
  for (std::size_t i = 0; i < one.losses.size(); ++i) EXPECT_NEAR(d0.losses[i], one.losses[i], 1e-5);
  // SyncBN sums in another order than LibTorch's BatchNorm: the gradients agree to ~6e-6 of their
  // scale (the test above), and Adam, which divides each gradient by its own running magnitude,
  // turns that into up to ~5e-5 (of lr 2e-3 per step) in a few weights with tiny gradients after
  // 4 steps. A wrong normalisation moves every weight by ~lr per step, and the losses with it.
  const auto ck = lde::nn::load_checkpoint(o.out, &config);
  EXPECT_LT(max_abs_diff(d0.parameters, ck.model->parameters()), 2e-4);
  EXPECT_LT(max_abs_diff(d0.buffers, ck.model->buffers()), 1e-5);
  fs::remove_all(dir);
}

TEST(Distributed, ResumedRunEndsLikeAnUninterruptedOne) {
  if (!lde::nn::distributed_available()) GTEST_SKIP() << "built without c10d/Gloo (libgloo-dev)";
  lde::nn::DetectorConfig config = tiny();
  config.train.batch_size = 1;
  const lde::nn::VectorSamples samples(frames(6));  // 3 steps per rank and epoch
  const fs::path dir = temp_dir("resume");
  auto train = [&](const std::string& name, std::int64_t max_steps, bool resume) {
    RankRun run;
    run.frames = 6;
    run.batch_size = 1;
    run.epochs = 2;
    run.max_steps = max_steps;
    run.resume = resume;
    run.init_seed = 10;  // rank 0's fresh weights must win
    run.out = dir / (name + ".pt");
    run.dump = dir / (name + (resume ? ".resumed" : ""));
    return run_rank_processes(2, run);
  };
  ASSERT_EQ(train("whole", 0, false), "");
  ASSERT_EQ(train("parts", 4, false), "");  // stops mid-epoch 2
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
  ASSERT_EQ(train("parts", 0, true), "");
  const auto whole = lde::nn::load_checkpoint(dir / "whole.pt", &config);
  const auto parts = lde::nn::load_checkpoint(dir / "parts.pt", &config);
  ASSERT_TRUE(whole.state && parts.state);
  EXPECT_EQ(parts.state->step, 6);
  EXPECT_EQ(parts.state->step, whole.state->step);
  EXPECT_TRUE(bit_identical(whole.model->parameters(), parts.model->parameters()));
  EXPECT_TRUE(bit_identical(whole.model->buffers(), parts.model->buffers()));
  // Both ranks of the resumed run continued from the same state: they end bit-identical, as the
  // uninterrupted run's, and its last two steps' losses are the uninterrupted run's.
  const RankDump w1 = load_dump(dir / "whole", 1), p1 = load_dump(dir / "parts.resumed", 1);
  const RankDump p0 = load_dump(dir / "parts.resumed", 0);
  EXPECT_TRUE(bit_identical(p1.parameters, parts.model->parameters()));
  EXPECT_TRUE(bit_identical(w1.parameters, p1.parameters));
  const RankDump w0 = load_dump(dir / "whole", 0);
  ASSERT_EQ(w0.losses.size(), 6u);
  ASSERT_EQ(p0.losses.size(), 2u);
  EXPECT_EQ(p0.losses, std::vector<double>(w0.losses.begin() + 4, w0.losses.end()));
  fs::remove_all(dir);
}

// test_nn's main (the linker then leaves gtest_main's out of libgtest_main.a): a training rank
// process when started as one by run_rank_processes, else GoogleTest's.
int main(int argc, char** argv) {
  if (argc > 1 && std::string_view(argv[1]) == kRankMode) return train_rank_main(argc, argv);
  ::testing::InitGoogleTest(&argc, argv);
  return RUN_ALL_TESTS();
}
