#pragma once
// How `lde eval --model MODEL` runs a detector without cmd_eval depending on LibTorch: a torch
// command file (apps/lde/nn/*.cpp, built only with LDE_WITH_TORCH) installs the predictor at
// static-initialisation time:
//
//   namespace { const bool kInstalled = [] {
//     lde::cli::model_predictor() = [](const lde::cli::PredictArgs& a) { ...; return set; };
//     return true; }(); }
//
// When nothing is installed, `--model` is a UsageError ("built without LibTorch").

#include <cstddef>
#include <functional>
#include <string>
#include <vector>

#include "lde/core/dataset.hpp"
#include "lde/io/detections.hpp"

namespace lde::cli {

struct PredictArgs {
  std::string model;                       // the --model value (checkpoint or model directory)
  const core::Dataset* dataset = nullptr;  // opened from --data (never null when called)
  std::string data_spec;                   // the --data value, for messages and provenance
  std::string split;                       // the --split value
  std::vector<std::size_t> frames;         // dataset indices of that split, in order
};

/// Detections for every frame of args.frames, boxes in the learner's sensor frame, with scores.
using Predictor = std::function<io::DetectionSet(const PredictArgs&)>;

/// The installed predictor (empty when the build has no LibTorch).
Predictor& model_predictor();

}  // namespace lde::cli
