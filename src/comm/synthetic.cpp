#include "lde/comm/synthetic.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "lde/core/error.hpp"

namespace lde::comm {

namespace {

class Rng {
 public:
  explicit Rng(std::uint64_t seed) : state_(seed) {}
  std::uint64_t next() {
    std::uint64_t z = (state_ += 0x9e3779b97f4a7c15ULL);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return z ^ (z >> 31);
  }
  double uniform() { return (static_cast<double>(next() >> 11) + 0.5) * 0x1.0p-53; }  // (0, 1)
  double uniform(double a, double b) { return a + (b - a) * uniform(); }
  int poisson(double mean) {  // Knuth; the means here are small
    const double limit = std::exp(-mean);
    int k = 0;
    for (double p = uniform(); p > limit; p *= uniform()) ++k;
    return k;
  }
  double normal() {  // Box–Muller
    return std::sqrt(-2.0 * std::log(uniform())) * std::cos(2.0 * std::numbers::pi * uniform());
  }

 private:
  std::uint64_t state_;
};

struct Blob {
  double row, col, peak;
};

void render(std::vector<float>& map, int H, int W, const std::vector<Blob>& blobs, double sigma) {
  const int r = static_cast<int>(std::ceil(3.0 * sigma));
  for (const Blob& b : blobs) {
    const int j0 = std::max(0, static_cast<int>(b.row) - r),
              j1 = std::min(H - 1, static_cast<int>(b.row) + r);
    const int k0 = std::max(0, static_cast<int>(b.col) - r),
              k1 = std::min(W - 1, static_cast<int>(b.col) + r);
    for (int j = j0; j <= j1; ++j)
      for (int k = k0; k <= k1; ++k) {
        const double dr = j + 0.5 - b.row, dc = k + 0.5 - b.col;
        const double v = b.peak * std::exp(-(dr * dr + dc * dc) / (2.0 * sigma * sigma));
        float& m = map[static_cast<std::size_t>(j) * W + k];
        if (v >= 0.01) m = std::max(m, static_cast<float>(v));
      }
  }
}

}  // namespace

SharingInputs SyntheticScene::inputs() const {
  SharingInputs in;
  in.grid_h = grid_h;
  in.grid_w = grid_w;
  in.channels = channels;
  in.ego_utility = ego_utility;
  in.frame_key = frame_key;
  for (std::size_t k = 0; k < cav_utility.size(); ++k) {
    CavInput c;
    c.agent_id = links[k].agent_id;
    c.rate_bps = links[k].rate_bps;
    c.utility = cav_utility[k];
    if (!cav_features.empty()) c.features = cav_features[k];
    in.cavs.push_back(c);
  }
  return in;
}

SyntheticScene make_synthetic_scene(const SyntheticOptions& o, std::uint64_t seed) {
  if (o.grid_h < 1 || o.grid_w < 1 || o.cavs < 0 || o.channels < 1 || !(o.res_m > 0))
    throw ConfigError("", "synthetic", "grid, cavs, channels and res_m must be positive");
  validate(o.channel);
  Rng rng(seed);
  SyntheticScene s;
  s.grid_h = o.grid_h;
  s.grid_w = o.grid_w;
  s.channels = o.channels;
  s.frame_key = rng.next();
  const int H = o.grid_h, W = o.grid_w;
  const double area = static_cast<double>(H) * W * o.res_m * o.res_m / (102.4 * 102.4);
  // At least 0.6 grids: on coarse grids a detector's confidence peak still fills its grid (a
  // narrower blob sampled at grid centres would lose most of its peak).
  const double sigma = std::max(o.blob_sigma_m / o.res_m, 0.6);

  // Agent positions in grid coordinates (row, col); agent 0 is the learner at the centre.
  struct Pos {
    double row, col;
  };
  std::vector<Pos> agents{{H / 2.0, W / 2.0}};
  const double half_diag_m = 0.5 * std::hypot(H, W) * o.res_m;
  for (int k = 0; k < o.cavs; ++k) {
    Pos p{};
    for (int tries = 0; tries < 1000; ++tries) {
      p = {rng.uniform(0, H), rng.uniform(0, W)};
      const double d = std::hypot(p.row - H / 2.0, p.col - W / 2.0) * o.res_m;
      if ((d >= o.min_cav_distance_m || o.min_cav_distance_m > half_diag_m) &&
          d <= o.max_cav_distance_m)
        break;
    }
    agents.push_back(p);
  }

  const int n_objects = rng.poisson(o.objects_mean * area);
  std::vector<Pos> objects;
  for (int i = 0; i < n_objects; ++i) objects.push_back({rng.uniform(0, H), rng.uniform(0, W)});

  std::vector<std::vector<float>> maps(agents.size(),
                                       std::vector<float>(static_cast<std::size_t>(H) * W, 0.0f));
  for (std::size_t a = 0; a < agents.size(); ++a) {
    std::vector<Blob> blobs;
    auto in_range = [&](const Pos& p) {
      return std::hypot(p.row - agents[a].row, p.col - agents[a].col) * o.res_m <= o.sensor_range_m;
    };
    for (const Pos& obj : objects) {
      const double d = std::hypot(obj.row - agents[a].row, obj.col - agents[a].col) * o.res_m;
      const double p_seen = std::exp(-d / o.visibility_range_m) * (1.0 - o.occlusion_prob);
      const bool seen = rng.uniform() < p_seen;
      const double peak = seen ? rng.uniform(0.6, 0.95) : rng.uniform(0.0, 0.25);
      if (in_range(obj)) blobs.push_back({obj.row, obj.col, peak});
    }
    const int n_clutter = rng.poisson(o.clutter_mean * area);
    for (int i = 0; i < n_clutter; ++i) {
      const Pos p{rng.uniform(0, H), rng.uniform(0, W)};
      const double peak = rng.uniform(0.05, 0.4);
      if (in_range(p)) blobs.push_back({p.row, p.col, peak});
    }
    render(maps[a], H, W, blobs, sigma);
    if (o.background > 0) {
      // A sigmoid never outputs 0: every grid in range gets a small confidence floor.
      for (int j = 0; j < H; ++j)
        for (int k = 0; k < W; ++k) {
          float& m = maps[a][static_cast<std::size_t>(j) * W + k];
          const double u = o.background * rng.uniform();
          if (in_range({j + 0.5, k + 0.5})) m = std::max(m, static_cast<float>(u));
        }
    }
  }
  s.ego_utility = std::move(maps[0]);
  for (int k = 0; k < o.cavs; ++k) {
    s.cav_utility.push_back(std::move(maps[k + 1]));
    const double d = std::hypot(agents[k + 1].row - H / 2.0, agents[k + 1].col - W / 2.0) * o.res_m;
    LinkState l;
    l.agent_id = k + 1;
    l.distance_m = d;
    l.fading_gain =
        o.channel.rayleigh_fading ? rayleigh_fading_gain(seed, s.frame_key, l.agent_id) : 1.0;
    l.rate_bps = shannon_rate_bps(d, l.fading_gain, o.channel);
    s.links.push_back(l);
  }
  if (o.features) {
    for (int k = 0; k < o.cavs; ++k) {
      std::vector<float> f(static_cast<std::size_t>(o.channels) * H * W);
      for (float& v : f) v = static_cast<float>(rng.normal());
      s.cav_features.push_back(std::move(f));
    }
  }
  return s;
}

}  // namespace lde::comm
