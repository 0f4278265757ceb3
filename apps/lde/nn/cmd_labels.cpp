// lde labels: the pseudo labels an adaptation method trains on (docs/methods.md), with their
// provenance, cached by a hash of what produced them; prints their recall/precision on the
// learner's ground truth (paper Table II) unless --no-quality.
#include <cstdio>
#include <filesystem>

#include "../command.hpp"
#include "adapt_options.hpp"
#include "lde/core/log.hpp"
#include "lde/data/open.hpp"
#include "lde/nn/tensor.hpp"

namespace {

lde::cli::Register reg{
    "labels", "Make the pseudo labels of an adaptation method on the target adaptation split",
    [](CLI::App& app) {
      auto a = std::make_shared<lde::cli::adapt_args::LabelArgs>();
      auto out = std::make_shared<std::string>();
      auto no_quality = std::make_shared<bool>(false);
      lde::cli::adapt_args::add_label_options(app, *a, /*with_split=*/true);
      app.add_option("--out", *out, "Label file to write (detections JSON with provenance)")
          ->required();
      app.add_flag("--no-quality", *no_quality, "Do not score the labels against the ground truth");
      return [a, out, no_quality] {
        const auto& method = lde::adapt::method_from_string(a->method);
        const auto options = lde::cli::adapt_args::label_options(*a, method);
        lde::nn::set_torch_threads(a->threads);
        lde::data::OpenOptions open;
        open.format = a->format;
        const auto dataset = lde::data::open_dataset(a->data, open);
        lde::adapt::LabelInputs in;
        in.dataset = dataset.get();
        in.data_name = a->data;
        in.split = a->split;
        in.limit = a->limit;
        in.model = a->model;
        in.cp_model = a->cp_model;
        in.device = lde::nn::parse_device(a->device);
        const std::filesystem::path cache_dir =
            a->cache.empty() ? std::filesystem::absolute(*out).parent_path() / ".lde-cache"
                             : std::filesystem::path(a->cache);
        const lde::adapt::LabelCache cache(cache_dir);
        lde::log().info("lde labels: method {} on {} split {} ({} frames), cache {}", a->method,
                        a->data, a->split, a->limit ? std::to_string(a->limit) : "all",
                        a->no_cache ? "off" : cache_dir.string());
        lde::adapt::LabelSet labels =
            lde::adapt::make_labels(method, in, options, a->no_cache ? nullptr : &cache);
        if (!*no_quality) {
          const auto idx = lde::core::split_indices(*dataset, a->split, a->limit);
          labels.provenance["quality"] = lde::adapt::label_quality_json(labels, *dataset, idx);
          const auto& q = labels.provenance["quality"];
          auto pct = [&](const char* key) {
            const auto& v = q[key];
            return v.is_null() ? std::string("n/a") : fmt::format("{:.1f}", 100 * v.get<double>());
          };
          std::printf("labels vs the learner's ground truth: R/P@0.3 %s / %s, R/P@0.5 %s / %s\n",
                      pct("recall30").c_str(), pct("precision30").c_str(), pct("recall50").c_str(),
                      pct("precision50").c_str());
        }
        lde::adapt::write_label_set(labels, *out);
        std::printf("wrote %zu labels in %zu frames to %s\n", labels.size(), labels.frames.size(),
                    out->c_str());
        return 0;
      };
    }};

}  // namespace
