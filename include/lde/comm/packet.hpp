#pragma once
// Wire format of the feature sharing (docs/sharing.md#wire-format): the learner's request (learner
// → CAV: which cells) and the CAV's feature packet (CAV → learner: those cells' feature blocks).
// Sizes are exact, so the latency of what is really sent is known before it is sent.
//
// Feature packet, little-endian, version 1:
//   off size field
//     0    4 magic "LDEF"
//     4    2 version (1)
//     6    1 dtype (0 = fp32, 1 = fp16)
//     7    1 flags (0; reserved)
//     8    4 agent id (int32)
//    12    8 frame key (uint64, channel.hpp frame_key)
//    20    4 grid H (uint32, ≤ 65535)      24  4 grid W
//    28    4 channels C (uint32, 1..65535)
//    32    2 cell a_h (uint16)             34  2 cell a_w
//    36    4 count n (uint32, ≤ number of cells)
//    40    4 CRC-32 (zlib) of bytes [0, 40) followed by [44, end)
//    44  4·n cell indices (uint32, row-major p·C_w + q, strictly ascending)
//     …      n feature blocks in index order, block of cell c = C × h_c × w_c values, channel-major
//            then row then column (h_c, w_c < a_h, a_w for the ragged last row / column)
// Size = 44 + Σ_cells (4 + C·h_c·w_c·bytes_per_value): a fixed header plus an exact per-cell cost.
//
// Request packet (learner → CAV), little-endian, version 1:
//     0 4 magic "LDER"   4 2 version   6 2 reserved (0)   8 4 agent id (the CAV addressed)
//    12 8 frame key      20 4 grid H   24 4 grid W        28 2 cell a_h   30 2 cell a_w
//    32 4 count n        36 4 CRC-32 of [0, 36) + [40, end)   40 4·n cell indices (ascending)
// Size = 40 + 4·n.

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "lde/comm/partition.hpp"

namespace lde::comm {

enum class FeatureDtype : std::uint8_t { fp32 = 0, fp16 = 1 };
std::string_view to_string(FeatureDtype dtype);
/// "fp32" | "fp16"; throws UsageError otherwise.
FeatureDtype feature_dtype_from_string(std::string_view name);
constexpr std::size_t bytes_per_value(FeatureDtype dtype) {
  return dtype == FeatureDtype::fp32 ? 4 : 2;
}

inline constexpr std::size_t kFeatureHeaderBytes = 44;
inline constexpr std::size_t kRequestHeaderBytes = 40;
inline constexpr std::size_t kCellIndexBytes = 4;
inline constexpr std::uint16_t kPacketVersion = 1;

/// What a packet says about itself.
struct PacketHeader {
  int agent_id = 0;
  std::uint64_t frame_key = 0;
  int grid_h = 0, grid_w = 0;  // the learner's BEV grid
  int channels = 0;            // C
  int cell_h = 4, cell_w = 4;  // a_h, a_w
  FeatureDtype dtype = FeatureDtype::fp32;
  bool operator==(const PacketHeader&) const = default;
};

/// Exact byte cost of feature and request packets: a fixed header plus an additive per-cell part.
struct PacketCost {
  int channels = 0;
  FeatureDtype dtype = FeatureDtype::fp32;

  /// Bytes a cell of `grids` grids adds to a feature packet: index + C·grids values.
  std::size_t feature_cell_bytes(int grids) const {
    return kCellIndexBytes + static_cast<std::size_t>(channels) * grids * bytes_per_value(dtype);
  }
  /// Encoded size of a feature packet holding `cells` of `partition`.
  std::size_t feature_packet_bytes(std::span<const std::uint32_t> cells,
                                   const CellPartition& partition) const;
  /// Encoded size of a request for `n` cells.
  static std::size_t request_packet_bytes(std::size_t n) {
    return kRequestHeaderBytes + kCellIndexBytes * n;
  }
};

/// Packs the feature blocks of `cells` (strictly ascending cell indices of the header's partition)
/// from `features_chw` (C×H×W float32, the learner's grid). fp16 rounds to nearest even.
/// Throws DataError for a wrong size, an index out of range or not ascending, a non-finite value,
/// or (fp16) a value whose magnitude rounds beyond 65504; ConfigError for a bad header size.
[[nodiscard]] std::vector<std::uint8_t> encode_features(const PacketHeader& header,
                                                        std::span<const float> features_chw,
                                                        std::span<const std::uint32_t> cells);

/// A decoded feature packet: `values` holds the blocks in `cells` order (layout as on the wire),
/// widened to float32.
struct FeaturePacket {
  PacketHeader header;
  std::vector<std::uint32_t> cells;
  std::vector<float> values;
};

/// Decodes and verifies a feature packet. Anything malformed — short, trailing bytes, bad magic,
/// version, dtype, sizes, count, indices not ascending or out of range, checksum, a non-finite
/// value — throws DataError(`what`, field, reason); it never reads out of bounds and allocates only
/// after the sizes are consistent with the buffer length.
[[nodiscard]] FeaturePacket decode_features(std::span<const std::uint8_t> bytes,
                                            const std::string& what = "feature packet");

/// Writes the packet's blocks into `features_chw` (C×H×W) and sets `mask_hw` (H×W) to 1 on their
/// grids; everything else is left as it is (callers start from zeros: P_i = S_i ⊙ F_i). Throws
/// DataError if the packet's grid or channels differ from the buffers'.
void scatter_features(const FeaturePacket& packet, std::span<float> features_chw,
                      std::span<std::uint8_t> mask_hw);

/// The learner's request S_i to one CAV (at cell level).
struct RequestPacket {
  int agent_id = 0;
  std::uint64_t frame_key = 0;
  int grid_h = 0, grid_w = 0, cell_h = 4, cell_w = 4;
  std::vector<std::uint32_t> cells;  // strictly ascending
  bool operator==(const RequestPacket&) const = default;
};

[[nodiscard]] std::vector<std::uint8_t> encode_request(const RequestPacket& request);
[[nodiscard]] RequestPacket decode_request(std::span<const std::uint8_t> bytes,
                                           const std::string& what = "request packet");

}  // namespace lde::comm
