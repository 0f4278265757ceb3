#pragma once
// A structural check of a PyTorch archive (the zip file LibTorch's `torch::serialize` and Python's
// `torch.save` write) before LibTorch parses it. LibTorch 1.13 trusts two things a damaged file can
// break, and neither is an error there: the element count a pickle declares for a tensor storage
// is paired with the zip record that holds it whatever that record's size (a shortened record is
// read past its end: SIGSEGV), and a memo index in a pickle sizes the unpickler's memo table (one
// flipped byte asks for gigabytes). This check walks the zip's central directory and every
// pickle in it, so a file that passes holds no such trap; it does not replace LibTorch's own
// checks (CRCs, TorchScript code), which still run on load. Torch-free, so it is fuzzed.

#include <cstdint>
#include <map>
#include <string>
#include <string_view>
#include <vector>

namespace lde::io {

/// One tensor storage a pickle refers to.
struct PtStorage {
  std::string record;        ///< the zip record holding its bytes, without the archive prefix
  std::string type;          ///< e.g. "FloatStorage"
  std::int64_t numel = 0;    ///< declared element count
  std::int64_t itemsize = 0; ///< bytes per element
};

/// What the check saw.
struct PtArchiveInfo {
  std::string prefix;                                ///< the archive's top folder (e.g. "archive")
  std::map<std::string, std::uint64_t> record_sizes; ///< record name (without prefix) → bytes
  std::vector<PtStorage> storages;                   ///< over every pickle of the archive
  std::int64_t tensors = 0;                          ///< tensors rebuilt from those storages
};

/// Checks `bytes` (the whole file) as a PyTorch archive; DataError naming `path` and the record
/// (e.g. "data.pkl" or "data/2") that is wrong, with the reason.
PtArchiveInfo check_pt_archive(std::string_view bytes, const std::string& path);

}  // namespace lde::io
