#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <random>

#include "lde/core/error.hpp"
#include "lde/io/atomic_file.hpp"
#include "lde/io/native.hpp"

namespace lde::io {
namespace {

namespace fs = std::filesystem;

// A small in-memory dataset with awkward values, so that a lossy writer shows.
class MemoryDataset final : public core::Dataset {
 public:
  std::vector<core::Frame> frames;
  std::map<std::string, std::vector<std::size_t>> splits;
  std::vector<std::string> order;
  core::DatasetInfo meta{"sim:test", "v2xsim", {-51.2, 51.2, -38.4, 38.4}};
  int fail_at = -1;  // frame(i) throws for this i

  core::DatasetInfo info() const override { return meta; }
  std::size_t size() const override { return frames.size(); }
  core::Frame frame(std::size_t i) const override {
    if (static_cast<int>(i) == fail_at) throw DataError("memory", "frame", "simulated failure");
    return frames.at(i);
  }
  std::vector<std::string> split_names() const override { return order; }

 protected:
  std::vector<std::size_t> split_indices(const std::string& name) const override {
    auto it = splits.find(name);
    if (it == splits.end()) throw UsageError("no split " + name);
    return it->second;
  }
};

core::Frame make_frame(const std::string& seq, int index, std::uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-80.f, 80.f);
  std::uniform_real_distribution<double> ud(-3.0, 3.0);
  core::Frame f;
  f.sequence = seq;
  f.index = index;
  f.timestamp_s = 0.1 * index + 1.0 / 3.0;
  for (int a = 0; a < 3; ++a) {
    core::AgentFrame ag;
    ag.id = a == 2 ? 17 : a;
    ag.kind = a == 2 ? core::AgentKind::infrastructure : core::AgentKind::vehicle;
    ag.T_world_from_sensor = core::make_pose(ud(rng) * 100, ud(rng) * 100, 1.9 + ud(rng),
                                             0.01 * ud(rng), 0.02 * ud(rng), ud(rng));
    ag.lidar.vertical_angles_deg = core::LidarSpec::uniform_angles(a == 2 ? 40 : 32, 10.67, -30.67);
    ag.lidar.azimuth_steps = 1800 + a;
    ag.lidar.horizontal_fov_deg = a == 2 ? 100.0 : 360.0;
    ag.lidar.range_m = 100.0 + a / 7.0;
    ag.lidar.dropout = 0.0123;
    const int n = a == 1 ? 0 : 500 + 37 * a;  // one agent with an empty scan
    for (int i = 0; i < n; ++i) ag.cloud.push_back(u(rng), u(rng), u(rng) / 20, (i % 7) / 7.0f);
    if (n > 3) {
      ag.cloud.xyzi[1] = -0.0f;
      ag.cloud.xyzi[5] = std::numeric_limits<float>::denorm_min();
    }
    if (ag.kind == core::AgentKind::vehicle)
      ag.box_world = core::Box3D{ud(rng), ud(rng), 0.8, 4.7, 1.9, 1.6, ud(rng)};
    f.agents.push_back(std::move(ag));
  }
  for (int i = 0; i < 5; ++i) {
    core::Object o;
    o.id = 100 + i;
    o.cls = i == 3 ? core::ObjectClass::pedestrian : core::ObjectClass::vehicle;
    o.type = i == 3 ? "pedestrian" : "car";
    o.box_world = {ud(rng) * 30, ud(rng) * 30, ud(rng), 4 + ud(rng), 1.8, 1.5, ud(rng)};
    if (i != 4) o.points_per_agent = {static_cast<std::uint32_t>(i * 3), 0, 4000000000u};
    f.objects.push_back(o);
  }
  return f;
}

MemoryDataset make_dataset() {
  MemoryDataset d;
  const char* seqs[] = {"s0", "s1", "town_2021-08.x"};
  std::uint32_t seed = 1;
  for (const char* s : seqs)
    for (int i = 0; i < 2; ++i) d.frames.push_back(make_frame(s, i * 10 + 3, seed++));
  d.splits = {{"train", {0, 1, 2, 3}}, {"val", {4, 5}}, {"test", {5}}};  // test: part of a sequence
  d.order = {"train", "val", "test"};
  return d;
}

fs::path temp_dir(const std::string& name) {
  fs::path p = fs::temp_directory_path() / ("lde_test_io_" + std::to_string(::getpid())) / name;
  fs::remove_all(p);
  fs::create_directories(p.parent_path());
  return p;
}

bool same_bits(const std::vector<float>& a, const std::vector<float>& b) {
  return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), 4 * a.size()) == 0);
}

