// Writes the seeds of fuzz/corpus (scripts/fuzz.sh --seeds): the tests/fixtures fixtures, each dataset
// file prefixed with the byte by which its harness picks it (same listing as the harness), PCD
// files in the two binary encodings (the fixtures are all ascii) and valid feature/request
// packets prefixed with fuzz_packet's mode byte. Usage: fuzz_make_seeds <fuzz/corpus>.
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <vector>

#include "dataset_harness.hpp"
#include "fuzz_util.hpp"
#include "lde/comm/packet.hpp"
#include "lde/io/pcd.hpp"

namespace {
std::string slurp(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  return std::move(ss).str();
}
}  // namespace

int main(int argc, char** argv) {
  namespace fs = std::filesystem;
  if (argc != 2) {
    std::fprintf(stderr, "usage: %s CORPUS_DIR\n", argv[0]);
    return 2;
  }
  const fs::path out = argv[1];
  fs::create_directories(out / "pcd");
  fs::create_directories(out / "packet");

  lde::core::PointCloud cloud;
  const float pts[][4] = {{1.5f, -2.25f, 0.5f, 0.3f}, {10.f, 4.f, -1.f, 1.f}, {-3.f, 0.f, 2.f, 0.f}};
  for (const auto& p : pts) cloud.xyzi.insert(cloud.xyzi.end(), p, p + 4);
  using lde::io::PcdEncoding;
  lde::fuzz::write_bytes(out / "pcd" / "gen_binary.pcd",
                         lde::io::encode_pcd(cloud, {.encoding = PcdEncoding::binary}));
  lde::fuzz::write_bytes(out / "pcd" / "gen_binary_rgb.pcd",
                         lde::io::encode_pcd(cloud, {.encoding = PcdEncoding::binary,
                                                     .rgb_intensity = true}));
  lde::fuzz::write_bytes(out / "pcd" / "gen_binary_compressed.pcd",
                         lde::io::encode_pcd(cloud, {.encoding = PcdEncoding::binary_compressed}));

  // A 5×6 grid, 3 channels, 2×4 cells: ragged last row and column.
  lde::comm::PacketHeader h{.agent_id = 7, .frame_key = 0x0102030405060708ULL, .grid_h = 5,
                            .grid_w = 6, .channels = 3, .cell_h = 2, .cell_w = 4};
  std::vector<float> features(3 * 5 * 6);
  for (std::size_t i = 0; i < features.size(); ++i) features[i] = 0.25f * i - 3.0f;
  const std::vector<std::uint32_t> cells = {0, 3, 5};
  auto save = [&](const char* name, std::uint8_t mode, const std::vector<std::uint8_t>& bytes) {
    std::string s(1, static_cast<char>(mode));
    s.append(reinterpret_cast<const char*>(bytes.data()), bytes.size());
    lde::fuzz::write_bytes(out / "packet" / name, s);
  };
  save("gen_features_fp32", 0, lde::comm::encode_features(h, features, cells));
  h.dtype = lde::comm::FeatureDtype::fp16;
  save("gen_features_fp16", 2, lde::comm::encode_features(h, features, cells));
  save("gen_features_empty", 0, lde::comm::encode_features(h, features, {}));
  lde::comm::RequestPacket r{.agent_id = 2, .frame_key = 99, .grid_h = 5, .grid_w = 6,
                             .cell_h = 2, .cell_w = 4, .cells = {1, 2, 5}};
  save("gen_request", 1, lde::comm::encode_request(r));
  save("gen_request_fixcrc", 3, lde::comm::encode_request(r));

  // Dataset trees: one seed per file (and per option where byte 0 also picks one).
  auto tree = [&](const char* harness, const char* rel, const std::vector<std::string>& suffixes,
                  int variants) {
    const fs::path root = fs::path(LDE_TEST_DATA_DIR) / rel;
    const auto files = lde::fuzz::fixture_files(root, suffixes);
    fs::create_directories(out / harness);
    for (int v = 0; v < variants; ++v) {
      for (std::size_t k = 0; k < files.size(); ++k) {
        const std::size_t mode = k + v * files.size();
        if (mode > 255) continue;
        std::string s(1, static_cast<char>(mode));
        s += slurp(root / files[k]);
        std::string name = files[k].string();
        for (char& c : name) if (c == '/') c = '_';
        lde::fuzz::write_bytes(out / harness / ("fx" + std::to_string(mode) + "_" + name), s);
      }
    }
  };
  tree("native", "eval/tiny_native", {".yaml", ".json", ".bin"}, 1);
  tree("opv2v", "io/opv2v", {".yaml"}, 1);
  tree("dair", "io/dair", {".json"}, 3);
  tree("v2xsim", "io/v2xsim", {".json", ".pcd.bin"}, 1);

  // Whole-file readers: the fixtures as they are.
  auto copy_all = [&](const char* harness, const fs::path& dir, const std::string& suffix) {
    fs::create_directories(out / harness);
    for (const auto& e : fs::recursive_directory_iterator(dir)) {
      const std::string name = e.path().filename().string();
      if (!e.is_regular_file() || !name.ends_with(suffix)) continue;
      std::string flat = fs::relative(e.path(), dir).string();
      for (char& c : flat) if (c == '/') c = '_';
      lde::fuzz::write_bytes(out / harness / ("fx_" + flat), slurp(e.path()));
    }
  };
  copy_all("pcd", fs::path(LDE_TEST_DATA_DIR) / "io", ".pcd");
  copy_all("detections", fs::path(LDE_TEST_DATA_DIR) / "eval", ".json");
  copy_all("profile", fs::path(LDE_TEST_DATA_DIR) / ".." / ".." / "configs", ".yaml");
  return 0;
}
