#include "tables.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <numeric>
#include <set>

namespace lde::experiment {

using json = nlohmann::ordered_json;

namespace {

std::string pct(double v) { return fmt::format("{:.1f}", 100 * v); }

/// Mean ± std over the finished runs of a cell, in percent; "…" when none has finished.
struct CellValue {
  std::vector<double> v;
  std::size_t expected = 0;
  std::optional<double> mean() const {
    if (v.empty()) return std::nullopt;
    return std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(v.size());
  }
  std::string text(std::optional<double> below_of = std::nullopt) const {
    const auto m = mean();
    if (!m) return "…";
    std::string s = pct(*m);
    if (v.size() > 1) {
      double ss = 0;
      for (double x : v) ss += (x - *m) * (x - *m);
      s += " ± " + pct(std::sqrt(ss / static_cast<double>(v.size() - 1)));
    }
    if (below_of && *m < *below_of - 1e-12) s += " ↓";
    if (v.size() < expected) s += fmt::format(" ({}/{})", v.size(), expected);
    return s;
  }
};

using Field = double RunResult::*;
constexpr Field kAp[] = {&RunResult::ap30, &RunResult::ap50};

CellValue cell(const std::vector<int>& runs, const Results& res, Field field) {
  CellValue c;
  c.expected = runs.size();
  for (int r : runs)
    if (res.at(r).done) c.v.push_back(res.at(r).*field);
  return c;
}

// Bold the best, underline the second of `rows` (indices) in column `col` by value.
void mark_best(Table& t, const std::vector<std::pair<std::size_t, std::optional<double>>>& values,
               std::size_t col) {
  std::vector<std::pair<double, std::size_t>> v;
  for (const auto& [row, x] : values)
    if (x) v.push_back({*x, row});
  std::sort(v.begin(), v.end(), [](const auto& a, const auto& b) { return a.first > b.first; });
  // Only distinct values are marked: a tie for first marks nothing.
  const auto value = [&](std::size_t k) { return k < v.size() ? v[k].first : -1.0; };
  if (v.size() >= 2 && value(0) > value(1) + 1e-12) {
    t.rows[v[0].second][col] = "**" + t.rows[v[0].second][col] + "**";
    if (value(1) > value(2) + 1e-12)
      t.rows[v[1].second][col] = "_" + t.rows[v[1].second][col] + "_";
  }
}

using Role = adapt::MethodTraits::Role;
Role role(const adapt::AdaptMethod* m) { return m->traits().role; }

/// What every table builder reads.
class TableBuilder {
 public:
  TableBuilder(const ExperimentConfig& c, const Matrix& m, const pipeline::Plan& plan,
               const Results& r)
      : c_(c),
        m_(m),
        plan_(plan),
        res_(r),
        fd_(c.tables.focus_domain),
        fs_(c.tables.focus_setup),
        seeds_(c.seeds.size() > 1 ? fmt::format("mean ± std over {} seeds", c.seeds.size())
                                  : "one seed") {}

  Table table_one() const;
  std::optional<Table> table_one_b(json& intervals) const;
  std::optional<Table> table_two() const;
  std::optional<Table> table_three() const;
  std::optional<Table> table_four() const;
  std::optional<Table> table_five() const;
  std::optional<Table> table_lr() const;
  std::optional<Table> table_communication() const;

 private:
  /// The lower reference's (pretrained's) mean of a Table I cell.
  std::optional<double> pretrained_of(const std::string& d, const std::string& s, Field f) const {
    const auto* runs = m_.cell(d, s, "pretrained");
    return runs ? cell(*runs, res_, f).mean() : std::nullopt;
  }
  void ap_cells(const std::vector<int>& runs, std::vector<std::string>& row, const std::string& d,
                const std::string& s) const {
    for (Field f : kAp) row.push_back(cell(runs, res_, f).text(pretrained_of(d, s, f)));
  }
  std::vector<std::string> pretrained_row(std::vector<std::string> row, const std::string& d,
                                          const std::string& s) const {
    const auto* runs = m_.cell(d, s, "pretrained");
    for (Field f : kAp) row.push_back(runs ? cell(*runs, res_, f).text() : "");
    return row;
  }
  /// A "Method" column, then two columns per domain · setup.
  void domain_setup_columns(Table& t, const char* a, const char* b) const {
    t.columns = {"Method"};
    for (const auto& [d, data] : c_.domains) {
      for (const auto& s : c_.setups) {
        t.groups.push_back({d + " · " + s, 2});
        t.columns.push_back(a);
        t.columns.push_back(b);
      }
    }
  }

