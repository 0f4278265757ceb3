#pragma once
// The adaptation methods of the paper's Table I (docs/methods.md), as a registry: each method is
// one class implementing `AdaptMethod`, in its own file under src/adapt/methods/, listed once in
// src/adapt/methods/registry.cpp. Everything that plans or runs a method — `lde labels`,
// `lde adapt`, the experiment runner — asks the method (its traits, its labels, its training
// data), never compares its name. docs/methods.md#adding-a-method shows a method added end to end.

#include <cstddef>
#include <cstdint>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "lde/adapt/labels.hpp"
#include "lde/core/frame.hpp"
#include "lde/nn/pointpillars.hpp"
#include "lde/nn/train.hpp"

namespace lde::adapt {

struct AdaptOptions;
struct AdaptInputs;

/// What a method needs and does. The runner plans its stages from these, the CLI checks its flags
/// against them.
struct MethodTraits {
  /// Trains for the run's epochs (false: one pass without an optimiser, e.g. pretrained, adabn).
  bool fine_tunes = true;
  /// Trains on a label set of the target adaptation split (`make_labels`, a labels stage).
  bool target_labels = false;
  /// Its labels come from the CP teacher through the sharing planner (needs --cp-model).
  bool cp_model = false;
  /// Its labels need the learner's source detector (its own predictions: st, dota).
  bool learner_model = false;
  /// Trains on the source domain (sn: needs --source-data).
  bool source_data = false;
  /// Follows the curriculum schedule τ_c per epoch (paper §IV-D).
  bool curriculum = false;
  /// CP methods: the sharing policy and the FoV-filter switch used unless the options say
  /// otherwise.
  std::string_view sharing;
  bool fov_filter = false;
  /// A reference row of the tables rather than a competitor: `lower` is no adaptation (the
  /// differences are taken against it), `upper` the supervised bound; `ours` marks the paper's
  /// method and its variant (the report's picture shows the best method that is none of these).
  enum class Role { competitor, lower, upper, ours } role = Role::competitor;
};

/// What a method's labels are made from (make_labels).
struct LabelRequest {
  const LabelInputs& inputs;
  const std::vector<std::size_t>& indices;  // frames of inputs.split, cut to inputs.limit
  const LabelOptions& options;
  const LabelCache* cache = nullptr;  // expensive detections, when given
  nlohmann::json& provenance;         // the method adds what produced the labels
};

/// The frames of a fine-tuning run and what changes between its epochs (its labels, τ_c).
class FineTuning {
 public:
  virtual ~FineTuning() = default;
  virtual const nn::SampleSource& samples() const = 0;
  /// The BEV range of the training frames.
  virtual core::BevRange range() const = 0;
  /// Called at the start of every epoch, also when a resumed run continues mid-epoch; returns τ_c
  /// of the epoch (0: every label of the set counts).
  virtual double begin_epoch(const nn::EpochEvent& event) = 0;
  /// (targets, ignored) labels under the current epoch's selection.
  virtual std::pair<std::size_t, std::size_t> counts() const = 0;
};

/// What a method sees of an adaptation run.
struct RunContext {
  const AdaptInputs& inputs;
  const AdaptOptions& options;
  const std::vector<std::size_t>& adaptation;  // the target adaptation frames (cut to the limit)
  nlohmann::ordered_json& record;              // OUT.json: a method may add its own section
};

class AdaptMethod {
 public:
  virtual ~AdaptMethod() = default;
  /// The name on the command line, in configs and in files ("lde-full", "upper-bound", ...).
  std::string_view name() const { return name_; }
  /// One line for --help and docs.
  std::string_view summary() const { return summary_; }
  const MethodTraits& traits() const { return traits_; }

  /// The labels it trains on (target_labels methods). Default: UsageError (it has none).
  virtual LabelSet make_labels(const LabelRequest& request) const;
  /// Methods that do not fine-tune: what they do to the source model before it is written
  /// (default: nothing; adabn recomputes the BN statistics). `model` is in eval mode after.
  virtual void prepare(nn::PointPillars& model, const RunContext& run) const;
  /// Fine-tuning methods: the training data. Default: the target adaptation frames with
  /// inputs.labels, τ_c from the curriculum when traits().curriculum and options.curriculum.
  virtual std::unique_ptr<FineTuning> fine_tuning(const RunContext& run) const;
  /// Checks the inputs of adapt_detector (UsageError). Default: a label set for target_labels
  /// methods, a source dataset for source_data methods.
  virtual void check_inputs(const AdaptInputs& inputs) const;
  /// Adds the method's own options to OUT.json's "options" (default: nothing).
  virtual void record_options(nlohmann::ordered_json& options, const AdaptOptions& adapt) const;

 protected:
  AdaptMethod(std::string_view name, std::string_view summary, MethodTraits traits)
      : name_(name), summary_(summary), traits_(traits) {}

 private:
  std::string_view name_, summary_;  // string literals
  MethodTraits traits_;
};

/// Every registered method, in the order of the paper's Table I.
const std::vector<const AdaptMethod*>& all_methods();
/// The method of this name; UsageError naming the known methods.
const AdaptMethod& method_from_string(std::string_view name);
/// The method of this name, or nullptr.
const AdaptMethod* find_method(std::string_view name);
/// "pretrained, adabn, …" for help texts and errors.
std::string method_names();

/// The sharing policy and FoV-filter switch `method` uses with these options.
std::string effective_sharing(const AdaptMethod& method, const LabelOptions& options);
bool effective_fov_filter(const AdaptMethod& method, const LabelOptions& options);

}  // namespace lde::adapt
