#include "lde/comm/fp16.hpp"

#include <Eigen/Core>

#include "lde/core/error.hpp"

namespace lde::comm {

std::uint16_t float_to_half_bits(float value) {
  return Eigen::numext::bit_cast<std::uint16_t>(Eigen::half(value));
}

float half_bits_to_float(std::uint16_t bits) {
  return static_cast<float>(Eigen::numext::bit_cast<Eigen::half>(bits));
}

void floats_to_halves(std::span<const float> in, std::span<std::uint16_t> out) {
  if (in.size() != out.size()) throw Error("floats_to_halves: sizes differ");
  for (std::size_t k = 0; k < in.size(); ++k) out[k] = float_to_half_bits(in[k]);
}

void halves_to_floats(std::span<const std::uint16_t> in, std::span<float> out) {
  if (in.size() != out.size()) throw Error("halves_to_floats: sizes differ");
  for (std::size_t k = 0; k < in.size(); ++k) out[k] = half_bits_to_float(in[k]);
}

}  // namespace lde::comm
