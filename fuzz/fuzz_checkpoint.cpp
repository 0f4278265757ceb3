// The checkpoint gate (io::check_pt_archive): the zip directory and every pickle of a PyTorch
// archive, checked before LibTorch's loader sees the file (nn::archive::open). LibTorch itself is
// not in the fuzz build; what it trusts is what this check must catch (fuzz/make_pt_seeds.py).
#include "fuzz_util.hpp"
#include "lde/io/pt_archive.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  lde::fuzz::expect_clear_error([&] {
    const auto info = lde::io::check_pt_archive(lde::fuzz::as_view(data, size), "input.pt");
    // What passes is self-consistent: every storage's record exists with exactly its bytes.
    for (const auto& st : info.storages) {
      const auto r = info.record_sizes.find(st.record);
      if (r == info.record_sizes.end() || r->second != static_cast<std::uint64_t>(st.numel * st.itemsize)) std::abort();
    }
  });
  return 0;
}
