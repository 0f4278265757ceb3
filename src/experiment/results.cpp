#include "results.hpp"

#include "lde/data/evaluation.hpp"
#include "lde/eval/ap.hpp"
#include "lde/eval/ground_truth.hpp"
#include "lde/io/detections.hpp"

namespace lde::experiment {

namespace fs = std::filesystem;
using json = nlohmann::ordered_json;

namespace {

/// Quality, bytes and size of a complete label set.
json label_summary(const fs::path& file) {
  const json lab = pipeline::read_json(file);
  const json& prov = lab.at("provenance");
  json out{{"quality", prov.value("quality", json())}};
  if (prov.contains("packet_bytes_per_frame"))
    out["packet_bytes_per_frame"] = prov["packet_bytes_per_frame"];
  if (prov.contains("filter_counts")) out["filter_counts"] = prov["filter_counts"];
  std::size_t n = 0;
  for (const auto& f : lab.at("frames")) n += f.at("boxes").size();
  out["labels_per_frame"] =
      lab.at("frames").empty() ? 0.0 : static_cast<double>(n) / lab.at("frames").size();
  return out;
}

/// Val AP per epoch from an adaptation's record.
void read_curve(const fs::path& record, RunResult& res) {
  if (!fs::exists(record)) return;
  for (const auto& e : pipeline::read_json(record).value("history", json::array())) {
    if (e.contains("val") && !e["val"].is_null()) {
      res.curve.push_back({{"epoch", e["epoch"]},
                           {"ap30", e["val"].value("ap30", 0.0)},
                           {"ap50", e["val"].value("ap50", 0.0)}});
      res.val50 = e["val"].value("ap50", 0.0);
    }
  }
}

/// Test AP and matched frames of a complete evaluation; the sequence of each test frame.
void read_test(const core::Dataset& ds, const fs::path& detections, std::size_t test_limit,
               RunResult& res, std::vector<std::string>& clusters) {
  eval::GroundTruthOptions gt;
  gt.range = ds.info().bev_range;
  data::LearnerEvalFrames lf = data::learner_eval_frames(
      io::read_detections(detections), ds, core::split_indices(ds, "test", test_limit), gt);
  clusters = std::move(lf.sequences);
  const std::vector<eval::EvalFrame>& frames = lf.frames;
  eval::EvalOptions eo;
  eo.bands.clear();
  const eval::EvalResult er = eval::evaluate(frames, eo);
  res.ap30 = er.overall.find(0.3)->ap.value_or(0);
  res.ap50 = er.overall.find(0.5)->ap.value_or(0);
  res.ap70 = er.overall.find(0.7)->ap.value_or(0);
  for (const auto& f : frames) res.matched.push_back(eval::match_frame(f, {0.3, 0.5}));
  res.done = true;
}

}  // namespace

Results collect_results(Workspace& ws, const Matrix& matrix) {
  Results out;
  std::map<int, json> summaries;  // labels stage → its summary
  for (std::size_t i = 0; i < matrix.runs.size(); ++i) {
    const Run& r = matrix.runs[i];
    RunResult res;
    const pipeline::Stage& ad = ws.plan[r.adapt];
    const pipeline::Stage& ev = ws.plan[r.eval];
    if (r.labels >= 0 && ws.store.complete("labels", ws.plan[r.labels].key)) {
      // A label set serves every seed and variant that shares it: read each file once.
      auto [it, fresh] = summaries.try_emplace(r.labels);
      if (fresh)
        it->second = label_summary(ws.store.dir("labels", ws.plan[r.labels].key) / "labels.json");
      res.labels = it->second;
    }
    if (ws.store.complete("adapt", ad.key))
      read_curve(ws.store.dir("adapt", ad.key) / "model.json", res);
    if (ws.store.complete("eval", ev.key)) {
      read_test(ws.dataset(matrix.data_of_domain.at(r.domain)),
                ws.store.dir("eval", ev.key) / "detections.json", ws.config.adapt.test_limit, res,
                out.clusters[r.domain]);
    }
    out.runs[static_cast<int>(i)] = std::move(res);
  }
  return out;
}

}  // namespace lde::experiment
