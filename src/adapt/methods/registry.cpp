// The registry of adaptation methods (include/lde/adapt/method.hpp): one explicit table, in the
// order of the paper's Table I, so a method is one file of this folder plus one line here.
#include "registry.hpp"

#include <string>

#include "common.hpp"
#include "lde/adapt/adapt.hpp"
#include "lde/core/error.hpp"

namespace lde::adapt {

namespace {

const std::vector<std::unique_ptr<AdaptMethod>>& registry() {
  static const std::vector<std::unique_ptr<AdaptMethod>> kMethods = [] {
    std::vector<std::unique_ptr<AdaptMethod>> v;
    v.push_back(methods::make_pretrained());
    v.push_back(methods::make_adabn());
    v.push_back(methods::make_st());
    v.push_back(methods::make_st_once());
    v.push_back(methods::make_sn());
    v.push_back(methods::make_cpd());
    v.push_back(methods::make_dota());
    v.push_back(methods::make_cp4adaptation());
    v.push_back(methods::make_lde());
    v.push_back(methods::make_lde_full());
    v.push_back(methods::make_upper_bound());
    return v;
  }();
  return kMethods;
}

}  // namespace

const std::vector<const AdaptMethod*>& all_methods() {
  static const std::vector<const AdaptMethod*> all = [] {
    std::vector<const AdaptMethod*> v;
    for (const auto& m : registry()) v.push_back(m.get());
    return v;
  }();
  return all;
}

const AdaptMethod* find_method(std::string_view name) {
  for (const AdaptMethod* m : all_methods())
    if (m->name() == name) return m;
  return nullptr;
}

std::string method_names() {
  std::string s;
  for (const AdaptMethod* m : all_methods()) s += (s.empty() ? "" : ", ") + std::string(m->name());
  return s;
}

const AdaptMethod& method_from_string(std::string_view name) {
  if (const AdaptMethod* m = find_method(name)) return *m;
  throw UsageError("unknown method '" + std::string(name) + "' (known: " + method_names() + ")");
}

std::string effective_sharing(const AdaptMethod& m, const LabelOptions& o) {
  return o.sharing.empty() ? std::string(m.traits().sharing) : o.sharing;
}

bool effective_fov_filter(const AdaptMethod& m, const LabelOptions& o) {
  return o.fov_filter.value_or(m.traits().fov_filter);
}

// ---------------------------------------------------------------------------------------------
// The interface's defaults.

LabelSet AdaptMethod::make_labels(const LabelRequest&) const {
  throw UsageError("--method " + std::string(name()) +
                   " trains on no target label set of its own (see docs/methods.md)");
}

void AdaptMethod::prepare(nn::PointPillars&, const RunContext&) const {}

std::unique_ptr<FineTuning> AdaptMethod::fine_tuning(const RunContext& run) const {
  return std::make_unique<detail::TargetFineTuning>(*this, run);
}

void AdaptMethod::check_inputs(const AdaptInputs& in) const {
  if (traits().target_labels && !in.labels) {
    throw UsageError("--method " + std::string(name()) + " needs its label set");
  }
  if (traits().source_data && !in.source) {
    throw UsageError("--method " + std::string(name()) +
                     " needs --source-data (the source domain)");
  }
}

void AdaptMethod::record_options(nlohmann::ordered_json&, const AdaptOptions&) const {}

}  // namespace lde::adapt
