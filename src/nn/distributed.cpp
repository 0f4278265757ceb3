#include "lde/nn/distributed.hpp"

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <string>

#include <fmt/format.h>

#include "lde/core/error.hpp"
#include "lde/core/log.hpp"

#if LDE_HAVE_GLOO
// ProcessGroupGloo.hpp declares its class only with USE_C10D_GLOO (as PyTorch's own build defines
// it); it is not in the torch PCH, so defining it here, before the include, is enough.
#ifndef USE_C10D_GLOO
#define USE_C10D_GLOO 1
#endif
#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>
#endif

namespace lde::nn {

namespace {

int parse_int(const std::string& text, const std::string& what) {
  std::size_t used = 0;
  long v = 0;
  try {
    v = std::stol(text, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used == 0 || used != text.size() || v < std::numeric_limits<int>::min() ||
      v > std::numeric_limits<int>::max()) {
    throw UsageError(what + ": '" + text + "' is not an integer");
  }
  return static_cast<int>(v);
}

std::optional<std::string> env(const char* name) {
  const char* v = std::getenv(name);
  if (!v) return std::nullopt;
  return std::string(v);
}

bool is_loopback(const std::string& host) {
  return host == "localhost" || host == "::1" || host.rfind("127.", 0) == 0;
}

}  // namespace

void validate(const DistributedOptions& o) {
  if (o.world_size < 1) throw UsageError("distributed: world size must be >= 1 (WORLD_SIZE, --world-size)");
  if (o.rank < 0 || o.rank >= o.world_size) {
    throw UsageError("distributed: rank " + std::to_string(o.rank) + " is outside 0.." +
                     std::to_string(o.world_size - 1) + " (RANK, --rank)");
  }
  if (o.local_rank < 0) throw UsageError("distributed: LOCAL_RANK must be >= 0");
  if (o.master_addr.empty()) throw UsageError("distributed: no master address (MASTER_ADDR, --dist-url)");
  if (o.master_port < 1 || o.master_port > 65535) {
    throw UsageError("distributed: master port " + std::to_string(o.master_port) +
                     " is outside 1..65535 (MASTER_PORT, --dist-url)");
  }
  if (!(o.timeout_s > 0) || !std::isfinite(o.timeout_s)) {
    throw UsageError("distributed: the timeout must be > 0 seconds (--dist-timeout)");
  }
  if (o.bucket_bytes < 1024) throw UsageError("distributed: bucket_bytes must be >= 1024");
}

std::optional<DistributedOptions> distributed_from_env() {
  const auto world = env("WORLD_SIZE");
  if (!world) return std::nullopt;
  DistributedOptions o;
  o.world_size = parse_int(*world, "WORLD_SIZE");
  const auto rank = env("RANK");
  if (!rank) throw UsageError("distributed: WORLD_SIZE is set but RANK is not");
  o.rank = parse_int(*rank, "RANK");
  if (const auto local = env("LOCAL_RANK")) o.local_rank = parse_int(*local, "LOCAL_RANK");
  if (o.world_size > 1) {
    const auto addr = env("MASTER_ADDR");
    const auto port = env("MASTER_PORT");
    if (!addr || !port) throw UsageError("distributed: WORLD_SIZE > 1 needs MASTER_ADDR and MASTER_PORT");
    o.master_addr = *addr;
    o.master_port = parse_int(*port, "MASTER_PORT");
  }
  if (const auto ifname = env("GLOO_SOCKET_IFNAME")) o.interface = *ifname;
  validate(o);
  return o;
}

void parse_dist_url(const std::string& url, DistributedOptions& o) {
  const std::string scheme = "tcp://";
  const auto colon = url.rfind(':');
  if (url.rfind(scheme, 0) != 0 || colon == std::string::npos || colon < scheme.size() + 1) {
    throw UsageError("--dist-url: '" + url + "' is not tcp://HOST:PORT");
  }
  std::string host = url.substr(scheme.size(), colon - scheme.size());
  if (host.size() > 2 && host.front() == '[' && host.back() == ']') host = host.substr(1, host.size() - 2);
  o.master_addr = host;
  o.master_port = parse_int(url.substr(colon + 1), "--dist-url port");
}

std::vector<std::size_t> shard_positions(std::size_t n, int rank, int world_size) {
  if (world_size < 1 || rank < 0 || rank >= world_size) {
    throw UsageError("shard_positions: rank " + std::to_string(rank) + " of world size " +
                     std::to_string(world_size));
  }
  const auto w = static_cast<std::size_t>(world_size);
  const std::size_t per_rank = (n + w - 1) / w;
  std::vector<std::size_t> positions;
  positions.reserve(per_rank);
  if (n == 0) return positions;
  // torch.utils.data.DistributedSampler: pad with the order's beginning, then rank::world_size.
  for (std::size_t k = 0; k < per_rank; ++k) positions.push_back((static_cast<std::size_t>(rank) + k * w) % n);
  return positions;
}

#if LDE_HAVE_GLOO

bool distributed_available() { return true; }

struct Distributed::Impl {
  c10::intrusive_ptr<c10d::Store> store;
  c10::intrusive_ptr<c10d::ProcessGroupGloo> group;
  std::chrono::milliseconds timeout{0};
  std::int64_t collectives = 0;  // for messages: which collective failed

