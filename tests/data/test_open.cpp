// Tests of the data module (tests/data/*.cpp -> test_data; fixtures: tests/fixtures/<module>/).
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "lde/core/error.hpp"
#include "lde/data/open.hpp"
#include "lde/io/native.hpp"

namespace lde::data {
namespace {

namespace fs = std::filesystem;

class OneFrame final : public core::Dataset {
 public:
  core::DatasetInfo info() const override { return {"mem", "source", {}}; }
  std::size_t size() const override { return 1; }
  core::Frame frame(std::size_t) const override {
    core::Frame f;
    f.sequence = "s0";
    f.index = 4;
    f.agents.emplace_back();
    f.agents[0].cloud.push_back(1, 2, 3, 0.5f);
    return f;
  }
  std::vector<std::string> split_names() const override { return {"train"}; }

 protected:
  std::vector<std::size_t> split_indices(const std::string& name) const override {
    if (name != "train") throw UsageError("no " + name);
    return {0};
  }
};

fs::path temp_root() {
  const fs::path p = fs::temp_directory_path() / ("lde_test_open_" + std::to_string(::getpid()));
  fs::remove_all(p);
  fs::create_directories(p);
  return p;
}

std::string usage_message(const std::string& spec, const OpenOptions& o = {}) {
  try {
    (void)open_dataset(spec, o);
  } catch (const UsageError& e) {
    return e.what();
  }
  ADD_FAILURE() << "expected a UsageError for " << spec;
  return "";
}

TEST(OpenDataset, NativeDirectoryIsDetectedAndForced) {
  const fs::path root = temp_root();
  io::NativeWriteOptions w;
  w.progress.mode = ProgressOptions::Mode::silent;
  io::write_native_dataset(OneFrame(), root / "ds", w);
  auto ds = open_dataset((root / "ds").string());
  ASSERT_NE(ds, nullptr);
  EXPECT_EQ(ds->size(), 1u);
  EXPECT_EQ(ds->frame(0).index, 4);
  EXPECT_EQ(ds->frame(0).agents[0].cloud.size(), 1u);
  OpenOptions forced;
  forced.format = "native";
  EXPECT_EQ(open_dataset((root / "ds").string(), forced)->info().name, "mem");
}

TEST(OpenDataset, UnknownSpecsListWhatIsAccepted) {
  const fs::path root = temp_root();
  const std::string missing = usage_message((root / "nope").string());
  EXPECT_NE(missing.find("no such file"), std::string::npos) << missing;
  EXPECT_NE(missing.find("sim:PRESET"), std::string::npos) << missing;
  EXPECT_NE(missing.find("native"), std::string::npos) << missing;

  fs::create_directories(root / "empty");
  const std::string empty = usage_message((root / "empty").string());
  EXPECT_NE(empty.find("not a dataset directory"), std::string::npos) << empty;

  std::ofstream(root / "file.txt") << "x";
  EXPECT_NE(usage_message((root / "file.txt").string()).find("not a directory"), std::string::npos);
  EXPECT_NE(usage_message("").find("accepted"), std::string::npos);

  OpenOptions bad;
  bad.format = "kitti";
  const std::string fmt = usage_message((root / "empty").string(), bad);
  EXPECT_NE(fmt.find("unknown dataset format 'kitti'"), std::string::npos) << fmt;
}

TEST(OpenDataset, MalformedNativeDatasetIsADataError) {
  const fs::path root = temp_root();
  fs::create_directories(root / "broken");
  std::ofstream(root / "broken" / "dataset.yaml") << "format: lde-native\nformat_version: [\n";
  EXPECT_THROW((void)open_dataset((root / "broken").string()), DataError);
}

}  // namespace
}  // namespace lde::data
