#pragma once
// IEEE 754 binary16 conversion for feature packets, from Eigen's half (Eigen/Core): round to
// nearest, ties to even; NaN stays NaN (quiet), ±Inf stays ±Inf, values below 2^-14 become
// subnormals, values that round to more than 65504 become ±Inf.

#include <cstdint>
#include <span>

namespace lde::comm {

[[nodiscard]] std::uint16_t float_to_half_bits(float value);
[[nodiscard]] float half_bits_to_float(std::uint16_t bits);

/// Element-wise; `out` must have the size of `in`.
void floats_to_halves(std::span<const float> in, std::span<std::uint16_t> out);
void halves_to_floats(std::span<const std::uint16_t> in, std::span<float> out);

/// The largest finite binary16 value.
inline constexpr float kHalfMax = 65504.0f;

}  // namespace lde::comm
