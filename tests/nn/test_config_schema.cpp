// The detector profile on the options schema (nn/options.hpp): to_yaml must write exactly what the
// hand-written emitter wrote, because its digest is part of experiment stage keys and of
// models/manifest.json's recipes.
#include <gtest/gtest.h>

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>

#include "lde/core/error.hpp"
#include "lde/core/options_json.hpp"
#include "lde/nn/config.hpp"
#include "lde/nn/options.hpp"

namespace {

namespace fs = std::filesystem;

std::string read_file(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// tests/nn/golden/<name>.yaml: nn::to_yaml of the shipped profiles (and of DetectorConfig{}) as the
// hand-written emitter wrote them, captured from the build before the schema.
std::string golden(const std::string& name) {
  return read_file(fs::path(LDE_SOURCE_DIR) / "tests" / "nn" / "golden" / (name + ".yaml"));
}

std::string profile_yaml(const std::string& name) {
  return lde::nn::to_yaml(
      lde::nn::load_config(fs::path(LDE_SOURCE_DIR) / "configs" / "profiles" / (name + ".yaml")));
}

std::string fnv1a64_of_json_string(const std::string& s) {
  const std::string dumped = nlohmann::json(s).dump();
  std::uint64_t h = 0xcbf29ce484222325ULL;
  for (unsigned char c : dumped) {
    h ^= c;
    h *= 0x100000001b3ULL;
  }
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(h));
  return buf;
}

TEST(ConfigSchema, ToYamlIsByteIdenticalForTheShippedProfiles) {
  for (const char* name : {"tiny", "quick", "paper"}) {
    const std::string expected = golden(name);
    ASSERT_FALSE(expected.empty()) << name;
    EXPECT_EQ(profile_yaml(name), expected) << name;
  }
  EXPECT_EQ(lde::nn::to_yaml(lde::nn::DetectorConfig{}), golden("default"));
  // The digest experiment stage keys and models/manifest.json record for the quick profile.
  EXPECT_EQ(fnv1a64_of_json_string(profile_yaml("quick")), "e5e00c02b217c484");
}

TEST(ConfigSchema, ErrorsNameTheLine) {
  try {
    (void)lde::nn::config_from_yaml("name: x\ntrain:\n  augment:\n    rotation_rad: 4\n", "p.yaml");
    FAIL();
  } catch (const lde::ConfigError& e) {
    EXPECT_EQ(e.key(), "train.augment.rotation_rad");
    EXPECT_EQ(std::string(e.what()),
              "p.yaml: train.augment.rotation_rad: must be in [0, 3.2], got 4 (line 4)");
  }
  try {
    (void)lde::nn::config_from_yaml("pillar:\n  voxel_size_m: 0.4\n  max_pilars: 3\n", "p.yaml");
    FAIL();
  } catch (const lde::ConfigError& e) {
    EXPECT_EQ(e.key(), "pillar.max_pilars");
    EXPECT_NE(std::string(e.what()).find("known here: voxel_size_m, z_min_m"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("(line 3)"), std::string::npos);
  }
}

TEST(ConfigSchema, CanonicalJsonOfAProfile) {
  const auto j = lde::opt::to_json(lde::nn::DetectorConfig{});
  EXPECT_EQ(j.begin().key(), "name");
  EXPECT_EQ(j["backbone"]["num_filters"], nlohmann::json::parse("[64, 128, 256]"));
  EXPECT_EQ(j["train"]["augment"]["scale_max"], 1.05);
}

}  // namespace
