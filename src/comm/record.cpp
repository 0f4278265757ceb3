#include "lde/comm/record.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include <fmt/format.h>

#include "lde/core/error.hpp"

namespace lde::comm {

nlohmann::json selection_record(const SelectionResult& sel, const std::vector<LinkState>& links) {
  if (links.size() != sel.cavs.size()) {
    throw UsageError("selection_record: " + std::to_string(sel.cavs.size()) + " CAVs but " +
                     std::to_string(links.size()) + " links");
  }
  nlohmann::json r;
  r["policy"] = sel.policy;
  r["budget_ms"] = std::isfinite(sel.budget_s) ? nlohmann::json(sel.budget_s * 1e3) : nlohmann::json();
  r["latency_ms"] = sel.latency_used_s * 1e3;
  r["packet_bytes"] = sel.packet_bytes;
  r["request_bytes"] = sel.request_bytes;
  r["cells_sent"] = sel.cells_sent;
  r["cells_total"] = static_cast<std::size_t>(sel.partition.cells()) * sel.cavs.size();
  r["utility_captured"] = sel.utility_captured;
  r["utility_available"] = sel.utility_available;
  nlohmann::json cavs = nlohmann::json::array();
  for (std::size_t i = 0; i < sel.cavs.size(); ++i) {
    const CavSelection& c = sel.cavs[i];
    cavs.push_back({{"agent", c.agent_id},
                    {"distance_m", links[i].distance_m},
                    {"rate_mbps", c.rate_bps * 1e-6},
                    {"packet_bytes", c.packet_bytes},
                    {"request_bytes", c.request_bytes},
                    {"cells", c.cells.size()},
                    {"latency_ms", c.latency_s * 1e3},
                    {"utility", c.utility}});
  }
  r["cavs"] = std::move(cavs);
  return r;
}

nlohmann::json summarize_records(const std::vector<nlohmann::json>& records, const std::string& source) {
  if (records.empty()) return nullptr;
  auto number = [&](const nlohmann::json& r, std::size_t i, const char* key) {
    const auto it = r.find(key);
    if (it == r.end() || !it->is_number()) {
      throw DataError(source, "frames[" + std::to_string(i) + "].sharing." + key, "missing or not a number");
    }
    return it->get<double>();
  };
  double packet = 0, request = 0, cells = 0, latency = 0, captured = 0, available = 0, cavs = 0;
  double max_latency = 0, lp_bound = 0, worst_lp_ratio = 1;
  std::size_t over = 0, with_lp = 0;
  std::string policy;
  nlohmann::json budget;
  for (std::size_t i = 0; i < records.size(); ++i) {
    const nlohmann::json& r = records[i];
    if (!r.is_object()) throw DataError(source, "frames[" + std::to_string(i) + "].sharing", "not an object");
    packet += number(r, i, "packet_bytes");
    request += number(r, i, "request_bytes");
    cells += number(r, i, "cells_sent");
    const double lat = number(r, i, "latency_ms");
    latency += lat;
    max_latency = std::max(max_latency, lat);
    captured += number(r, i, "utility_captured");
    available += number(r, i, "utility_available");
    if (const auto c = r.find("cavs"); c != r.end() && c->is_array()) cavs += static_cast<double>(c->size());
    if (r.contains("utility_lp_bound")) {
      const double bound = number(r, i, "utility_lp_bound");
      lp_bound += bound;
      ++with_lp;
      if (bound > 0) worst_lp_ratio = std::min(worst_lp_ratio, number(r, i, "utility_captured") / bound);
    }
    if (i == 0) {
      policy = r.value("policy", std::string());
      budget = r.value("budget_ms", nlohmann::json());
    }
    const auto b = r.find("budget_ms");
    // A frame over its budget would be a planner bug; the 1e-9 ms slack absorbs the ms ↔ s round trip.
    if (b != r.end() && b->is_number() && lat > b->get<double>() + 1e-9) ++over;
  }
  const double n = static_cast<double>(records.size());
  nlohmann::json lp = nullptr, lp_worst = nullptr;
  if (with_lp == records.size() && lp_bound > 0) {  // every frame has its bound
    lp = captured / lp_bound;
    lp_worst = worst_lp_ratio;
  }
  return {{"frames", records.size()},
          {"utility_lp_ratio", lp},
          {"utility_lp_ratio_worst_frame", lp_worst},
          {"policy", policy},
          {"budget_ms", budget},
          {"cavs_per_frame", cavs / n},
          {"packet_bytes", packet / n},
          {"request_bytes", request / n},
          {"cells_sent", cells / n},
          {"latency_ms", latency / n},
          {"max_latency_ms", max_latency},
          {"utility_captured", captured / n},
          {"utility_available", available / n},
          {"utility_ratio", available > 0 ? nlohmann::json(captured / available) : nlohmann::json()},
          {"frames_over_budget", over}};
}

nlohmann::json to_json(const SharingOptions& s) {
  return {{"policy", s.policy},
          {"budget_ms", std::isfinite(s.budget_ms) ? nlohmann::json(s.budget_ms) : nlohmann::json()},
          {"cell", {s.cell_h, s.cell_w}},
          {"dtype", std::string(to_string(s.dtype))},
          {"count_requests_in_budget", s.count_requests_in_budget},
          {"seed", s.seed},
          {"random_positive_only", s.random_positive_only},
          {"where2comm", {{"kernel", s.where2comm_kernel}, {"sigma", s.where2comm_sigma},
                          {"threshold", s.where2comm_threshold}}}};
}

nlohmann::json to_json(const ChannelOptions& c) {
  return {{"bandwidth_hz", c.bandwidth_hz},         {"tx_power_w", c.tx_power_w},
          {"path_loss_exponent", c.path_loss_exponent}, {"noise_power_dbm", c.noise_power_dbm},
          {"min_distance_m", c.min_distance_m},     {"rayleigh_fading", c.rayleigh_fading},
          {"seed", c.seed}};
}

std::string format_summary(const nlohmann::json& s) {
  if (s.is_null()) return {};
  const nlohmann::json& ratio = s["utility_ratio"];
  std::string out = fmt::format(
      "sharing {}, T = {} ms, {} frames, {:.2f} CAVs/frame: {:.0f} bytes/frame (+{:.0f} request), {:.1f} "
      "cells/frame, latency {:.2f} ms mean / {:.2f} max, {} frames over T, utility captured {} of available\n",
      s["policy"].get<std::string>(),
      s["budget_ms"].is_null() ? std::string("inf") : fmt::format("{:g}", s["budget_ms"].get<double>()),
      s["frames"].get<std::size_t>(), s["cavs_per_frame"].get<double>(), s["packet_bytes"].get<double>(),
      s["request_bytes"].get<double>(), s["cells_sent"].get<double>(), s["latency_ms"].get<double>(),
      s["max_latency_ms"].get<double>(), s["frames_over_budget"].get<std::size_t>(),
      ratio.is_null() ? std::string("n/a") : fmt::format("{:.1f}%", 100.0 * ratio.get<double>()));
  if (!s["utility_lp_ratio"].is_null()) {
    out += fmt::format("sharing utility / LP upper bound of problem (5): {:.4f} (worst frame {:.4f})\n",
                       s["utility_lp_ratio"].get<double>(), s["utility_lp_ratio_worst_frame"].get<double>());
  }
  return out;
}

}  // namespace lde::comm
