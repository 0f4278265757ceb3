#include "lde/adapt/options.hpp"

#include "lde/data/options.hpp"
#include "lde/labels/options.hpp"

namespace lde::adapt {

void describe(opt::Fields<LabelOptions>& f) {
  using O = LabelOptions;
  f("sharing", &O::sharing,
    "CP methods' feature sharing (docs/sharing.md); empty: the method's (lde greedy, lde-full all, "
    "cp4adaptation where2comm); random is Table III's ablation")
      .one_of({"", "greedy", "random", "where2comm", "full", "all"});
  f("budget_ms", &O::budget_ms, "latency budget T in ms, paper §V-A; inf: no budget")
      .ge(0)
      .allow_inf();
  f("cell", &O::cell, "sharing cell a_h = a_w in BEV grids, paper §IV-B").ge(1);
  f("share_seed", &O::share_seed, "seed of the random policy");
  f("fading_seed", &O::fading_seed, "seed of the Rayleigh fading |h|^2 (eq. 3)");
  f("tau", &O::score_threshold, "τ: CP boxes scored below it are no labels, paper §V-A")
      .ge(0)
      .le(1);
  f("fov_filter", &O::fov_filter,
    "FoV-filter the CP labels; unset: the method's (on for lde, lde-full)");
  f("filter", &O::filter, "the FoV filter, paper §IV-C (docs/fov_filter.md)");
  f("st_positive", &O::st_positive, "st: own predictions scored at least this are labels (ST3D)")
      .ge(0)
      .le(1);
  f("st_ignore", &O::st_ignore,
    "st: scores in [st_ignore, st_positive) are ignored by the assigner")
      .ge(0)
      .le(1);
  f("gt_min_points", &O::gt_min_points,
    "upper-bound: ground truth with at least this many learner points")
      .ge(0);
  f("cpd", &O::cpd, "cpd: commonsense prototypes (docs/methods.md#cpd--commonsense-prototypes)");
  f("dota", &O::dota,
    "dota: labels from multi-agent scans (docs/methods.md#dota--labels-from-multi-agent-scans)");
  f.check(
      "st_ignore", [](const O& o) { return o.st_ignore <= o.st_positive; },
      "must be <= st_positive");
  f.check(
      "filter.min_score",
      [](const O& o) { return o.filter.min_score == data::LabelFilterOptions{}.min_score; },
      "is the label threshold tau: set tau");
}

void describe(opt::Fields<CurriculumStage>& f) {
  f("epochs", &CurriculumStage::epochs, "epochs of this stage").ge(1);
  f("tau", &CurriculumStage::tau, "τ_c: labels scored at least this are targets in these epochs")
      .ge(0)
      .le(1);
}

void describe(opt::Fields<AdaptOptions>& f) {
  using O = AdaptOptions;
  f("epochs", &O::epochs, "epochs of every method, paper §V-A").ge(1);
  f("lr", &O::lr, "Adam learning rate, paper §V-A").gt(0);
  f("curriculum", &O::curriculum,
    "lde, lde-full: the curriculum (off: Table III's CCL ✗, every label ≥ τ)");
  f("schedule", &O::schedule, "the curriculum: {epochs, tau} stages, paper §V-A").min_size(1);
  f("ignore_below_tau", &O::ignore_below_tau,
    "labels below τ_c are ignored by the target assigner (false: they become background)");
  f("st_regenerate_every", &O::st_regenerate_every, "st: labels regenerated every N epochs (ST3D)")
      .ge(1);
  f("augment", &O::augment, "the profile's flip/rotation/scaling during fine-tuning");
  f("val_split", &O::val_split, "split of the per-epoch AP (curves, never model selection)");
  f("val_limit", &O::val_limit, "first N val frames (0: all)");
  f("eval_each_epoch", &O::eval_each_epoch, "AP on the val split after every epoch");
  f("limit", &O::limit, "first N adaptation frames (0: all)");
  f("seed", &O::seed, "replaces the profile's train.seed");
  f("batch_size", &O::batch_size, "frames per step (default: the profile's)").ge(1);
  f("source_split", &O::source_split, "sn: the source split it normalises");
  f("source_limit", &O::source_limit, "sn: first N source frames (0: all)");
  f("target_mean_lwh_m", &O::target_mean_lwh_m,
    "sn: the target's mean vehicle L, W, H in m (default: the simulator preset's statistics)")
      .gt(0);
}

}  // namespace lde::adapt
