// OPV2V reader (io/opv2v.cpp): byte 0 picks one of the agents' <timestamp>.yaml files of
// tests/fixtures/io/opv2v; the rest of the input replaces it. (The .pcd files go through fuzz_pcd.)
#include "dataset_harness.hpp"
#include "lde/io/opv2v.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace lde::fuzz;
  static const fs::path root = fixture_copy("io/opv2v");
  static const std::vector<fs::path> files = fixture_files(root, {".yaml"});
  if (size < 1) return 0;
  ReplacedFile replaced(root / files[data[0] % files.size()], as_view(data + 1, size - 1));
  expect_clear_error([&] {
    lde::io::Opv2vDataset ds(root);
    exercise(ds, /*max_frames=*/8);
  });
  return 0;
}
