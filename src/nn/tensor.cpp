#include "lde/nn/tensor.hpp"

#include <dlfcn.h>

#include <mutex>
#include <thread>

#include "lde/core/error.hpp"
#include "lde/core/log.hpp"
#include "lde/core/runtime.hpp"

namespace lde::nn {

torch::Tensor as_tensor(const core::PointCloud& cloud) {
  // from_blob takes a non-const pointer; the tensor is only read by callers that use this view.
  auto* data = const_cast<float*>(cloud.data());
  return torch::from_blob(data, {static_cast<int64_t>(cloud.size()), 4},
                          torch::TensorOptions().dtype(torch::kFloat32));
}

namespace {

/// OpenBLAS (Debian's libblas.so.3 alternative that LibTorch calls for its GEMMs) starts its own
/// pthread pool, whose workers busy-wait beside LibTorch's OpenMP threads (~15 % of CPU samples in
/// sched_yield). So OpenBLAS runs on the calling thread; the models' dense layers do not call it
/// (convolutions run on oneDNN, Linear layers through nn::linear), and LibTorch's own kernels
/// around the remaining small GEMMs run in its OpenMP pool. Looked up at run time: the reference
/// BLAS has no such function.
void single_threaded_blas() {
  using SetThreads = void (*)(int);
  if (auto* f = reinterpret_cast<SetThreads>(dlsym(RTLD_DEFAULT, "openblas_set_num_threads"))) {
    f(1);
  } else {
    log().debug("BLAS is not OpenBLAS (no openblas_set_num_threads); its threads are left as they are");
  }
}

}  // namespace

int set_torch_threads(int threads) {
  if (threads < 0) throw UsageError("--threads must be >= 0 (0 = all hardware threads)");
  core::keep_freed_memory();
  static std::once_flag blas_once;
  std::call_once(blas_once, single_threaded_blas);
  const int n = threads > 0 ? threads : std::max(1u, std::thread::hardware_concurrency());
  torch::set_num_threads(n);
  return torch::get_num_threads();
}

torch::Tensor linear(torch::nn::LinearImpl& layer, const torch::Tensor& x) {
  constexpr std::int64_t kMinRows = 256;
  const std::int64_t k = layer.options.in_features(), n = layer.options.out_features();
  if (!x.device().is_cpu() || x.scalar_type() != torch::kFloat32 || x.dim() < 1 ||
      x.size(-1) != k || x.numel() < kMinRows * k) {
    return layer.forward(x);
  }
  const std::int64_t m = x.numel() / k;
  const auto rows = x.reshape({m, k}).contiguous();  // no copy where x is contiguous
  // M×K row-major memory = a 1×K×M×1 image in channels-last: the convolution reads it in place.
  const auto image = rows.view({1, m, 1, k}).permute({0, 3, 1, 2});
  const auto y = torch::conv2d(image, layer.weight.view({n, k, 1, 1}), layer.bias);
  auto out_shape = x.sizes().vec();
  out_shape.back() = n;
  // 1×N×M×1 in channels-last is M×N row-major (checked: oneDNN keeps the input's format).
  if (y.is_contiguous(torch::MemoryFormat::ChannelsLast))
    return y.permute({0, 2, 3, 1}).view(out_shape);
  return y.permute({0, 2, 3, 1}).reshape(out_shape);
}

torch::Device parse_device(const std::string& name) {
  torch::Device device(torch::kCPU);
  try {
    device = torch::Device(name);
  } catch (const c10::Error&) {
    throw UsageError("unknown device '" + name + "' (cpu, cuda, cuda:N)");
  }
  if (device.is_cuda() && !torch::cuda::is_available()) {
    throw UsageError("device '" + name + "' requested but this LibTorch build has no CUDA device");
  }
  return device;
}

}  // namespace lde::nn