void expect_frames_identical(const core::Frame& a, const core::Frame& b) {
  EXPECT_EQ(a.sequence, b.sequence);
  EXPECT_EQ(a.index, b.index);
  EXPECT_EQ(a.timestamp_s, b.timestamp_s);
  ASSERT_EQ(a.agents.size(), b.agents.size());
  for (std::size_t i = 0; i < a.agents.size(); ++i) {
    const auto& x = a.agents[i];
    const auto& y = b.agents[i];
    EXPECT_EQ(x.id, y.id);
    EXPECT_EQ(x.kind, y.kind);
    EXPECT_TRUE(x.T_world_from_sensor.matrix() == y.T_world_from_sensor.matrix()) << "agent " << i;
    EXPECT_EQ(x.lidar, y.lidar);
    EXPECT_EQ(x.box_world, y.box_world);
    EXPECT_TRUE(same_bits(x.cloud.xyzi, y.cloud.xyzi)) << "agent " << i;
  }
  ASSERT_EQ(a.objects.size(), b.objects.size());
  for (std::size_t i = 0; i < a.objects.size(); ++i) {
    EXPECT_EQ(a.objects[i].id, b.objects[i].id);
    EXPECT_EQ(a.objects[i].cls, b.objects[i].cls);
    EXPECT_EQ(a.objects[i].type, b.objects[i].type);
    EXPECT_EQ(a.objects[i].box_world, b.objects[i].box_world);  // exact doubles
    EXPECT_EQ(a.objects[i].points_per_agent, b.objects[i].points_per_agent);
  }
}

void write_text(const fs::path& p, const std::string& s) {
  std::ofstream out(p, std::ios::binary | std::ios::trunc);
  out << s;
}

// Runs f, expects a DataError, returns it.
template <class F>
DataError data_error(F&& f) {
  try {
    f();
  } catch (const DataError& e) {
    return e;
  }
  ADD_FAILURE() << "expected a DataError";
  return DataError("", "", "none");
}

TEST(Native, RoundTripIsBitExact) {
  const MemoryDataset src = make_dataset();
  const fs::path dir = temp_dir("roundtrip");
  NativeWriteOptions opt;
  opt.attributes = {{"preset", "v2xsim"}, {"seed", "42"}, {"note", "a: b # not a comment"}};
  opt.progress.mode = ProgressOptions::Mode::silent;
  write_native_dataset(src, dir, opt);
  EXPECT_FALSE(fs::exists(fs::path(dir.string() + ".partial")));

  const NativeDataset back(dir);
  EXPECT_EQ(back.info().name, src.meta.name);
  EXPECT_EQ(back.info().domain, src.meta.domain);
  EXPECT_EQ(back.info().bev_range, src.meta.bev_range);
  EXPECT_EQ(back.attributes(), opt.attributes);
  EXPECT_EQ(back.split_names(), src.order);
  for (const auto& s : src.order) EXPECT_EQ(back.split(s), src.split(s)) << s;
  EXPECT_EQ(back.split("adaptation"), src.split("train"));
  EXPECT_EQ(back.split("all").size(), 6u);
  EXPECT_THROW((void)back.split("holdout"), UsageError);
  ASSERT_EQ(back.size(), src.size());
  for (std::size_t i = 0; i < src.size(); ++i)
    expect_frames_identical(src.frames[i], back.frame(i));
  EXPECT_THROW((void)back.frame(6), Error);

  // Re-writing a NativeDataset keeps its attributes; options add to them.
  NativeWriteOptions opt2;
  opt2.progress.mode = ProgressOptions::Mode::silent;
  opt2.attributes = {{"seed", "43"}};
  const fs::path dir2 = temp_dir("roundtrip2");
  write_native_dataset(back, dir2, opt2);
  const NativeDataset again(dir2);
  EXPECT_EQ(again.attributes().at("seed"), "43");
  EXPECT_EQ(again.attributes().at("preset"), "v2xsim");
  expect_frames_identical(src.frames[5], again.frame(5));
}

