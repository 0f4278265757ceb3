#pragma once
// Structs with field lists for the options-schema tests (tests/core, tests/io): every supported
// member type, nested structs, a list-shaped struct, bounds and a cross-field check.

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "lde/core/options.hpp"

namespace lde::opt_test {

enum class Mode : std::uint8_t { fast, exact, off };
constexpr std::array<std::pair<Mode, std::string_view>, 3> enum_names(Mode) {
  return {{{Mode::fast, "fast"}, {Mode::exact, "exact"}, {Mode::off, "off"}}};
}

struct Range {
  double lo = 0.5, hi = 2.5;
};
inline void describe(opt::Fields<Range>& f) {
  f.as_list();
  f("lo", &Range::lo, "lower end, m");
  f("hi", &Range::hi, "upper end, m");
  f.check(
      "hi", [](const Range& r) { return r.lo <= r.hi; }, "must be >= lo");
}

struct Eps {
  double eps_max = 0.95;  // ε_max
  double eps_min = 0.8;   // ε_min
};
inline void describe(opt::Fields<Eps>& f) {
  f("eps_max", &Eps::eps_max, "eps_max of eq. (7), paper §IV-C").gt(0).le(1);
  f("eps_min", &Eps::eps_min, "eps_min of eq. (7), paper §IV-C").gt(0).le(1);
  f.check(
      "eps_min", [](const Eps& e) { return e.eps_min <= e.eps_max; }, "must be <= eps_max");
}

struct Filter {
  bool shrink = true;
  Eps eps;
  Range size{0.25, 3.75};
};
inline void describe(opt::Fields<Filter>& f) {
  f("shrink", &Filter::shrink, "shrink boxes by eq. (7)");
  f("eps", &Filter::eps, "eq. (7)");
  f("size", &Filter::size, "size range [lo, hi], m");
}

struct Everything {
  bool flag = false;
  int count = 7;
  std::int64_t big = -3;
  std::uint64_t seed = 11;
  std::size_t frames = 5;
  double budget_ms = 300.0;
  double tau = 0.25;
  float gain = 1.5f;
  std::string policy = "greedy";
  Mode mode = Mode::exact;
  std::optional<double> range_m;
  std::optional<int> batch = 4;
  std::vector<int> parts{9, 7, 5};
  std::array<double, 3> lwh{5.065, 1.86, 1.49};
  std::vector<std::string> names{"a"};
  Filter filter;
  std::vector<Range> ranges{{0, 1}};
};
inline void describe(opt::Fields<Everything>& f) {
  f("flag", &Everything::flag, "a switch");
  f("count", &Everything::count, "a count").ge(1).le(10);
  f("big", &Everything::big, "a signed 64-bit value");
  f("seed", &Everything::seed, "a seed");
  f("frames", &Everything::frames, "frames").le(50);
  f("budget_ms", &Everything::budget_ms, "latency budget T in ms, paper §V-A").ge(0).allow_inf();
  f("tau", &Everything::tau, "score threshold").ge(0).lt(1);
  f("gain", &Everything::gain, "a float gain").gt(0);
  f("policy", &Everything::policy, "policy").one_of({"greedy", "random"});
  f("mode", &Everything::mode, "mode");
  f("range_m", &Everything::range_m, "range, m (default: none)").gt(0);
  f("batch", &Everything::batch, "batch (default 4)").ge(1);
  f("parts", &Everything::parts, "occupancy parts").ge(1).min_size(1);
  f("lwh", &Everything::lwh, "template l, w, h, m").gt(0);
  f("names", &Everything::names, "names");
  f("filter", &Everything::filter, "the filter");
  f("ranges", &Everything::ranges, "ranges");
}

}  // namespace lde::opt_test
