#include "outputs.hpp"

#include <fmt/format.h>

#include "lde/io/atomic_file.hpp"
#include "lde/io/detections.hpp"
#include "lde/viz/bev.hpp"
#include "tables.hpp"

namespace lde::experiment {

namespace fs = std::filesystem;
using json = nlohmann::ordered_json;

namespace {

json results_json(const Workspace& ws, const Matrix& matrix, const Results& res, bool all_done,
                  const std::vector<Table>& tables, const json& intervals) {
  const ExperimentConfig& c = ws.config;
  json j;
  j["format"] = "lde-experiment";
  j["version"] = 1;
  j["name"] = c.name;
  j["complete"] = all_done;
  j["config"] = to_json(c);
  j["protocol"] = {{"ap",
                    "BEV rotated IoU, VOC all-point, global sort, learner's own ground truth "
                    "(docs/evaluation.md)"},
                   {"split", "test"},
                   {"test_limit", c.adapt.test_limit}};
  j["runs"] = json::array();
  for (std::size_t r = 0; r < matrix.runs.size(); ++r) {
    const Run& run = matrix.runs[r];
    const RunResult& v = res.at(static_cast<int>(r));
    json e{{"key", ws.plan[run.adapt].key},
           {"domain", run.domain},
           {"setup", run.setup},
           {"method", std::string(run.method->name())},
           {"seed", run.seed},
           {"variant", to_json(run.variant)}};
    e["test"] = v.done ? json{{"ap30", v.ap30}, {"ap50", v.ap50}, {"ap70", v.ap70}} : json(nullptr);
    e["val_curve"] = v.curve;
    e["labels"] = v.labels;
    j["runs"].push_back(e);
  }
  j["intervals"] = intervals;
  j["tables"] = json::array();
  for (const auto& t : tables) j["tables"].push_back(to_json(t));
  return j;
}

/// Val AP per epoch of the focus domain and setup, one series per method (its first seed).
std::string curves_plot(const ExperimentConfig& c, const Matrix& matrix, const Results& res,
                        const char* metric) {
  const std::string fd = c.tables.focus_domain, fs_ = c.tables.focus_setup;
  const bool ap50 = metric == std::string("ap50");
  std::vector<Series> series;
  for (const adapt::AdaptMethod* m : c.methods) {
    const auto* runs = matrix.cell(fd, fs_, m->name());
    if (!runs || runs->empty()) continue;
    Series s{std::string(m->name()), {}};
    for (const auto& e : res.at(runs->front()).curve)
      s.points.push_back({e["epoch"].get<double>(), 100 * e[metric].get<double>()});
    if (!s.points.empty()) series.push_back(std::move(s));
  }
  return svg_line_plot(fmt::format("{} · {}: val {} per epoch (seed {})", fd, fs_,
                                   ap50 ? "AP@0.5" : "AP@0.3", c.seeds.front()),
                       "epoch", ap50 ? "AP@0.5 (%)" : "AP@0.3 (%)", series);
}

/// Fig. 4: pretrained, lde and the best competitor on the first test frame of the focus domain.
std::vector<Figure> frame_figures(Workspace& ws, const Matrix& matrix, const Results& res) {
  const ExperimentConfig& c = ws.config;
  const std::string fd = c.tables.focus_domain, fs_ = c.tables.focus_setup;
  auto first_done = [&](std::string_view m) -> int {
    const auto* runs = matrix.cell(fd, fs_, m);
    if (!runs) return -1;
    for (int r : *runs)
      if (res.at(r).done) return r;
    return -1;
  };
  std::vector<std::pair<std::string_view, int>> shown;
  for (const char* m : {"pretrained", "lde"})
    if (const int r = first_done(m); r >= 0) shown.push_back({m, r});
  int best = -1;
  std::string_view best_m;
  for (const adapt::AdaptMethod* m : c.methods) {
    if (m->traits().role != adapt::MethodTraits::Role::competitor) continue;
    const int r = first_done(m->name());
    if (r >= 0 && (best < 0 || res.at(r).ap50 > res.at(best).ap50)) best = r, best_m = m->name();
  }
  if (best >= 0) shown.push_back({best_m, best});
  std::vector<Figure> figures;
  const core::Dataset& ds = ws.dataset(matrix.data_of_domain.at(fd));
  const auto idx = ds.split("test");
  if (idx.empty() || shown.empty()) return figures;
  const core::Frame frame = ds.frame(idx.front());
  fs::create_directories(ws.options.out / "figures");
  for (const auto& [m, r] : shown) {
    const pipeline::Stage& ev = ws.plan[matrix.runs[r].eval];
    const io::DetectionSet det =
        io::read_detections(ws.store.dir("eval", ev.key) / "detections.json");
    viz::BevScene scene;
    scene.frame = &frame;
    scene.range = ds.info().bev_range;
    if (const auto* f = det.find(frame.sequence, frame.index)) {
      for (const auto& b : f->boxes)
        if (b.score.value_or(1) >= 0.3) scene.predictions.push_back({b.box, b.score});
    }
    viz::BevRenderOptions ro;
    ro.pixels_per_m = 4;
    ro.title = fmt::format("{} on {} ({}, {} frame {})", m, fd, fs_, frame.sequence, frame.index);
    const fs::path png = ws.options.out / "figures" / fmt::format("{}_{}.png", fd, m);
    viz::render_bev_png(scene, png, ro);
    figures.push_back(
        {fmt::format("{}: predictions (score ≥ 0.3) red, ground truth green; test AP@0.5 {:.1f}", m,
                     100 * res.at(r).ap50),
         png});
  }
  return figures;
}

}  // namespace

void write_outputs(Workspace& ws, const Matrix& matrix, bool complete, RunSummary& summary) {
  const ExperimentConfig& c = ws.config;
  const Results res = collect_results(ws, matrix);
  json intervals = json::array();
  const std::vector<Table> tabs = make_tables(c, matrix, ws.plan, res, intervals);
  bool all_done = complete;
  for (const auto& [r, v] : res.runs) all_done = all_done && v.done;

  summary.results = ws.options.out / "results.json";
  io::write_file_atomic(summary.results,
                        results_json(ws, matrix, res, all_done, tabs, intervals).dump(2) + "\n");

  std::string md = fmt::format("# Experiment {}\n\n{}\n\n", c.name,
                               all_done ? "All stages finished."
                                        : "Not finished: cells marked … are still to run "
                                          "(rerun the same command to continue).");
  for (const auto& t : tabs) md += to_markdown(t);
  summary.tables = ws.options.out / "tables.md";
  io::write_file_atomic(summary.tables, md);

  ReportContent rc;
  rc.title = "LDE experiment " + c.name;
  rc.intro_html = fmt::format(
      "<p>Config <code>{}</code>, profile <code>{}</code>, seeds {}, {} domains, setups {}. {}</p>"
      "<p>Simulated data (the built-in simulator); the paper's numbers come from real datasets, so "
      "compare "
      "trends, not values.</p>",
      html_escape(c.file.string()), html_escape(c.profile), c.seeds.size(), c.domains.size(),
      html_escape(fmt::format("{}", fmt::join(c.setups, ", "))),
      all_done ? "All stages finished." : "<b>Not finished</b>: cells marked … are still to run.");
  rc.tables = tabs;
  for (const char* metric : {"ap50", "ap30"})
    rc.plots.push_back(curves_plot(c, matrix, res, metric));
  rc.figures = frame_figures(ws, matrix, res);
  summary.report = ws.options.out / "report.html";
  write_report(rc, summary.report);
  summary.complete = all_done;
}

}  // namespace lde::experiment