class NativeCorruption : public ::testing::Test {
 protected:
  void SetUp() override {
    dir = temp_dir(::testing::UnitTest::GetInstance()->current_test_info()->name());
    NativeWriteOptions opt;
    opt.progress.mode = ProgressOptions::Mode::silent;
    write_native_dataset(make_dataset(), dir, opt);
    frame_dir = dir / "frames" / "s1" / "000013";
    frame_json = (frame_dir / "frame.json").string();
    frame_text = read_file(frame_json);
    yaml = (dir / "dataset.yaml").string();
    yaml_text = read_file(yaml);
  }
  void replace_in(const std::string& file, std::string& text, const std::string& from,
                  const std::string& to) {
    const auto pos = text.find(from);
    ASSERT_NE(pos, std::string::npos) << from;
    std::string t = text;
    t.replace(pos, from.size(), to);
    write_text(file, t);
  }
  fs::path dir, frame_dir;
  std::string frame_json, frame_text, yaml, yaml_text;
};

TEST_F(NativeCorruption, TruncatedPointFileNamesTheFile) {
  const fs::path bin = frame_dir / "agent_0.bin";
  const std::string bytes = read_file(bin);
  write_text(bin, bytes.substr(0, bytes.size() - 5));
  const NativeDataset ds(dir);
  const DataError e = data_error([&] { (void)ds.frame(3); });
  EXPECT_EQ(e.path(), bin.string());
  EXPECT_NE(std::string(e.what()).find("truncated"), std::string::npos) << e.what();
}

TEST_F(NativeCorruption, NaNPointIsRejected) {
  const fs::path bin = frame_dir / "agent_17.bin";
  std::string bytes = read_file(bin);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  std::memcpy(bytes.data() + 16 * 7 + 4, &nan, 4);
  write_text(bin, bytes);
  const DataError e = data_error([&] { (void)read_native_frame(frame_dir); });
  EXPECT_EQ(e.path(), bin.string());
  EXPECT_EQ(e.field(), "points[7]");
}

TEST_F(NativeCorruption, MissingPointFileIsAnIoError) {
  fs::remove(frame_dir / "agent_1.bin");
  EXPECT_THROW((void)read_native_frame(frame_dir), IoError);
}

TEST_F(NativeCorruption, TruncatedFrameJson) {
  write_text(frame_json, frame_text.substr(0, frame_text.size() / 2));
  const DataError e = data_error([&] { (void)read_native_frame(frame_dir); });
  EXPECT_EQ(e.path(), frame_json);
  EXPECT_NE(std::string(e.what()).find("malformed JSON"), std::string::npos);
}

TEST_F(NativeCorruption, WrongFrameVersion) {
  replace_in(frame_json, frame_text, "\"format_version\": 1", "\"format_version\": 2");
  const DataError e = data_error([&] { (void)read_native_frame(frame_dir); });
  EXPECT_EQ(e.field(), "format_version");
  EXPECT_EQ(e.path(), frame_json);
}

TEST_F(NativeCorruption, MissingFieldIsNamedByItsPath) {
  // The first object's yaw: remove the key.
  const auto objects = frame_text.find("\"objects\"");
  const auto yaw = frame_text.find(",\"yaw\":", objects);
  const auto end = frame_text.find('}', yaw);
  std::string t = frame_text;
  t.erase(yaw, end - yaw);
  write_text(frame_json, t);
  const DataError e = data_error([&] { (void)read_native_frame(frame_dir); });
  EXPECT_EQ(e.field(), "objects[0].box_world.yaw") << e.what();
}

