#pragma once
// Training the collaborative-perception model (docs/detector.md) on multi-agent frames with the
// ground truth in the learner's frame. By default the ground truth is what ANY agent sees
// (lde::eval::learner_ground_truth with VisibleTo::any): the CP model is meant to find objects the
// learner alone cannot.
//
// Partial sharing (Where2comm, Hu et al. 2022): at every step every CAV keeps only a random
// fraction f ~ U(keep_min, keep_max) of the learner's grid cells — its f·H·W most confident cells
// (Where2comm's training-time top-K on its confidence map), or, with probability
// `random_cells_prob`, f·H·W cells drawn uniformly — so the fused model works with whatever the
// feature-sharing planner sends. The learner always keeps everything.
//
// The loop mirrors lde::nn::train_detector (Adam, seeded epoch plans, a loader thread preparing the
// next batch, NaN/Inf guard, atomic checkpoints with the training state, resume, clean stop) and
// reuses its option and result structs.

#include <random>
#include <string>
#include <vector>

#include <torch/torch.h>

#include "lde/core/dataset.hpp"
#include "lde/eval/ground_truth.hpp"
#include "lde/nn/cp_model.hpp"
#include "lde/nn/train.hpp"

namespace lde::nn {

struct CpTrainOptions {
  FusionOptions fusion;               // for a fresh fusion (ignored when resuming / --init CP)
  double keep_min = 0.0;              // keep fraction per CAV per step ~ U(keep_min, keep_max)
  double keep_max = 1.0;              //   (Where2comm training: K = U(0,1)·H·W)
  double random_cells_prob = 0.5;     // per CAV per step: random cells instead of its top-K (ours:
                                      //   covers both the greedy/where2comm and random planners)
  eval::GroundTruthOptions ground_truth;  // range set from the dataset; visible_to = any below
  std::size_t limit = 0;              // first N frames of the split (0 = all)

  CpTrainOptions() { ground_truth.visible_to = eval::GroundTruthOptions::VisibleTo::any; }
};

/// Throws ConfigError (source "train-cp") for keep fractions outside [0, 1] or min > max, or a
/// probability outside [0, 1].
void validate(const CpTrainOptions& options);

/// One multi-agent training example, learner frame.
struct CpSample {
  std::vector<core::PointCloud> clouds;                 // agent i's cloud in its own frame
  std::vector<Eigen::Isometry3d> T_learner_from_agent;  // [0] identity
  std::vector<int> agent_ids;
  std::vector<core::Box3D> boxes;                       // ground truth, learner frame
  std::string key;                                      // "<sequence>/<index>"
};

CpSample cp_sample(const core::Frame& frame, const eval::GroundTruthOptions& gt);

/// Global flip (y → −y), rotation about z and scaling of the whole scene in the learner's frame,
/// applied consistently to every agent: with A = s·R·F in the learner frame, the learner's cloud
/// and the boxes map by A, every other agent's cloud by s·F in its own frame, and its pose becomes
/// (R·F·R_a·F, s·R·F·t_a). Then what any agent sees of a world point lands where the learner sees
/// it, exactly as before augmentation.
void augment_cooperative(CpSample& sample, const AugmentOptions& options, std::mt19937_64& rng);

/// Where2comm-style training keep masks for one frame's maps: N×H'×W' bool, row 0 all true; for
/// each CAV a fraction f ~ U(keep_min, keep_max) of the cells: its top-f utility cells among the
/// covered ones, or (probability random_cells_prob) uniformly random cells.
torch::Tensor training_keep_mask(const AgentMaps& maps, const CpTrainOptions& options,
                                 std::mt19937_64& rng);

/// The CP model to start from: `init` a CP checkpoint (kind lde-cp) or a single-agent checkpoint
/// (lde-pointpillars: its encoder and decoder, a fresh fusion); empty = a fresh model of `config`.
/// Fresh weights are drawn from config.train.seed (reseeds LibTorch's default generator).
/// Throws DataError when the checkpoint's architecture differs from `config`.
CooperativeModel initial_cp_model(const std::string& init, const DetectorConfig& config,
                                  const FusionOptions& fusion);

/// Trains `model` on the multi-agent frames of `split`. run.out is the CP checkpoint; run.range is
/// ignored (the dataset's BEV range is used). Throws like train_detector.
TrainResult train_cp(const core::Dataset& dataset, const std::string& split,
                     const DetectorConfig& config, const CpTrainOptions& options,
                     const TrainRunOptions& run, CooperativeModel model = nullptr);

}  // namespace lde::nn
