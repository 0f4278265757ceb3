// Native dataset (io/native.cpp): byte 0 picks dataset.yaml, a frame.json or a point file
// (agent_<id>.bin) of tests/fixtures/eval/tiny_native; the rest of the input replaces it.
#include "dataset_harness.hpp"
#include "lde/io/native.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace lde::fuzz;
  static const fs::path root = fixture_copy("eval/tiny_native");
  static const std::vector<fs::path> files = fixture_files(root, {".yaml", ".json", ".bin"});
  if (size < 1) return 0;
  ReplacedFile replaced(root / files[data[0] % files.size()], as_view(data + 1, size - 1));
  expect_clear_error([&] {
    lde::io::NativeDataset ds(root);
    exercise(ds);
  });
  return 0;
}
