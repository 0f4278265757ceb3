#include "lde/core/dataset.hpp"

#include "lde/core/error.hpp"

namespace lde::core {

const std::vector<std::string>& standard_splits() {
  static const std::vector<std::string> kSplits{"train", "val", "test"};
  return kSplits;
}

std::vector<std::size_t> Dataset::split(const std::string& name) const {
  if (name == "all") {
    std::vector<std::size_t> all(size());
    for (std::size_t i = 0; i < all.size(); ++i) all[i] = i;
    return all;
  }
  return split_indices(name == "adaptation" ? std::string("train") : name);
}

void IndexedDataset::add_split(const std::string& name, std::vector<std::size_t> indices) {
  auto [it, added] = splits_.insert_or_assign(name, std::move(indices));
  if (added) split_order_.push_back(name);
}

std::vector<std::size_t> IndexedDataset::split_indices(const std::string& name) const {
  auto it = splits_.find(name);
  if (it == splits_.end()) throw UsageError(unknown_split_message(name));
  return it->second;
}

std::string IndexedDataset::unknown_split_message(const std::string& name) const {
  return source_ + ": no split '" + name + "' (" + split_list() + ")";
}

std::string IndexedDataset::split_list() const {
  std::string out;
  for (const auto& s : split_order_) out += (out.empty() ? "" : ", ") + s;
  return out;
}

std::vector<std::size_t> split_indices(const Dataset& dataset, const std::string& split,
                                       std::size_t limit) {
  std::vector<std::size_t> idx = dataset.split(split);
  if (limit > 0 && idx.size() > limit) idx.resize(limit);
  return idx;
}

std::vector<std::string> split_of_sequences(std::size_t n) {
  std::vector<std::string> out(n, "train");
  if (n < 3) {
    if (n == 2) out[1] = "test";
    return out;
  }
  // Every block of 10: positions 8 → val, 9 → test. Short tails still get one of each when the
  // whole dataset is smaller than 10, so that every split exists.
  for (std::size_t i = 0; i < n; ++i) {
    const std::size_t r = i % 10;
    if (r == 8) out[i] = "val";
    if (r == 9) out[i] = "test";
  }
  if (n < 10) {
    out[n - 2] = "val";
    out[n - 1] = "test";
  }
  return out;
}

}  // namespace lde::core
