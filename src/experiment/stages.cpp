#include "stages.hpp"

#include "lde/adapt/adapt.hpp"
#include "lde/adapt/labels.hpp"
#include "lde/eval/ground_truth.hpp"
#include "lde/io/detections.hpp"
#include "lde/io/native.hpp"
#include "lde/nn/checkpoint.hpp"
#include "lde/nn/cp_train.hpp"
#include "lde/nn/detector.hpp"
#include "lde/nn/train.hpp"

namespace lde::experiment::stages {

namespace fs = std::filesystem;

Files simulate(Workspace& ws, const sim::SimOptions& options, const fs::path& dir) {
  sim::SimOptions opt = options;
  opt.threads = ws.options.threads;
  const sim::SimDataset ds(opt);
  io::NativeWriteOptions w;
  w.overwrite = true;
  for (const auto& [k, v] : ds.attributes()) w.attributes[k] = v;
  w.progress.mode =
      ws.options.show_progress ? ProgressOptions::Mode::automatic : ProgressOptions::Mode::silent;
  io::write_native_dataset(ds, dir / "data", w);
  return {"data/dataset.yaml"};
}

Files train_source(Workspace& ws, int data, std::int64_t steps, const fs::path& work,
                   const fs::path& dir) {
  std::error_code ec;
  if (fs::exists(work)) {
    const auto ck = nn::load_checkpoint(work);
    if (!ck.state || ck.state->step > steps) fs::remove(work, ec);  // past this setup: start over
  }
  fs::create_directories(work.parent_path());
  nn::DetectorConfig config = ws.profile;
  config.pillar.threads = ws.options.threads;
  const core::Dataset& ds = ws.dataset(data);
  eval::GroundTruthOptions gt;
  gt.range = ds.info().bev_range;
  const nn::DatasetSamples samples(ds, "train", 0, gt);
  nn::TrainRunOptions run;
  run.epochs = ws.config.source.epochs;
  run.out = work;
  run.resume = fs::exists(work);
  run.device = ws.options.device;
  run.range = gt.range;
  run.max_steps = steps;
  run.max_seconds = ws.remaining_s();
  run.show_progress = ws.options.show_progress;
  run.stop = ws.options.stop;
  const nn::TrainResult r = nn::train_detector(samples, config, run);
  ws.stopped_if(r.stop);
  fs::copy_file(work, dir / "model.pt", fs::copy_options::overwrite_existing);
  return {"model.pt"};
}

Files train_cp(Workspace& ws, const CpStage& st, int init_stage, int data, const fs::path& dir) {
  const fs::path out = dir / "cp.pt";
  nn::DetectorConfig config = ws.profile;
  config.train.lr = st.lr;
  config.pillar.threads = ws.options.threads;
  nn::CpTrainOptions cpo;
  nn::CooperativeModel model{nullptr};
  const bool resume = fs::exists(out);
  if (!resume) {
    const fs::path init =
        ws.artefact(init_stage, ws.plan[init_stage].kind == "cp" ? "cp.pt" : "model.pt");
    model = nn::initial_cp_model(init.string(), config, cpo.fusion);
  }
  nn::TrainRunOptions run;
  run.epochs = ws.config.cp.epochs;
  run.out = out;
  run.resume = resume;
  run.device = ws.options.device;
  run.max_steps = st.steps;
  run.max_seconds = ws.remaining_s();
  run.show_progress = ws.options.show_progress;
  run.stop = ws.options.stop;
  const nn::TrainResult r = nn::train_cp(ws.dataset(data), "train", config, cpo, run, model);
  ws.stopped_if(r.stop);
  return {"cp.pt"};
}

Files make_labels(Workspace& ws, const Run& run, int data, int model, int cp, const fs::path& dir) {
  const core::Dataset& ds = ws.dataset(data);
  adapt::LabelInputs in;
  in.dataset = &ds;
  in.data_name = "data:" + ws.plan[data].key;
  in.split = "train";
  in.limit = ws.config.adapt.limit;
  if (model >= 0) in.model = ws.artefact(model, "model.pt");
  if (cp >= 0) in.cp_model = ws.artefact(cp, "cp.pt");
  in.device = ws.options.device;
  in.show_progress = ws.options.show_progress;
  const adapt::LabelCache cache(ws.store.root() / "detections-cache");
  std::optional<adapt::LabelSet> labels =
      adapt::resolve_labels(*run.method, in, label_options(ws.config, run), {.cache = &cache});
  labels->provenance["quality"] = adapt::label_quality_json(
      *labels, ds, core::split_indices(ds, "train", ws.config.adapt.limit));
  adapt::write_label_set(*labels, dir / "labels.json");
  return {"labels.json"};
}

Files adapt(Workspace& ws, const Run& run, int model, int data, int labels, int source_data,
            const fs::path& dir) {
  const ExperimentConfig& c = ws.config;
  const core::Dataset& ds = ws.dataset(data);
  std::optional<adapt::LabelSet> set;
  if (labels >= 0) set = adapt::read_label_set(ws.artefact(labels, "labels.json"));
  adapt::AdaptInputs in;
  in.target = &ds;
  in.target_name = run.domain;
  in.model = ws.artefact(model, "model.pt");
  in.out = dir / "model.pt";
  in.labels = set ? &*set : nullptr;
  if (source_data >= 0) {
    in.source = &ws.dataset(source_data);
    in.source_name = "source";
  }
  const bool fine_tunes = run.method->traits().fine_tunes;
  adapt::AdaptOptions ao = adapt_options(c, run);
  ao.resume = fine_tunes && fs::exists(in.out);
  ao.device = ws.options.device;
  ao.show_progress = ws.options.show_progress;
  ao.stop = ws.options.stop;
  ao.max_seconds = ws.remaining_s();
  const adapt::AdaptResult res = adapt::adapt_detector(*run.method, in, ao);
  if (res.interrupted) {
    throw pipeline::Stopped{ws.options.stop && ws.options.stop->load() ? "interrupted"
                                                                       : "time box"};
  }
  return {"model.pt", "model.json"};
}

Files evaluate(Workspace& ws, int adapt_stage, int data, const fs::path& dir) {
  const core::Dataset& ds = ws.dataset(data);
  const auto idx = core::split_indices(ds, "test", ws.config.adapt.test_limit);
  nn::Detector det = nn::Detector::load(ws.artefact(adapt_stage, "model.pt"), ws.options.device);
  io::write_detections(nn::detect_frames(det, ds, idx, ws.options.show_progress),
                       dir / "detections.json");
  return {"detections.json"};
}

}  // namespace lde::experiment::stages
