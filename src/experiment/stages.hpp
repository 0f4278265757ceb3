#pragma once
// Private to the runner: the body of each stage kind — what a stage computes into its store
// directory `dir`, returning the files it wrote (recorded with their checksums in done.json).
// Each throws pipeline::Stopped when it stopped resumably (time box, Ctrl-C).

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "lde/sim/sim_dataset.hpp"
#include "matrix.hpp"

namespace lde::experiment::stages {

using Files = std::vector<std::string>;

/// data: a simulated domain written as a native dataset (DIR/data).
Files simulate(Workspace& ws, const sim::SimOptions& options, const std::filesystem::path& dir);
/// source: the learner's detector trained on the source domain up to `steps` in the training run
/// at `work` (shared by the setups of one run: a later setup continues it), copied to model.pt.
Files train_source(Workspace& ws, int data, std::int64_t steps, const std::filesystem::path& work,
                   const std::filesystem::path& dir);
/// cp: one learning-rate stage of the CP teacher from the model of `init_stage` (cp.pt).
Files train_cp(Workspace& ws, const CpStage& stage, int init_stage, int data,
               const std::filesystem::path& dir);
/// labels: the run's label set on the adaptation split with its quality (labels.json).
Files make_labels(Workspace& ws, const Run& run, int data, int model, int cp,
                  const std::filesystem::path& dir);
/// adapt: the run's adaptation (model.pt, model.json).
Files adapt(Workspace& ws, const Run& run, int model, int data, int labels, int source_data,
            const std::filesystem::path& dir);
/// eval: the adapted model's detections on the test split (detections.json).
Files evaluate(Workspace& ws, int adapt_stage, int data, const std::filesystem::path& dir);

}  // namespace lde::experiment::stages
