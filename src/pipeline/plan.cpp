#include "lde/pipeline/plan.hpp"

#include <fmt/format.h>

#include <algorithm>

namespace lde::pipeline {

namespace {

/// Every string value anywhere in `j`.
void strings_of(const nlohmann::ordered_json& j, std::vector<std::string>& out) {
  if (j.is_string()) {
    out.push_back(j.get<std::string>());
  } else if (j.is_structured()) {
    for (const auto& v : j) strings_of(v, out);
  }
}

}  // namespace

std::string_view to_string(StageState s) {
  switch (s) {
    case StageState::cached:
      return "cached";
    case StageState::shipped:
      return "shipped";
    case StageState::partial:
      return "partial";
    case StageState::to_run:
      return "to run";
  }
  return "?";
}

int Plan::add(Stage s) {
  const std::string id = s.kind + "/" + s.key;
  if (auto it = by_id_.find(id); it != by_id_.end()) return it->second;
  // Its inputs: a stage's `what` names each input by key (and is planned after them).
  std::vector<std::string> strings;
  strings_of(s.what, strings);
  for (const auto& v : strings) {
    if (auto it = by_key_.find(v);
        it != by_key_.end() && std::find(s.deps.begin(), s.deps.end(), it->second) == s.deps.end())
      s.deps.push_back(it->second);
  }
  stages_.push_back(std::move(s));
  const int i = static_cast<int>(stages_.size()) - 1;
  by_key_[stages_[i].key] = i;
  return by_id_[id] = i;
}

int Plan::find(const std::string& id) const {
  const auto it = by_id_.find(id);
  return it == by_id_.end() ? -1 : it->second;
}

int Plan::find_key(const std::string& key) const {
  const auto it = by_key_.find(key);
  return it == by_key_.end() ? -1 : it->second;
}

StageState Plan::state(int i, Store& store) const {
  const Stage& s = (*this)[i];
  if (!s.shipped.empty()) return StageState::shipped;
  if (store.complete(s.kind, s.key)) return StageState::cached;
  if (!s.partial.empty() && std::filesystem::exists(store.dir(s.kind, s.key) / s.partial))
    return StageState::partial;
  return StageState::to_run;
}

std::vector<PlannedStage> Plan::states(Store& store) const {
  std::vector<PlannedStage> plan;
  for (std::size_t i = 0; i < stages_.size(); ++i) {
    const Stage& s = stages_[i];
    plan.push_back({s.kind, s.key, s.name,
                    std::string(to_string(state(static_cast<int>(i), store))), s.estimate_s});
  }
  return plan;
}

std::vector<double> Plan::chains(const std::vector<bool>& done) const {
  // Stages come after their inputs: one pass from the end.
  std::vector<double> chain(stages_.size(), 0);
  for (std::size_t i = stages_.size(); i-- > 0;) {
    chain[i] += done[i] ? 0 : stages_[i].estimate_s;
    for (int d : stages_[i].deps) chain[d] = std::max(chain[d], chain[i]);
  }
  return chain;
}

std::string format_duration_s(double s) {
  if (s < 90) return fmt::format("{:.0f} s", s);
  if (s < 5400) return fmt::format("{:.0f} min", s / 60);
  return fmt::format("{:.1f} h", s / 3600);
}

std::string format_plan(const std::vector<PlannedStage>& plan) {
  std::string s;
  std::map<std::string, int> count;
  double todo = 0;
  for (const auto& p : plan) {
    s += fmt::format("  {:<8} {:<7} {}\n", p.state, p.kind, p.name);
    ++count[p.state];
    if (p.state == "to run" || p.state == "partial") todo += p.estimate_s;
  }
  s += fmt::format(
      "{} stages: {} cached, {} shipped, {} partial, {} to run; estimated {} on this machine's "
      "profile rates\n",
      plan.size(), count["cached"], count["shipped"], count["partial"], count["to run"],
      format_duration_s(todo));
  return s;
}

}  // namespace lde::pipeline
