#pragma once
// Data-parallel training across processes and machines (docs/distributed.md): c10d's
// ProcessGroupGloo from Debian's LibTorch, a rendezvous as torchrun's (a TCPStore on rank 0 at
// MASTER_ADDR:MASTER_PORT), DistributedSampler shards of the epoch, parameters broadcast from rank
// 0, gradients averaged in buckets after backward (as DDP's reducer, without the overlap), a
// timeout on every collective. The c10d and Gloo headers stay in distributed.cpp: a build without
// libgloo-dev still compiles this header, and constructing a Distributed then throws a UsageError
// that says so.
//
// BatchNorm: by default the trainers normalise by the statistics of all ranks' batches together
// (SyncBN, lde/nn/batchnorm.hpp: two small all-reduces per BN layer and step), so a run of N ranks
// computes what one process with the whole batch computes; TrainRunOptions::sync_batchnorm = false
// keeps them local to each rank (the running statistics a checkpoint keeps are then rank 0's).
// docs/distributed.md has the details.

#include <chrono>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <torch/torch.h>

namespace lde::nn {

/// Where a rank finds the others and how long it waits for them: torchrun's contract.
struct DistributedOptions {
  std::string master_addr = "127.0.0.1";  // MASTER_ADDR: host of rank 0's TCPStore
  int master_port = 29500;                // MASTER_PORT (torchrun's default)
  int world_size = 1;                     // WORLD_SIZE: ranks in all
  int rank = 0;                           // RANK: 0 .. world_size-1; rank 0 logs and saves
  int local_rank = 0;                     // LOCAL_RANK: rank on this machine (CUDA device index)
  double timeout_s = 300;                 // rendezvous and every collective; a dead or hung rank
                                          //   makes the others fail after at most this long
  std::size_t bucket_bytes = 25u << 20;   // gradient all-reduce buckets (DDP's bucket_cap_mb 25)
  std::string interface;                  // GLOO_SOCKET_IFNAME: Gloo's network interface; empty:
                                          //   loopback when MASTER_ADDR is, else the host name's
};

/// Throws UsageError naming the field for a value out of range.
void validate(const DistributedOptions& options);

/// True when this build has c10d with Gloo (libgloo-dev was found at build time).
[[nodiscard]] bool distributed_available();

/// torchrun's environment: MASTER_ADDR, MASTER_PORT, WORLD_SIZE, RANK, LOCAL_RANK (and
/// GLOO_SOCKET_IFNAME). nullopt when WORLD_SIZE is unset; UsageError naming the variable when one
/// is malformed or RANK/MASTER_* are missing.
[[nodiscard]] std::optional<DistributedOptions> distributed_from_env();

/// Sets master_addr and master_port from "tcp://HOST:PORT"; UsageError otherwise.
void parse_dist_url(const std::string& url, DistributedOptions& options);

/// DistributedSampler (drop_last = false): the positions of an epoch's order of `n` samples that
/// `rank` reads, in order: every world_size-th position from `rank`, over the order padded with its
/// own beginning to a multiple of world_size, so every rank has ceil(n / world_size) samples and
/// takes the same number of steps. The shards are disjoint except for those padding repeats.
[[nodiscard]] std::vector<std::size_t> shard_positions(std::size_t n, int rank, int world_size);

/// What the gradient all-reduce has cost so far (for benchmarks and the closing log line).
struct CollectiveStats {
  std::int64_t calls = 0;  // collectives (average_gradients: one per step)
  std::int64_t bytes = 0;  // payload all-reduced by this rank, summed over the calls
  double seconds = 0;      // wall time in average_gradients (flatten, all-reduce, copy back)
};

/// One rank's membership of the process group. The constructor is the rendezvous (blocks until all
/// world_size ranks have joined, or throws after timeout_s); every method is a collective that all
/// ranks must call in the same order, and throws lde::Error when another rank fails, dies or does
/// not arrive within timeout_s.
class Distributed {
 public:
  explicit Distributed(const DistributedOptions& options);
  ~Distributed();
  Distributed(const Distributed&) = delete;
  Distributed& operator=(const Distributed&) = delete;

  [[nodiscard]] int rank() const { return options_.rank; }
  [[nodiscard]] int world_size() const { return options_.world_size; }
  [[nodiscard]] bool is_main() const { return options_.rank == 0; }
  [[nodiscard]] const DistributedOptions& options() const { return options_; }

  /// Overwrites `tensors` (in place, same order and shapes on every rank) with rank 0's.
  void broadcast(const std::vector<torch::Tensor>& tensors);

  /// After backward: replaces every parameter's gradient by the mean over the ranks (all-reduced in
  /// buckets of options.bucket_bytes; a gradient missing on a rank counts as zero there, and stays
  /// missing where it is missing on every rank). Returns the mean of `loss` over the ranks, reduced
  /// with the gradients (NaN anywhere gives NaN everywhere, so all ranks agree on divergence).
  [[nodiscard]] double average_gradients(const std::vector<torch::Tensor>& parameters, double loss);

  /// Logical OR over the ranks (stop requests: every rank stops after the same step).
  [[nodiscard]] bool any(bool flag);

  /// Throws lde::Error naming `what` unless every rank passes the same value.
  void check_same(std::int64_t value, const std::string& what);

  void barrier();

  /// Replaces `t` (a contiguous CPU or device tensor, the same shape on every rank) by its sum over
  /// the ranks, in place; `what` names the collective in the error when another rank fails.
  /// Counted in batchnorm_stats() (SyncBN is its user).
  void all_reduce_sum(const torch::Tensor& t, const char* what);

  [[nodiscard]] const CollectiveStats& gradient_stats() const { return stats_; }
  /// SyncBN's all-reduces (forward statistics and backward gradient sums), all layers together.
  [[nodiscard]] const CollectiveStats& batchnorm_stats() const { return bn_stats_; }

 private:
  struct Impl;
  DistributedOptions options_;
  std::unique_ptr<Impl> impl_;
  CollectiveStats stats_;
  CollectiveStats bn_stats_;
};

}  // namespace lde::nn