TEST_F(NativeCorruption, WrongTypeAndRangeAreNamed) {
  replace_in(frame_json, frame_text, "\"azimuth_steps\":1800", "\"azimuth_steps\":\"1800\"");
  EXPECT_EQ(data_error([&] { (void)read_native_frame(frame_dir); }).field(),
            "agents[0].lidar.azimuth_steps");
  replace_in(frame_json, frame_text, "\"dropout\":0.0123", "\"dropout\":1.5");
  EXPECT_EQ(data_error([&] { (void)read_native_frame(frame_dir); }).field(),
            "agents[0].lidar.dropout");
  replace_in(frame_json, frame_text, "\"kind\":\"vehicle\"", "\"kind\":\"drone\"");
  EXPECT_EQ(data_error([&] { (void)read_native_frame(frame_dir); }).field(), "agents[0].kind");
  replace_in(frame_json, frame_text, "\"class\":\"pedestrian\"", "\"class\":\"tree\"");
  EXPECT_EQ(data_error([&] { (void)read_native_frame(frame_dir); }).field(), "objects[3].class");
  replace_in(frame_json, frame_text, "\"points_per_agent\":[0,", "\"points_per_agent\":[-1,");
  EXPECT_EQ(data_error([&] { (void)read_native_frame(frame_dir); }).field(),
            "objects[0].points_per_agent[0]");
}

TEST_F(NativeCorruption, PointCountMismatchAndBadPose) {
  // One count too many for the agent's file.
  replace_in(frame_json, frame_text, "\"points\":500", "\"points\":501");
  EXPECT_THROW((void)read_native_frame(frame_dir), DataError);
  // Scale the rotation: not a rotation any more.
  const auto first = frame_text.find("\"T_world_from_sensor\":[[") + 24;
  std::string bad = frame_text;
  bad.replace(first, frame_text.find(',', first) - first, "1.5");
  write_text(frame_json, bad);
  EXPECT_EQ(data_error([&] { (void)read_native_frame(frame_dir); }).field(),
            "agents[0].T_world_from_sensor");
}

TEST_F(NativeCorruption, DatasetYamlErrors) {
  replace_in(yaml, yaml_text, "format_version: 1", "format_version: 7");
  DataError e = data_error([&] { NativeDataset d(dir); });
  EXPECT_EQ(e.path(), yaml);
  EXPECT_EQ(e.field(), "format_version");

  replace_in(yaml, yaml_text, "format: lde-native", "format: kitti");
  EXPECT_EQ(data_error([&] { NativeDataset d(dir); }).field(), "format");

  write_text(yaml, yaml_text.substr(0, yaml_text.find("splits:")) +
                       yaml_text.substr(yaml_text.find("\nframes:")));
  EXPECT_EQ(data_error([&] { NativeDataset d(dir); }).field(), "splits");

  write_text(yaml, yaml_text + "\n  - {sequence: \"s0\", index: \"three\"}\n");
  EXPECT_NE(data_error([&] { NativeDataset d(dir); }).field().find(".index"), std::string::npos);

  replace_in(yaml, yaml_text, "x_max: 51.2", "x_max: -60");
  EXPECT_EQ(data_error([&] { NativeDataset d(dir); }).field(), "bev_range");

  replace_in(yaml, yaml_text, "\"s0\", \"s1\"", "\"s0\", \"s9\"");
  EXPECT_EQ(data_error([&] { NativeDataset d(dir); }).field(), "splits.train.sequences[1]");

  replace_in(yaml, yaml_text, "attributes:\n", "attributes:\n  ? [a, b]\n  : x\n");
  EXPECT_NE(std::string(data_error([&] { NativeDataset d(dir); }).what()).find("malformed YAML"),
            std::string::npos);

  write_text(yaml, "format: [unclosed\n");
  EXPECT_NE(std::string(data_error([&] { NativeDataset d(dir); }).what()).find("malformed YAML"),
            std::string::npos);

  fs::remove(yaml);
  EXPECT_THROW(NativeDataset d(dir), IoError);
}

TEST_F(NativeCorruption, FrameListedUnderTheWrongKey) {
  replace_in(frame_json, frame_text, "\"index\": 13", "\"index\": 14");
  NativeDataset ds(dir);
  EXPECT_EQ(data_error([&] { (void)ds.frame(3); }).field(), "sequence");
}