  const ExperimentConfig& c_;
  const Matrix& m_;
  const pipeline::Plan& plan_;
  const Results& res_;
  const std::string fd_, fs_, seeds_;
};

Table TableBuilder::table_one() const {
  Table t;
  t.id = "I";
  t.title = "test AP after adaptation, per target domain and pretrained setup";
  domain_setup_columns(t, "AP@0.3", "AP@0.5");
  std::vector<std::vector<std::pair<std::size_t, std::optional<double>>>> ranks(t.columns.size());
  for (const adapt::AdaptMethod* m : c_.methods) {
    std::vector<std::string> row{std::string(m->name())};
    for (const auto& [d, data] : c_.domains) {
      for (const auto& s : c_.setups) {
        for (Field f : kAp) {
          const CellValue v = cell(*m_.cell(d, s, m->name()), res_, f);
          row.push_back(v.text(role(m) == Role::lower ? std::nullopt : pretrained_of(d, s, f)));
          if (role(m) != Role::lower && role(m) != Role::upper)
            ranks[row.size() - 1].push_back({t.rows.size(), v.mean()});
        }
      }
    }
    if (role(m) == Role::lower) t.rules_after.push_back(t.rows.size());
    t.rows.push_back(row);
  }
  for (std::size_t c = 1; c < ranks.size(); ++c) mark_best(t, ranks[c], c);
  t.note = fmt::format(
      "AP in % on the test split (learner's own ground truth, global sort, docs/evaluation.md), "
      "{}, "
      "after {} epochs at lr {:g}. ↓: below pretrained. Best in bold, second underlined "
      "(upper bound excluded).",
      seeds_, c_.adapt.epochs, c_.adapt.lr);
  return t;
}

// Each method's AP@0.5 difference to pretrained and to lde.
std::optional<Table> TableBuilder::table_one_b(json& intervals) const {
  if (c_.bootstrap.replicates <= 0) return std::nullopt;
  Table t;
  t.id = "I-b";
  t.title = "AP@0.5 differences with paired sequence-bootstrap 95% intervals";
  domain_setup_columns(t, "vs pretrained", "vs lde");
  auto matched = [&](const std::vector<int>& runs) {
    std::vector<std::vector<eval::MatchedFrame>> m;
    for (int r : runs)
      if (res_.at(r).done) m.push_back(res_.at(r).matched);
    return m;
  };
  eval::BootstrapOptions bo;
  bo.replicates = c_.bootstrap.replicates;
  bo.seed = c_.bootstrap.seed;
  for (const adapt::AdaptMethod* m : c_.methods) {
    if (role(m) == Role::lower) continue;
    std::vector<std::string> row{std::string(m->name())};
    for (const auto& [d, data] : c_.domains) {
      for (const auto& s : c_.setups) {
        for (const char* ref : {"pretrained", "lde"}) {
          const auto* ref_runs = m_.cell(d, s, ref);
          if (ref == m->name() || !ref_runs) {
            row.push_back("");
            continue;
          }
          const auto a = matched(*m_.cell(d, s, m->name())), b = matched(*ref_runs);
          if (a.empty() || b.empty()) {
            row.push_back("…");
            continue;
          }
          const auto ci = eval::paired_bootstrap(a, b, res_.clusters.at(d), 1, bo);
          row.push_back(fmt::format("{:+.1f} [{:+.1f}, {:+.1f}]", 100 * ci.difference, 100 * ci.low,
                                    100 * ci.high));
          intervals.push_back({{"domain", d},
                               {"setup", s},
                               {"method", std::string(m->name())},
                               {"reference", ref},
                               {"metric", "ap50"},
                               {"difference", ci.difference},
                               {"low", ci.low},
                               {"high", ci.high},
                               {"replicates", ci.replicates},
                               {"sequences", ci.clusters}});
        }
      }
    }
    t.rows.push_back(row);
  }
  t.note = fmt::format(
      "AP@0.5 points, A − B, each side averaged over its seeds; {} replicates resampling whole "
      "test "
      "sequences with replacement (frames of a sequence are correlated), both methods on the same "
      "resample. An interval that contains 0 is no evidence of a difference.",
      c_.bootstrap.replicates);
  return t;
}

// Label quality on the adaptation split.
std::optional<Table> TableBuilder::table_two() const {
  if (!c_.tables.label_quality) return std::nullopt;
  Table t;
  t.id = "II";
  t.title = "pseudo-label quality on the adaptation split";
  t.columns = {"Method"};
  for (const auto& [d, data] : c_.domains) {
    t.groups.push_back({d + " · recall", 2});
    t.groups.push_back({d + " · precision", 2});
    for (const char* c : {"IoU@0.3", "IoU@0.5", "IoU@0.3", "IoU@0.5"}) t.columns.push_back(c);
  }
  for (const adapt::AdaptMethod* m : c_.methods) {
    if (!m->traits().target_labels || role(m) == Role::upper) continue;
    std::vector<std::string> row{std::string(m->name())};
    for (const auto& [d, data] : c_.domains) {
      const json* q = nullptr;
      for (int r : *m_.cell(d, fs_, m->name()))
        if (!res_.at(r).labels.is_null() && !res_.at(r).labels["quality"].is_null())
          q = &res_.at(r).labels["quality"];
      for (const char* k : {"recall30", "recall50", "precision30", "precision50"}) {
        row.push_back(!q                                     ? "…"
                      : q->contains(k) && !(*q)[k].is_null() ? pct((*q)[k].get<double>())
                                                             : "n/a");
      }
    }
    t.rows.push_back(row);
  }
  t.note =
      "Recall and precision (%) of every label a method trains on (ignored ones excluded) against "
      "the learner's "
      "own ground truth; st and dota from the " +
      fs_ + " detector.";
  return t;
}

// Ablation of LDE's components.
std::optional<Table> TableBuilder::table_three() const {
  if (m_.ablation.empty()) return std::nullopt;
  Table t;
  t.id = "III";
  t.title = "ablation of LDE's components on " + fd_ + " · " + fs_;
  t.columns = {"Adapt FS", "FoV-Filter", "CCL", "AP@0.3", "AP@0.5"};
  t.rows.push_back(pretrained_row({"pretrained", "", ""}, fd_, fs_));
  t.rules_after = {0, 3};
  for (const char* k : {"1,1,0", "1,0,1", "0,1,1", "1,1,1"}) {
    std::vector<std::string> row;
    for (int i = 0; i < 3; ++i) row.push_back(k[2 * i] == '1' ? "✓" : "✗");
    ap_cells(m_.ablation.at(k), row, fd_, fs_);
    t.rows.push_back(row);
  }
  t.note =
      "Adapt FS ✗: random cells instead of the greedy planner under the same budget; FoV-Filter ✗: "
      "every CP "
      "box ≥ τ is a label; CCL ✗: τ_c = τ for every epoch. " +
      seeds_ + ".";
  return t;
}

// The communication budget.
std::optional<Table> TableBuilder::table_four() const {
  if (m_.budget.empty()) return std::nullopt;
  Table t;
  t.id = "IV";
  t.title = "the communication budget T";
  t.columns = {"Budget"};
  for (const auto& [d, data] : c_.domains) {
    t.groups.push_back({d + " · " + fs_, 3});
    for (const char* c : {"AP@0.3", "AP@0.5", "kB/frame"}) t.columns.push_back(c);
  }
  std::vector<std::string> pre{"pretrained"};
  for (const auto& [d, data] : c_.domains) {
    pre = pretrained_row(pre, d, fs_);
    pre.push_back("0");
  }
  t.rows.push_back(pre);
  t.rules_after = {0};
  for (double b : c_.tables.budgets_ms) {
    std::vector<std::string> row{fmt::format("T = {:g} ms", b)};
    for (const auto& [d, data] : c_.domains) {
      const auto& runs = m_.budget.at({d, b});
      ap_cells(runs, row, d, fs_);
      std::string kb = "…";
      for (int r : runs) {
        const json& l = res_.at(r).labels;
        if (!l.is_null() && l.contains("packet_bytes_per_frame"))
          kb = fmt::format("{:.0f}", l["packet_bytes_per_frame"].get<double>() / 1000);
      }
      row.push_back(kb);
    }
    t.rows.push_back(row);
  }
  t.note =
      "LDE at each budget (greedy planner); kB/frame: the feature packets the learner received per "
      "frame. "
      "T = 10 and 30 ms are beyond the paper: with this project's feature sizes the budget binds "
      "there.";
  return t;
}

// τ × ε.
std::optional<Table> TableBuilder::table_five() const {
  if (m_.tau_eps.empty()) return std::nullopt;
  Table t;
  t.id = "V";
  t.title = "label-filter parameters on " + fd_ + " · " + fs_;
  t.columns = {"Conf."};
  for (const auto& e : c_.tables.eps) {
    t.groups.push_back({fmt::format("ε_max = {:g}, ε_min = {:g}", e[0], e[1]), 2});
    t.columns.push_back("AP@0.3");
    t.columns.push_back("AP@0.5");
  }
  std::vector<std::string> pre{"pretrained"};
  for (std::size_t k = 0; k < c_.tables.eps.size(); ++k) pre = pretrained_row(pre, fd_, fs_);
  t.rows.push_back(pre);
  t.rules_after = {0};
  for (double tau : c_.tables.taus) {
    std::vector<std::string> row{fmt::format("τ = {:g}", tau)};
    for (const auto& e : c_.tables.eps) ap_cells(m_.tau_eps.at({tau, e[0], e[1]}), row, fd_, fs_);
    t.rows.push_back(row);
  }
  t.note =
      "τ: the CP score threshold of the labels (and the curriculum's last stage); ε: the box "
      "shrink of the "
      "FoV filter (eq. 7; 1, 1 = no shrink). The pretrained model does not depend on them.";
  return t;
}

// Learning-rate sensitivity: val AP@0.5 of the last epoch (the test split chooses nothing).
std::optional<Table> TableBuilder::table_lr() const {
  if (m_.lr.empty()) return std::nullopt;
  Table t;
  t.id = "L";
  t.title = "learning-rate sensitivity on " + fd_ + " · " + fs_ + " (val AP@0.5, last epoch)";
  t.columns = {"Method"};
  for (double lr : c_.tables.lrs) t.columns.push_back(fmt::format("lr {:g}", lr));
  for (const std::string_view m : kLrTableMethods) {
    if (!m_.lr.contains({std::string(m), c_.tables.lrs.front()})) continue;
    std::vector<std::string> row{std::string(m)};
    for (double lr : c_.tables.lrs) {
      CellValue v;
      const auto& runs = m_.lr.at({std::string(m), lr});
      v.expected = runs.size();
      for (int r : runs)
        if (res_.at(r).done && res_.at(r).val50) v.v.push_back(*res_.at(r).val50);
      row.push_back(v.text());
    }
    t.rows.push_back(row);
  }
  t.note = fmt::format(
      "Each method's AP@0.5 on the {} val split after {} epochs (Adam) at each rate; the tables "
      "above use lr {:g} for every method. {}.",
      fd_, c_.adapt.epochs, c_.adapt.lr, seeds_);
  return t;
}

// Communication statistics of every CP label set.
std::optional<Table> TableBuilder::table_communication() const {
  Table t;
  t.id = "C";
  t.title = "communication and labels of the CP methods";
  t.columns = {"Domain", "Labels", "kB/frame", "labels/frame", "R@0.5", "P@0.5"};
  std::set<int> seen;
  for (std::size_t r = 0; r < m_.runs.size(); ++r) {
    const Run& run = m_.runs[r];
    if (!run.method->traits().cp_model || run.labels < 0 || !seen.insert(run.labels).second)
      continue;
    const json& l = res_.at(static_cast<int>(r)).labels;
    std::vector<std::string> row{run.domain, plan_[run.labels].name.substr(7)};
    if (l.is_null()) {
      row.insert(row.end(), {"…", "…", "…", "…"});
    } else {
      row.push_back(l.contains("packet_bytes_per_frame")
                        ? fmt::format("{:.0f}", l["packet_bytes_per_frame"].get<double>() / 1000)
                        : "all");
      row.push_back(fmt::format("{:.1f}", l.value("labels_per_frame", 0.0)));
      const json& q = l["quality"];
      for (const char* k : {"recall50", "precision50"})
        row.push_back(q.is_object() && q.contains(k) && !q[k].is_null() ? pct(q[k].get<double>())
                                                                        : "n/a");
    }
    t.rows.push_back(row);
  }
  if (t.rows.empty()) return std::nullopt;
  t.note = "kB/frame: feature packets the learner received (\"all\": every feature, no planner).";
  return t;
}

}  // namespace

std::vector<Table> make_tables(const ExperimentConfig& config, const Matrix& matrix,
                               const pipeline::Plan& plan, const Results& results,
                               json& intervals) {
  const TableBuilder b(config, matrix, plan, results);
  std::vector<Table> out{b.table_one()};
  for (auto t : {b.table_one_b(intervals), b.table_two(), b.table_three(), b.table_four(),
                 b.table_five(), b.table_lr(), b.table_communication()}) {
    if (t) out.push_back(std::move(*t));
  }
  return out;
}

}  // namespace lde::experiment
