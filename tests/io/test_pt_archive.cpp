// io::check_pt_archive on the hand-made archives of fuzz/make_pt_seeds.py (the checkpoint fuzz
// harness's seeds and its reduced crash inputs); LibTorch's own checkpoints go through it in
// tests/nn (Checkpoint.DamagedStorageAndMemoAreDataErrorsNotCrashes).
#include <gtest/gtest.h>

#include <filesystem>
#include <string>

#include "lde/core/error.hpp"
#include "lde/io/atomic_file.hpp"
#include "lde/io/pt_archive.hpp"

namespace lde::io {
namespace {

namespace fs = std::filesystem;

const fs::path kFuzz = fs::path(LDE_SOURCE_DIR) / "fuzz";

std::string seed(const std::string& name) { return read_file(kFuzz / "corpus" / "checkpoint" / name); }
std::string crash(const std::string& name) { return read_file(kFuzz / "crashes" / "checkpoint" / name); }

/// The DataError's field (the record) and message, or fails.
std::pair<std::string, std::string> rejected(const std::string& bytes) {
  try {
    check_pt_archive(bytes, "in.pt");
  } catch (const DataError& e) {
    EXPECT_EQ(e.path(), "in.pt");
    return {e.field(), e.what()};
  }
  ADD_FAILURE() << "accepted";
  return {};
}

TEST(PtArchive, AcceptsWhatLibTorchWritesAndListsItsStorages) {
  const auto info = check_pt_archive(seed("two-tensors.pt"), "two-tensors.pt");
  EXPECT_EQ(info.prefix, "archive");
  ASSERT_EQ(info.storages.size(), 2u);
  EXPECT_EQ(info.storages[0].record, "data/0");
  EXPECT_EQ(info.storages[0].type, "FloatStorage");
  EXPECT_EQ(info.storages[0].numel, 4);
  EXPECT_EQ(info.storages[0].itemsize, 4);
  EXPECT_EQ(info.storages[1].type, "LongStorage");
  EXPECT_EQ(info.storages[1].itemsize, 8);
  EXPECT_EQ(info.tensors, 2);
  EXPECT_EQ(info.record_sizes.at("data/1"), 48u);
  EXPECT_EQ(info.record_sizes.count("version"), 1u);

  EXPECT_EQ(check_pt_archive(seed("memo.pt"), "m").tensors, 2);  // BINGET of function and type
  EXPECT_EQ(check_pt_archive(seed("view.pt"), "v").tensors, 1);  // offset + strides inside
  EXPECT_EQ(check_pt_archive(seed("empty-tensor.pt"), "e").tensors, 1);
}

TEST(PtArchive, AStorageRecordShorterThanDeclaredIsNamed) {
  // Campaign #221: LibTorch 1.13 read past the shortened record (SIGSEGV).
  const auto [field, what] = rejected(crash("short-storage-record.pt"));
  EXPECT_EQ(field, "data/0");
  EXPECT_NE(what.find("holds 8 bytes"), std::string::npos) << what;
  EXPECT_NE(what.find("4 FloatStorage elements"), std::string::npos) << what;
}

TEST(PtArchive, AHugeMemoIndexIsRejectedBeforeAnythingIsAllocated) {
  // Campaign #740: LibTorch resized its memo table to the index (16 GB in 45 s).
  const auto [field, what] = rejected(crash("huge-memo-index.pt"));
  EXPECT_EQ(field, "data.pkl");
  EXPECT_NE(what.find("memo index 1409286504"), std::string::npos) << what;
}

TEST(PtArchive, ATensorReachingPastItsStorageIsNamed) {
  const auto [field, what] = rejected(crash("view-past-storage.pt"));
  EXPECT_EQ(field, "data/0");
  EXPECT_NE(what.find("element 4 of a storage of 4"), std::string::npos) << what;
}

TEST(PtArchive, TruncationsAndForeignFilesAreDataErrors) {
  const std::string good = seed("two-tensors.pt");
  // Every truncation (a torn write) is rejected, none crashes.
  for (std::size_t n = 0; n < good.size(); ++n) {
    try {
      check_pt_archive(std::string_view(good).substr(0, n), "t.pt");
      ADD_FAILURE() << "a truncation to " << n << " bytes passed";
    } catch (const DataError&) {
    }
  }
  EXPECT_EQ(rejected("not a zip at all, just text").first, "zip");
  // A pickle byte flipped into an opcode LibTorch never writes.
  std::string bad = good;
  const auto at = bad.find("ctorch._utils");
  ASSERT_NE(at, std::string::npos);
  bad[at] = 'I';  // protocol-0 INT
  EXPECT_EQ(rejected(bad).first, "data.pkl");
  // A storage whose record is gone: rename data/1 to data/9 (same length, so offsets hold).
  bad = good;
  for (std::size_t p = 0; (p = bad.find("archive/data/1", p)) != std::string::npos; ++p) bad[p + 13] = '9';
  EXPECT_EQ(rejected(bad).first, "data/1");
}

}  // namespace
}  // namespace lde::io