TEST(NativeAtomicity, ExistingDirectoryIsKeptUnlessOverwrite) {
  const fs::path dir = temp_dir("exists");
  NativeWriteOptions opt;
  opt.progress.mode = ProgressOptions::Mode::silent;
  MemoryDataset d = make_dataset();
  write_native_dataset(d, dir, opt);
  const std::string before = read_file(dir / "dataset.yaml");
  d.meta.domain = "dair";
  EXPECT_THROW(write_native_dataset(d, dir, opt), IoError);
  EXPECT_EQ(read_file(dir / "dataset.yaml"), before);
  opt.overwrite = true;
  write_native_dataset(d, dir, opt);
  EXPECT_EQ(NativeDataset(dir).info().domain, "dair");
}

TEST(NativeAtomicity, FailedWriteLeavesNothingOrThePreviousDataset) {
  const fs::path dir = temp_dir("failing");
  NativeWriteOptions opt;
  opt.progress.mode = ProgressOptions::Mode::silent;
  MemoryDataset d = make_dataset();
  d.fail_at = 4;
  EXPECT_THROW(write_native_dataset(d, dir, opt), DataError);
  EXPECT_FALSE(fs::exists(dir));
  EXPECT_FALSE(fs::exists(fs::path(dir.string() + ".partial")));

  d.fail_at = -1;
  write_native_dataset(d, dir, opt);
  d.fail_at = 5;
  d.meta.domain = "dair";
  opt.overwrite = true;
  EXPECT_THROW(write_native_dataset(d, dir, opt), DataError);
  const NativeDataset still(dir);
  EXPECT_EQ(still.info().domain, "v2xsim");
  EXPECT_EQ(still.size(), 6u);
  EXPECT_FALSE(fs::exists(fs::path(dir.string() + ".partial")));
}

TEST(NativeWriter, RejectsBadFrames) {
  const fs::path dir = temp_dir("badframe");
  core::Frame f = make_frame("s0", 1, 9);
  f.sequence = "../escape";
  EXPECT_EQ(data_error([&] { write_native_frame(f, dir); }).field(), "sequence");
  f = make_frame("s0", 1, 9);
  f.agents[0].cloud.xyzi[6] = std::numeric_limits<float>::infinity();
  EXPECT_EQ(data_error([&] { write_native_frame(f, dir); }).field(), "agents[0].cloud[1]");
  f = make_frame("s0", 1, 9);
  f.objects[1].points_per_agent = {1};
  EXPECT_EQ(data_error([&] { write_native_frame(f, dir); }).field(), "objects[1].points_per_agent");
  f = make_frame("s0", 1, 9);
  f.agents[2].id = 0;
  EXPECT_EQ(data_error([&] { write_native_frame(f, dir); }).field(), "agents[2].id");
  f = make_frame("s0", 1, 9);
  f.objects[0].box_world.yaw = std::nan("");
  EXPECT_EQ(data_error([&] { write_native_frame(f, dir); }).field(), "objects[0].box_world");
  EXPECT_FALSE(fs::exists(dir / "frame.json"));
}

TEST(AtomicFile, FailedWriteKeepsThePreviousFileAndLeavesNoTemporary) {
  const fs::path dir = temp_dir("atomic");
  fs::create_directories(dir);
  write_file_atomic(dir / "a.txt", std::string_view("first"));
  EXPECT_EQ(read_file(dir / "a.txt"), "first");
  write_file_atomic(dir / "a.txt", std::string_view("second, longer"));
  EXPECT_EQ(read_file(dir / "a.txt"), "second, longer");
  // Renaming over a non-empty directory fails: the temporary must be cleaned up.
  fs::create_directories(dir / "d" / "x");
  EXPECT_THROW(write_file_atomic(dir / "d", std::string_view("data")), IoError);
  EXPECT_THROW(write_file_atomic(dir / "missing" / "a.txt", std::string_view("x")), IoError);
  for (const auto& e : fs::directory_iterator(dir)) {
    EXPECT_EQ(e.path().filename().string().find(".tmp."), std::string::npos) << e.path();
  }
  EXPECT_EQ(read_file(dir / "a.txt"), "second, longer");
  EXPECT_THROW((void)read_file(dir / "nope.txt"), IoError);
  EXPECT_THROW((void)read_file(dir / "d"), IoError);
  write_file_atomic(dir / "empty", std::string_view(""));
  EXPECT_EQ(read_file(dir / "empty"), "");
}

}  // namespace
}  // namespace lde::io
