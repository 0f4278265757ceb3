#include "lde/nn/tensor.hpp"

#include <thread>

#include "lde/core/error.hpp"

namespace lde::nn {

torch::Tensor as_tensor(const core::PointCloud& cloud) {
  // from_blob takes a non-const pointer; the tensor is only read by callers that use this view.
  auto* data = const_cast<float*>(cloud.data());
  return torch::from_blob(data, {static_cast<int64_t>(cloud.size()), 4},
                          torch::TensorOptions().dtype(torch::kFloat32));
}

int set_torch_threads(int threads) {
  if (threads < 0) throw UsageError("--threads must be >= 0 (0 = all hardware threads)");
  const int n = threads > 0 ? threads : std::max(1u, std::thread::hardware_concurrency());
  torch::set_num_threads(n);
  return torch::get_num_threads();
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
