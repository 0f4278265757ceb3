#pragma once

#include <cstddef>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "lde/core/frame.hpp"

namespace lde::core {

/// What a dataset says about itself.
struct DatasetInfo {
  std::string name;    // "sim:v2xsim", a path, ...
  std::string domain;  // preset or dataset kind: source, v2xsim, dair, opv2v, ...
  BevRange bev_range;  // evaluation / detection range in the learner frame
};

/// The split names (8:1:1 by sequence, docs/simulator.md). `train` is the paper's *adaptation*
/// split on the target domains ("adaptation" is accepted as its alias), and the pretraining split
/// on source.
const std::vector<std::string>& standard_splits();

/// A source of frames: the simulator, the native format on disk, or a real-dataset reader.
/// Frames are indexed 0..size()-1; `split` lists the indices of one split in order.
class Dataset {
 public:
  virtual ~Dataset() = default;

  virtual DatasetInfo info() const = 0;
  virtual std::size_t size() const = 0;
  /// The frame at `i` (throws lde::Error when out of range or unreadable).
  virtual Frame frame(std::size_t i) const = 0;
  /// Split names this dataset has, in order.
  virtual std::vector<std::string> split_names() const = 0;
  /// Frame indices of a split (throws UsageError for an unknown name; "adaptation" = "train";
  /// "all" = every frame).
  std::vector<std::size_t> split(const std::string& name) const;

 protected:
  /// Implementations return the indices of a known split name, or throw UsageError.
  virtual std::vector<std::size_t> split_indices(const std::string& name) const = 0;
};

/// A Dataset whose splits are lists of frame indices fixed when it is opened, as in the readers of
/// datasets on disk: it keeps the info and the splits, in order, and answers info(), split_names()
/// and the split look-up. A reader sets them in its constructor and keeps only its frames.
class IndexedDataset : public Dataset {
 public:
  DatasetInfo info() const override { return info_; }
  std::vector<std::string> split_names() const override { return split_order_; }

 protected:
  /// `source` heads the errors about this dataset (its root folder).
  explicit IndexedDataset(std::string source) : source_(std::move(source)) {}

  const std::string& source() const { return source_; }
  void set_info(DatasetInfo info) { info_ = std::move(info); }
  /// Split `name` holds `indices`; a new name comes after those added before, a name added again
  /// gets the new indices and keeps its place.
  void add_split(const std::string& name, std::vector<std::size_t> indices);

  std::vector<std::size_t> split_indices(const std::string& name) const override;
  /// The UsageError's message for a split this dataset does not have; by default
  /// "SOURCE: no split 'NAME' (train, val, test)", listing its splits.
  virtual std::string unknown_split_message(const std::string& name) const;
  /// The split names joined by ", ".
  std::string split_list() const;

 private:
  std::string source_;
  DatasetInfo info_;
  std::map<std::string, std::vector<std::size_t>> splits_;
  std::vector<std::string> split_order_;
};

/// The frame indices of `split` (as Dataset::split: "all", "adaptation" = "train"), only the first
/// `limit` of them when `limit` > 0 (`--limit N`). May be empty: whether that is an error is the
/// caller's to say. Throws UsageError for an unknown split name.
[[nodiscard]] std::vector<std::size_t> split_indices(const Dataset& dataset,
                                                     const std::string& split, std::size_t limit);

/// Assigns sequences to train/val/test 8:1:1 deterministically, by the sequence order given
/// (every 10 consecutive sequences: 8 train, 1 val, 1 test; fewer than 3 sequences: all train,
/// with at least one in test when there are 2).
std::vector<std::string> split_of_sequences(std::size_t n_sequences);

}  // namespace lde::core
