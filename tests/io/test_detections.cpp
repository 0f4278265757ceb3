#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "lde/core/error.hpp"
#include "lde/io/atomic_file.hpp"
#include "lde/io/detections.hpp"

namespace lde::io {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

fs::path temp_file(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() / ("lde_test_det_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  return dir / name;
}

DetectionSet sample() {
  DetectionSet s;
  s.extra = {{"model", "pointpillars"}, {"config", {{"tau", 0.25}}}};
  FrameDetections f1;
  f1.sequence = "seq_a";
  f1.index = 12;
  f1.extra = {{"timestamp_s", 1.25}};
  Detection d;
  d.box = {10.123456789012345, -3.3, -0.9, 4.5, 1.9, 1.6, -3.0};
  d.score = 0.8712345678;
  d.extra = {{"id", 7}, {"source", "cp"}};
  f1.boxes.push_back(d);
  d.box = {1e-300, 2.0, 0.0, 0.0, 0.0, 0.0, 3.14};  // degenerate box, tiny value
  d.score = 0.0;
  d.cls = "vehicle";
  d.extra = json::object();
  f1.boxes.push_back(d);
  FrameDetections f2;
  f2.sequence = "seq_b";
  f2.index = 0;  // a frame with no boxes
  s.frames = {f1, f2};
  return s;
}

std::string error_field(const json& j) {
  try {
    (void)detections_from_json(j, "P.json");
  } catch (const DataError& e) {
    EXPECT_EQ(e.path(), "P.json");
    return e.field();
  }
  ADD_FAILURE() << "expected a DataError for " << j.dump();
  return "";
}

TEST(Detections, RoundTripKeepsValuesAndExtraKeys) {
  const DetectionSet s = sample();
  const fs::path p = temp_file("rt.json");
  write_detections(s, p);
  const DetectionSet back = read_detections(p);
  EXPECT_EQ(back.coordinates, "learner");
  EXPECT_EQ(back.extra, s.extra);
  ASSERT_EQ(back.frames.size(), 2u);
  EXPECT_EQ(back.frames[0].sequence, "seq_a");
  EXPECT_EQ(back.frames[0].index, 12);
  EXPECT_EQ(back.frames[0].extra, s.frames[0].extra);
  ASSERT_EQ(back.frames[0].boxes.size(), 2u);
  for (int i = 0; i < 2; ++i) {
    EXPECT_EQ(back.frames[0].boxes[i].box, s.frames[0].boxes[i].box);  // exact doubles
    EXPECT_EQ(back.frames[0].boxes[i].score, s.frames[0].boxes[i].score);
    EXPECT_EQ(back.frames[0].boxes[i].cls, s.frames[0].boxes[i].cls);
    EXPECT_EQ(back.frames[0].boxes[i].extra, s.frames[0].boxes[i].extra);
  }
  EXPECT_TRUE(back.frames[1].boxes.empty());
  ASSERT_NE(back.find("seq_b", 0), nullptr);
  EXPECT_EQ(back.find("seq_b", 1), nullptr);
  EXPECT_EQ(back.find("seq_a", 12)->boxes.size(), 2u);
  // The JSON API gives the same document.
  EXPECT_EQ(to_json(back), to_json(s));
  EXPECT_EQ(to_json(s)["frames"][0]["boxes"][0]["source"], "cp");
}

TEST(Detections, GroundTruthHasNoScore) {
  json j = to_json(sample());
  j["frames"][0]["boxes"][0].erase("score");
  const DetectionSet s = detections_from_json(j, "G.json");
  EXPECT_FALSE(s.frames[0].boxes[0].score.has_value());
  EXPECT_FALSE(to_json(s)["frames"][0]["boxes"][0].contains("score"));
}

TEST(Detections, BadFieldsAreNamedByJsonPath) {
  const json good = to_json(sample());
  json j = good;
  j["frames"][0]["boxes"][1].erase("yaw");
  EXPECT_EQ(error_field(j), "frames[0].boxes[1].yaw");
  j = good;
  j["frames"][0]["boxes"][0]["l"] = -1.0;
  EXPECT_EQ(error_field(j), "frames[0].boxes[0].l");
  j = good;
  j["frames"][0]["boxes"][0]["h"] = 1e39;  // finite, but no box: a fine-tuning run diverged on it
  EXPECT_EQ(error_field(j), "frames[0].boxes[0].h");
  j = good;
  j["frames"][0]["boxes"][0]["y"] = -2e4;
  EXPECT_EQ(error_field(j), "frames[0].boxes[0].y");
  j = good;
  j["frames"][0]["boxes"][0]["x"] = "10";
  EXPECT_EQ(error_field(j), "frames[0].boxes[0].x");
  j = good;
  j["frames"][0]["boxes"][0]["score"] = true;
  EXPECT_EQ(error_field(j), "frames[0].boxes[0].score");
  j = good;
  j["frames"][0]["boxes"][0].erase("class");
  EXPECT_EQ(error_field(j), "frames[0].boxes[0].class");
  j = good;
  j["frames"][1]["index"] = 1.5;
  EXPECT_EQ(error_field(j), "frames[1].index");
  j = good;
  j["frames"][1]["index"] = -2;
  EXPECT_EQ(error_field(j), "frames[1].index");
  j = good;
  j["frames"][1]["sequence"] = "seq_a";
  j["frames"][1]["index"] = 12;
  EXPECT_EQ(error_field(j), "frames[1]");  // duplicate frame
  j = good;
  j["frames"][1]["boxes"] = json::object();
  EXPECT_EQ(error_field(j), "frames[1].boxes");
  j = good;
  j["version"] = 2;
  EXPECT_EQ(error_field(j), "version");
  j = good;
  j["format"] = "kitti";
  EXPECT_EQ(error_field(j), "format");
  j = good;
  j["coordinates"] = "world";
  EXPECT_EQ(error_field(j), "coordinates");
  j = good;
  j.erase("frames");
  EXPECT_EQ(error_field(j), "frames");
  EXPECT_EQ(error_field(json::array()), "");
}

TEST(Detections, MalformedAndTruncatedFiles) {
  const fs::path p = temp_file("trunc.json");
  write_detections(sample(), p);
  const std::string text = read_file(p);
  {
    std::ofstream out(p, std::ios::trunc);
    out << text.substr(0, text.size() / 2);
  }
  try {
    (void)read_detections(p);
    FAIL() << "expected DataError";
  } catch (const DataError& e) {
    EXPECT_EQ(e.path(), p.string());
    EXPECT_NE(std::string(e.what()).find("malformed JSON"), std::string::npos);
  }
  EXPECT_THROW((void)read_detections(temp_file("absent.json")), IoError);
}

TEST(Detections, DeepNestingIsRefusedBeforeItOverflowsTheStack) {
  // nlohmann::json parses any depth but copies recursively: 200 000 nested arrays in an extra
  // key (a label file's provenance) overflowed the stack (scripts/malformed.sh, lde adapt).
  const fs::path p = temp_file("deep.json");
  const std::size_t n = 200000;
  {
    std::ofstream out(p, std::ios::trunc);
    out << R"({"format": "lde-detections", "version": 1, "coordinates": "learner", "frames": [], )"
        << R"("provenance": {"method": "lde", "note": "[{\"]]", "input": )" << std::string(n, '[')
        << std::string(n, ']') << "}}";
  }
  try {
    (void)read_detections(p);
    FAIL() << "expected DataError";
  } catch (const DataError& e) {
    EXPECT_EQ(e.path(), p.string());
    EXPECT_NE(std::string(e.what()).find("nested deeper than"), std::string::npos) << e.what();
  }
  // Brackets inside strings do not count; 200 levels are fine.
  {
    std::ofstream out(p, std::ios::trunc);
    out << R"({"format": "lde-detections", "version": 1, "coordinates": "learner", "frames": [], )"
        << R"("note": ")" << std::string(1000, '[') << R"(", "provenance": )" << std::string(200, '[')
        << std::string(200, ']') << "}";
  }
  EXPECT_NO_THROW((void)read_detections(p));
}

TEST(Detections, FailedWriteKeepsThePreviousFile) {
  const fs::path p = temp_file("keep.json");
  write_detections(sample(), p);
  const std::string before = read_file(p);
  DetectionSet bad = sample();
  bad.frames[0].boxes[1].box.yaw = std::nan("");
  EXPECT_THROW(write_detections(bad, p), DataError);
  EXPECT_EQ(read_file(p), before);
  bad = sample();
  bad.frames[0].boxes[0].box.l = 5e3;  // what read_detections would refuse
  EXPECT_THROW(write_detections(bad, p), DataError);
  EXPECT_EQ(read_file(p), before);
  EXPECT_THROW(write_detections(sample(), temp_file("no_dir") / "x.json"), IoError);
}

}  // namespace
}  // namespace lde::io
