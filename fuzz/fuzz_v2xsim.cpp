// V2X-Sim 2.0 reader (io/v2xsim.cpp): byte 0 picks one table (<version>/*.json) or one sweep
// (sweeps/LIDAR_TOP_id_<k>/*.pcd.bin) of tests/fixtures/io/v2xsim; the rest replaces that file.
#include "dataset_harness.hpp"
#include "lde/io/v2xsim.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace lde::fuzz;
  static const fs::path root = fixture_copy("io/v2xsim");
  static const std::vector<fs::path> files = fixture_files(root, {".json", ".pcd.bin"});
  if (size < 1) return 0;
  ReplacedFile replaced(root / files[data[0] % files.size()], as_view(data + 1, size - 1));
  expect_clear_error([&] {
    lde::io::V2xSimDataset ds(root);
    exercise(ds);
  });
  return 0;
}
