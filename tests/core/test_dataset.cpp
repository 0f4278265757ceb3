// core::Dataset's shared code: the "all" and "adaptation" split names, the 8:1:1 sequence split.
#include <gtest/gtest.h>

#include <map>

#include "lde/core/dataset.hpp"
#include "lde/core/error.hpp"

namespace {

using lde::core::Dataset;
using Indices = std::vector<std::size_t>;

/// Seven frames; train = {0, 2, 3, 5}, test = {6}, val empty.
class StubDataset final : public Dataset {
 public:
  lde::core::DatasetInfo info() const override { return {"stub", "source", {}}; }
  std::size_t size() const override { return 7; }
  lde::core::Frame frame(std::size_t) const override { return {}; }
  std::vector<std::string> split_names() const override { return {"train", "val", "test"}; }

 protected:
  std::vector<std::size_t> split_indices(const std::string& name) const override {
    auto it = splits_.find(name);
    if (it == splits_.end()) throw lde::UsageError("no split '" + name + "'");
    return it->second;
  }

 private:
  std::map<std::string, Indices> splits_{{"train", {0, 2, 3, 5}}, {"val", {}}, {"test", {6}}};
};

TEST(Dataset, SplitAllIsEveryFrameInOrder) {
  const StubDataset ds;
  EXPECT_EQ(ds.split("all"), (Indices{0, 1, 2, 3, 4, 5, 6}));
}

TEST(Dataset, AdaptationIsTheTrainSplit) {
  const StubDataset ds;
  EXPECT_EQ(ds.split("adaptation"), (Indices{0, 2, 3, 5}));
  EXPECT_EQ(ds.split("train"), ds.split("adaptation"));
  EXPECT_TRUE(ds.split("val").empty());
  EXPECT_THROW((void)ds.split("holdout"), lde::UsageError);
}

TEST(SplitIndices, CutsToTheFirstLimitFrames) {
  const StubDataset ds;
  using lde::core::split_indices;
  EXPECT_EQ(split_indices(ds, "train", /*limit=*/0), (Indices{0, 2, 3, 5}));  // 0: all
  EXPECT_EQ(split_indices(ds, "train", /*limit=*/3), (Indices{0, 2, 3}));
  EXPECT_EQ(split_indices(ds, "train", /*limit=*/4), (Indices{0, 2, 3, 5}));  // exactly met
  EXPECT_EQ(split_indices(ds, "adaptation", /*limit=*/9), (Indices{0, 2, 3, 5}));
  EXPECT_EQ(split_indices(ds, "all", /*limit=*/2), (Indices{0, 1}));
  EXPECT_EQ(split_indices(ds, "test", /*limit=*/1), (Indices{6}));
  EXPECT_TRUE(split_indices(ds, "val", /*limit=*/5).empty());  // empty is not an error here
  EXPECT_THROW((void)split_indices(ds, "holdout", /*limit=*/1), lde::UsageError);
}

TEST(Dataset, StandardSplits) {
  EXPECT_EQ(lde::core::standard_splits(), (std::vector<std::string>{"train", "val", "test"}));
}

TEST(SplitOfSequences, EightOneOneInBlocksOfTen) {
  const auto s = lde::core::split_of_sequences(23);
  ASSERT_EQ(s.size(), 23u);
  for (std::size_t i = 0; i < s.size(); ++i) {
    const char* want = i % 10 == 8 ? "val" : i % 10 == 9 ? "test" : "train";
    EXPECT_EQ(s[i], want) << i;
  }
}

TEST(SplitOfSequences, FewSequencesStillHaveEverySplit) {
  using V = std::vector<std::string>;
  EXPECT_TRUE(lde::core::split_of_sequences(0).empty());
  EXPECT_EQ(lde::core::split_of_sequences(1), (V{"train"}));
  EXPECT_EQ(lde::core::split_of_sequences(2), (V{"train", "test"}));
  EXPECT_EQ(lde::core::split_of_sequences(3), (V{"train", "val", "test"}));
  EXPECT_EQ(lde::core::split_of_sequences(5), (V{"train", "train", "train", "val", "test"}));
}

}  // namespace
