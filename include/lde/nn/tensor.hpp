#pragma once

#include <torch/torch.h>

#include "lde/core/frame.hpp"

namespace lde::nn {

/// The cloud's N×4 float32 buffer as a tensor, without a copy. The tensor borrows the memory: it
/// must not outlive `cloud` (clone() it to keep it).
torch::Tensor as_tensor(const core::PointCloud& cloud);

/// Sets LibTorch's intra-op threads: `threads` > 0 as given, 0 = every hardware thread.
/// Returns the number in effect. (LibTorch defaults to 1 on these machines.) The first call also
/// sets up the process for LibTorch work: freed memory kept for reuse (core::keep_freed_memory)
/// and OpenBLAS on one thread, so that LibTorch's OpenMP pool is the only one (dense layers run
/// on oneDNN in that pool: convolutions, and Linear layers through linear() below).
int set_torch_threads(int threads);

/// `layer` applied to the last dimension of `x` (…×K → …×N, y = x·Wᵀ + b): on the CPU, for
/// float32 and at least 256 rows, as a 1×1 convolution over the rows seen as a 1×M channels-last
/// image (no copy), which LibTorch runs on oneDNN with its own threads; a Linear module's forward
/// is one single-threaded OpenBLAS GEMM here (set_torch_threads), 1.5–3× slower on 2 cores in
/// both directions. The forward sums are the same (outputs equal bit for bit on this machine's
/// LibTorch); the weight gradient differs in summation order (~1e-6 relative). Elsewhere (CUDA,
/// few rows, other types): the module's forward.
torch::Tensor linear(torch::nn::LinearImpl& layer, const torch::Tensor& x);

/// Parses "cpu", "cuda", "cuda:1"; throws UsageError for an unknown or unavailable device.
torch::Device parse_device(const std::string& name);

}  // namespace lde::nn
