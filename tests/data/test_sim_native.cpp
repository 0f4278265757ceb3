// The simulator through the data layer: `sim:` specs, and frames written to the native format
// read back identical to the frames made on the fly, on any thread count.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "lde/core/error.hpp"
#include "lde/data/open.hpp"
#include "lde/io/native.hpp"
#include "lde/sim/sim_dataset.hpp"

namespace lde::data {
namespace {

namespace fs = std::filesystem;

fs::path temp_root() {
  const fs::path p =
      fs::temp_directory_path() / ("lde_test_sim_native_" + std::to_string(::getpid()));
  fs::remove_all(p);
  fs::create_directories(p);
  return p;
}

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

sim::SimOptions tiny(int threads) {
  sim::SimOptions o = sim::default_options("dair", 4);
  o.sequences = 2;
  o.frames_per_sequence = 1;
  o.threads = threads;
  return o;
}

TEST(SimSpec, OpensTheSimulatorAtItsDefaultSize) {
  auto ds = open_dataset("sim:v2xsim:3");
  ASSERT_NE(ds, nullptr);
  EXPECT_EQ(ds->info().name, "sim:v2xsim:3");
  EXPECT_EQ(ds->info().domain, "v2xsim");
  EXPECT_EQ(ds->size(), sim::SimDataset(sim::default_options("v2xsim", 3)).size());
  EXPECT_EQ(open_dataset("sim:source")->info().name, "sim:source:0");
  EXPECT_THROW((void)open_dataset("sim:carla"), UsageError);
  EXPECT_THROW((void)open_dataset("sim:dair:abc"), UsageError);
}

TEST(SimNative, WrittenFramesEqualOnTheFlyFramesOnAnyThreadCount) {
  const fs::path root = temp_root();
  io::NativeWriteOptions w;
  w.progress.mode = ProgressOptions::Mode::silent;
  const sim::SimDataset one(tiny(1));
  const sim::SimDataset three(tiny(3));
  io::write_native_dataset(one, root / "t1", w);
  io::write_native_dataset(three, root / "t3", w);

  // Byte-identical files whatever the thread count.
  std::size_t files = 0;
  for (const auto& e : fs::recursive_directory_iterator(root / "t1")) {
    if (!e.is_regular_file()) continue;
    const fs::path rel = fs::relative(e.path(), root / "t1");
    ASSERT_TRUE(fs::exists(root / "t3" / rel)) << rel;
    EXPECT_EQ(slurp(e.path()), slurp(root / "t3" / rel)) << rel;
    ++files;
  }
  EXPECT_GE(files, 1u + 2u * 3u);  // dataset.yaml + 2 frames × (frame.json + 2 agents)

  // Read back equals made on the fly.
  const io::NativeDataset back(root / "t1");
  ASSERT_EQ(back.size(), one.size());
  EXPECT_EQ(back.split("train"), one.split("train"));
  EXPECT_EQ(back.split("test"), one.split("test"));
  for (std::size_t i = 0; i < one.size(); ++i) {
    const core::Frame a = one.frame(i), b = back.frame(i);
    EXPECT_EQ(a.sequence, b.sequence);
    EXPECT_EQ(a.index, b.index);
    ASSERT_EQ(a.agents.size(), b.agents.size());
    for (std::size_t k = 0; k < a.agents.size(); ++k) {
      EXPECT_EQ(a.agents[k].cloud, b.agents[k].cloud) << "frame " << i << " agent " << k;
      EXPECT_EQ(a.agents[k].kind, b.agents[k].kind);
      EXPECT_TRUE(a.agents[k].T_world_from_sensor.isApprox(b.agents[k].T_world_from_sensor, 1e-12));
      EXPECT_EQ(a.agents[k].lidar.beams(), b.agents[k].lidar.beams());
      EXPECT_DOUBLE_EQ(a.agents[k].lidar.horizontal_fov_deg, b.agents[k].lidar.horizontal_fov_deg);
    }
    ASSERT_EQ(a.objects.size(), b.objects.size());
    for (std::size_t k = 0; k < a.objects.size(); ++k) {
      EXPECT_EQ(a.objects[k].id, b.objects[k].id);
      EXPECT_EQ(a.objects[k].type, b.objects[k].type);
      EXPECT_EQ(a.objects[k].points_per_agent, b.objects[k].points_per_agent);
      EXPECT_NEAR(a.objects[k].box_world.x, b.objects[k].box_world.x, 1e-9);
      EXPECT_NEAR(a.objects[k].box_world.l, b.objects[k].box_world.l, 1e-9);
      EXPECT_NEAR(a.objects[k].box_world.yaw, b.objects[k].box_world.yaw, 1e-9);
    }
  }
  fs::remove_all(root);
}

}  // namespace
}  // namespace lde::data