  /// `t` all-reduced in place with `op` within the timeout; a failure throws the error naming
  /// `what` (collective_failed).
  void all_reduce(const at::Tensor& t, c10d::ReduceOp op, const DistributedOptions& o,
                  const std::string& what);
};

namespace {

[[noreturn]] void collective_failed(const DistributedOptions& o, const std::string& what,
                                    std::int64_t index, const std::exception& e) {
  std::string reason = e.what();
  // c10::Error appends a C++ backtrace; the first line is the message.
  if (const auto nl = reason.find('\n'); nl != std::string::npos) reason.resize(nl);
  throw Error(fmt::format(
      "distributed: {} (collective #{}) failed on rank {} of {}: {} — another rank died, was "
      "stopped, or did not arrive within the timeout of {:g} s",
      what, index, o.rank, o.world_size, reason, o.timeout_s));
}

}  // namespace

void Distributed::Impl::all_reduce(const at::Tensor& t, c10d::ReduceOp op, const DistributedOptions& o,
                                   const std::string& what) {
  const std::int64_t index = ++collectives;
  try {
    std::vector<at::Tensor> one{t};
    c10d::AllreduceOptions ao;
    ao.reduceOp = op;
    ao.timeout = timeout;
    group->allreduce(one, ao)->wait(timeout);
  } catch (const std::exception& e) {
    collective_failed(o, what, index, e);
  }
}

Distributed::Distributed(const DistributedOptions& options) : options_(options), impl_(std::make_unique<Impl>()) {
  validate(options_);
  impl_->timeout = std::chrono::milliseconds(static_cast<std::int64_t>(std::ceil(options_.timeout_s * 1000.0)));
  const auto t0 = std::chrono::steady_clock::now();
  try {
    c10d::TCPStoreOptions so;
    so.port = static_cast<std::uint16_t>(options_.master_port);
    so.isServer = options_.rank == 0;
    so.numWorkers = static_cast<std::size_t>(options_.world_size);
    so.waitWorkers = true;
    so.timeout = impl_->timeout;
    impl_->store = c10::make_intrusive<c10d::TCPStore>(options_.master_addr, so);
  } catch (const std::exception& e) {
    std::string reason = e.what();
    if (const auto nl = reason.find('\n'); nl != std::string::npos) reason.resize(nl);
    throw Error(fmt::format("distributed: rendezvous at {}:{} failed on rank {} of {}: {}{}",
                            options_.master_addr, options_.master_port, options_.rank,
                            options_.world_size, reason,
                            options_.rank == 0 ? " (is the port in use?)"
                                               : " (is rank 0 running, and MASTER_ADDR/PORT right?)"));
  }
  try {
    auto go = c10d::ProcessGroupGloo::Options::create(impl_->timeout);
    if (!options_.interface.empty()) {
      go->devices.push_back(c10d::ProcessGroupGloo::createDeviceForInterface(options_.interface));
    } else if (is_loopback(options_.master_addr)) {
      go->devices.push_back(c10d::ProcessGroupGloo::createDeviceForHostname("127.0.0.1"));
    } else {
      go->devices.push_back(c10d::ProcessGroupGloo::createDefaultDevice());
    }
    go->threads = 2;  // Gloo's own I/O threads (not compute): two buckets in flight
    impl_->group = c10::make_intrusive<c10d::ProcessGroupGloo>(impl_->store, options_.rank,
                                                               options_.world_size, go);
  } catch (const std::exception& e) {
    std::string reason = e.what();
    if (const auto nl = reason.find('\n'); nl != std::string::npos) reason.resize(nl);
    throw Error(fmt::format("distributed: joining the Gloo group failed on rank {} of {}: {}",
                            options_.rank, options_.world_size, reason));
  }
  log().info("distributed: rank {} of {} (local rank {}) joined via {}:{} in {:.2f} s, Gloo, timeout {:g} s",
             options_.rank, options_.world_size, options_.local_rank, options_.master_addr,
             options_.master_port,
             std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(),
             options_.timeout_s);
}

Distributed::~Distributed() = default;

void Distributed::broadcast(const std::vector<torch::Tensor>& tensors) {
  torch::NoGradGuard no_grad;
  const std::int64_t index = ++impl_->collectives;
  try {
    std::vector<c10::intrusive_ptr<c10d::Work>> works;
    std::vector<at::Tensor> flat;
    // One contiguous buffer per dtype and device keeps it to a few messages.
    std::vector<std::vector<std::size_t>> groups;
    for (std::size_t i = 0; i < tensors.size(); ++i) {
      bool placed = false;
      for (auto& g : groups) {
        const auto& t = tensors[g.front()];
        if (t.scalar_type() == tensors[i].scalar_type() && t.device() == tensors[i].device()) {
          g.push_back(i);
          placed = true;
          break;
        }
      }
      if (!placed) groups.push_back({i});
    }
    for (const auto& g : groups) {
      std::vector<at::Tensor> parts;
      for (auto i : g) parts.push_back(tensors[i].detach().reshape({-1}));
      flat.push_back(torch::cat(parts));
    }
    for (auto& f : flat) {
      std::vector<at::Tensor> one{f};
      c10d::BroadcastOptions bo;
      bo.rootRank = 0;
      bo.timeout = impl_->timeout;
      works.push_back(impl_->group->broadcast(one, bo));
    }
    for (auto& w : works) w->wait(impl_->timeout);
    for (std::size_t gi = 0; gi < groups.size(); ++gi) {
      std::int64_t offset = 0;
      for (auto i : groups[gi]) {
        auto t = tensors[i];
        const auto numel = t.numel();
        t.detach().copy_(flat[gi].narrow(0, offset, numel).view_as(t));
        offset += numel;
      }
    }
  } catch (const Error&) {
    throw;
  } catch (const std::exception& e) {
    collective_failed(options_, "broadcast of the parameters from rank 0", index, e);
  }
}

double Distributed::average_gradients(const std::vector<torch::Tensor>& parameters, double loss) {
  const auto t0 = std::chrono::steady_clock::now();
  torch::NoGradGuard no_grad;
  const std::int64_t index = ++impl_->collectives;
  double mean_loss = 0;
  try {
    // Buckets of consecutive parameters up to bucket_bytes (one bucket per dtype/device run); the
    // last message also carries the loss and, per parameter, whether this rank has its gradient.
    struct Bucket {
      std::vector<std::size_t> params;
      at::Tensor flat;
    };
    std::vector<Bucket> buckets;
    std::size_t bucket_bytes = 0;
    for (std::size_t i = 0; i < parameters.size(); ++i) {
      const auto& p = parameters[i];
      if (!p.requires_grad()) continue;
      const std::size_t bytes = static_cast<std::size_t>(p.numel()) * p.element_size();
      const bool fits = !buckets.empty() && bucket_bytes + bytes <= options_.bucket_bytes &&
                        parameters[buckets.back().params.front()].scalar_type() == p.scalar_type() &&
                        parameters[buckets.back().params.front()].device() == p.device();
      if (!fits) {
        buckets.emplace_back();
        bucket_bytes = 0;
      }
      buckets.back().params.push_back(i);
      bucket_bytes += bytes;
    }
    const auto np = static_cast<std::int64_t>(parameters.size());
    at::Tensor meta = torch::zeros({1 + np}, torch::kFloat64);
    auto* m = meta.data_ptr<double>();
    m[0] = loss;
    for (std::int64_t i = 0; i < np; ++i) m[1 + i] = parameters[i].grad().defined() ? 1.0 : 0.0;

    std::vector<c10::intrusive_ptr<c10d::Work>> works;
    c10d::AllreduceOptions ao;
    ao.reduceOp = c10d::ReduceOp::SUM;
    ao.timeout = impl_->timeout;
    std::int64_t payload = meta.numel() * static_cast<std::int64_t>(meta.element_size());
    for (auto& b : buckets) {
      std::vector<at::Tensor> parts;
      for (auto i : b.params) {
        const auto& p = parameters[i];
        const auto& g = p.grad();
        parts.push_back(g.defined() ? g.reshape({-1}) : torch::zeros({p.numel()}, p.options()));
      }
      b.flat = torch::cat(parts);
      payload += b.flat.numel() * static_cast<std::int64_t>(b.flat.element_size());
      std::vector<at::Tensor> one{b.flat};
      works.push_back(impl_->group->allreduce(one, ao));
    }
    {
      std::vector<at::Tensor> one{meta};
      works.push_back(impl_->group->allreduce(one, ao));
    }
    for (auto& w : works) w->wait(impl_->timeout);

    const double inv = 1.0 / static_cast<double>(options_.world_size);
    mean_loss = m[0] * inv;
    for (auto& b : buckets) {
      b.flat.mul_(inv);
      std::int64_t offset = 0;
      for (auto i : b.params) {
        auto p = parameters[i];
        const auto numel = p.numel();
        auto avg = b.flat.narrow(0, offset, numel).view_as(p);
        offset += numel;
        if (m[1 + static_cast<std::int64_t>(i)] == 0.0) continue;  // no rank has it: stays missing
        if (p.grad().defined()) {
          p.mutable_grad().copy_(avg);
        } else {
          p.mutable_grad() = avg.clone();
        }
      }
    }
    stats_.bytes += payload;
  } catch (const Error&) {
    throw;
  } catch (const std::exception& e) {
    collective_failed(options_, "gradient all-reduce", index, e);
  }
  ++stats_.calls;
  stats_.seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return mean_loss;
}

void Distributed::all_reduce_sum(const torch::Tensor& t, const char* what) {
  const auto t0 = std::chrono::steady_clock::now();
  impl_->all_reduce(t, c10d::ReduceOp::SUM, options_, what);
  ++bn_stats_.calls;
  bn_stats_.bytes += t.numel() * static_cast<std::int64_t>(t.element_size());
  bn_stats_.seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

bool Distributed::any(bool flag) {
  const at::Tensor t = torch::full({1}, flag ? 1.0f : 0.0f);
  impl_->all_reduce(t, c10d::ReduceOp::MAX, options_, "agreeing on the stop condition");
  return t[0].item<float>() > 0.5f;
}

void Distributed::check_same(std::int64_t value, const std::string& what) {
  const at::Tensor t = torch::tensor({value, -value}, torch::kInt64);
  impl_->all_reduce(t, c10d::ReduceOp::MAX, options_, "checking " + what);
  const std::int64_t hi = t[0].item<std::int64_t>(), lo = -t[1].item<std::int64_t>();
  if (hi != lo) {
    throw Error(fmt::format("distributed: the ranks disagree on {} (rank {} has {}, the others range "
                            "{}..{})",
                            what, options_.rank, value, lo, hi));
  }
}

void Distributed::barrier() {
  const std::int64_t index = ++impl_->collectives;
  try {
    c10d::BarrierOptions bo;
    bo.timeout = impl_->timeout;
    impl_->group->barrier(bo)->wait(impl_->timeout);
  } catch (const std::exception& e) {
    collective_failed(options_, "barrier", index, e);
  }
}

#else  // !LDE_HAVE_GLOO

bool distributed_available() { return false; }

struct Distributed::Impl {};

Distributed::Distributed(const DistributedOptions& options) : options_(options) {
  validate(options_);
  throw UsageError(
      "distributed training is not available: this lde was built without c10d/Gloo (the headers "
      "come with Debian's libgloo-dev; install it with scripts/setup.sh and rebuild)");
}

Distributed::~Distributed() = default;
void Distributed::broadcast(const std::vector<torch::Tensor>&) {}
double Distributed::average_gradients(const std::vector<torch::Tensor>&, double loss) { return loss; }
void Distributed::all_reduce_sum(const torch::Tensor&, const char*) {}
bool Distributed::any(bool flag) { return flag; }
void Distributed::check_same(std::int64_t, const std::string&) {}
void Distributed::barrier() {}

#endif

}  // namespace lde::nn
