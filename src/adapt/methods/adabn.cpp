// adabn (Li et al. 2016): the source detector with its BatchNorm statistics recomputed on the
// target adaptation split — the exact average in train mode without gradients — then evaluated.
#include "common.hpp"
#include "lde/core/progress.hpp"
#include "lde/nn/batchnorm.hpp"
#include "lde/nn/pillars.hpp"
#include "registry.hpp"

namespace lde::adapt::methods {
namespace {

class AdaBn final : public AdaptMethod {
 public:
  AdaBn()
      : AdaptMethod("adabn", "BatchNorm statistics recomputed on the target (no training)",
                    {.fine_tunes = false}) {}
  void prepare(nn::PointPillars& model, const RunContext& run) const override {
    const AdaptInputs& in = run.inputs;
    const AdaptOptions& o = run.options;
    const auto frames = detail::cache_frames(*in.target, run.adaptation,
                                             in.target_name + " adaptation", o.show_progress);
    const auto& config = model->config();
    const nn::BevGrid grid = nn::pillar_grid(in.target->info().bev_range, config);
    const int batch_size = o.batch_size.value_or(config.train.batch_size);
    model->to(o.device);
    Progress progress("adabn", frames.size(),
                      ProgressOptions{o.show_progress ? ProgressOptions::Mode::automatic
                                                      : ProgressOptions::Mode::silent});
    const int layers = nn::recompute_batchnorm(*model, [&] {
      for (std::size_t b = 0; b < frames.size(); b += static_cast<std::size_t>(batch_size)) {
        std::vector<nn::Pillars> pillars;
        for (std::size_t i = b; i < std::min(frames.size(), b + batch_size); ++i) {
          pillars.push_back(nn::pillarize(frames[i].cloud, grid, config.pillar));
        }
        (void)model->forward(nn::collate(pillars).to(o.device));
        progress.advance(pillars.size());
      }
    });
    progress.finish();
    log().info("adabn: the statistics of {} BatchNorm layers averaged over {} frames", layers,
               frames.size());
    model->eval();
  }
};

}  // namespace

std::unique_ptr<AdaptMethod> make_adabn() { return std::make_unique<AdaBn>(); }

}  // namespace lde::adapt::methods
