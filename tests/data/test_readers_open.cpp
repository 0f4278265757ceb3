// The dataset readers behind --data: auto-detection of each real-dataset root, --format forcing,
// and the round trip simulate → export OPV2V → read (docs/architecture.md#data-model: a frame is
// the same however it is stored).
#include <gtest/gtest.h>

#include <filesystem>

#include "../io/test_dataset_util.hpp"
#include "lde/core/error.hpp"
#include "lde/data/open.hpp"
#include "lde/io/opv2v.hpp"
#include "lde/sim/sim_dataset.hpp"

namespace fs = std::filesystem;

namespace {
const fs::path kIo = fs::path(LDE_TEST_DATA_DIR) / "io";
}

TEST(OpenReaders, AutoDetectsEachRoot) {
  EXPECT_EQ(lde::data::open_dataset((kIo / "opv2v").string())->info().domain, "opv2v");
  EXPECT_EQ(lde::data::open_dataset((kIo / "v2xsim").string())->info().domain, "v2xsim");
  EXPECT_EQ(lde::data::open_dataset((kIo / "dair").string())->info().domain, "dair");
  EXPECT_EQ(lde::data::open_dataset((kIo / "opv2v").string())->size(), 4u);
}

TEST(OpenReaders, FormatForcesAReader) {
  EXPECT_EQ(lde::data::open_dataset((kIo / "dair").string(), {.format = "dair"})->size(), 3u);
  // Forcing the wrong reader is a clear usage error, not a crash.
  EXPECT_THROW(lde::data::open_dataset((kIo / "dair").string(), {.format = "opv2v"}), lde::UsageError);
  EXPECT_THROW(lde::data::open_dataset((kIo / "opv2v").string(), {.format = "v2xsim"}), lde::UsageError);
  EXPECT_THROW(lde::data::open_dataset((kIo / "opv2v").string(), {.format = "dair"}), lde::UsageError);
  EXPECT_THROW(lde::data::open_dataset((kIo / "opv2v").string(), {.format = "kitti"}), lde::UsageError);
}

// simulate → export OPV2V → read: clouds exact, boxes and poses within 1e-5 after the handedness
// flip, ids, classes, kinds, LiDAR specs, points per agent and splits kept.
TEST(OpenReaders, SimulateExportOpv2vReadGivesTheSameFrames) {
  for (const char* preset : {"source", "dair"}) {
    SCOPED_TRACE(preset);
    lde::sim::SimOptions o = lde::sim::default_options(preset, 11);
    o.sequences = 3;
    o.frames_per_sequence = 1;
    const lde::sim::SimDataset sim(o);
    const fs::path out = lde::test::temp_dir(std::string("sim_opv2v_") + preset) / "opv2v";
    lde::io::export_opv2v(sim, out, {.progress = {.mode = lde::ProgressOptions::Mode::silent}});
    const auto back = lde::data::open_dataset(out.string());  // auto-detected as OPV2V
    ASSERT_EQ(back->size(), sim.size());
    EXPECT_EQ(back->info().domain, sim.info().domain);
    EXPECT_EQ(back->info().bev_range, sim.info().bev_range);
    for (const char* split : {"train", "val", "test"}) EXPECT_EQ(back->split(split), sim.split(split)) << split;
    for (std::size_t i = 0; i < sim.size(); ++i) {
      SCOPED_TRACE(i);
      const auto want = sim.frame(i);
      ASSERT_FALSE(want.objects.empty());
      lde::test::expect_same_frame(back->frame(i), want, /*box_tol=*/1e-5);
    }
    fs::remove_all(out.parent_path());
  }
}
