// DAIR-V2X-C reader (io/dair.cpp): byte 0 picks one JSON file of tests/fixtures/io/dair (the three
// data_info.json, calibrations, labels, the split file) and the label source; the rest of the
// input replaces that file.
#include "dataset_harness.hpp"
#include "lde/io/dair.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace lde::fuzz;
  static const fs::path root = fixture_copy("io/dair");
  static const std::vector<fs::path> files = fixture_files(root, {".json"});
  if (size < 1) return 0;
  const std::size_t pick = data[0] % files.size();
  const auto labels = static_cast<lde::io::DairLabelSource>((data[0] / files.size()) % 3);
  ReplacedFile replaced(root / files[pick], as_view(data + 1, size - 1));
  expect_clear_error([&] {
    lde::io::DairDataset ds(root, {.labels = labels, .split_file = root / "split.json"});
    exercise(ds);
  });
  return 0;
}
