#include "lde/core/progress.hpp"

#include <fmt/format.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "lde/core/log.hpp"

namespace lde {

std::string format_duration(double seconds) {
  if (!std::isfinite(seconds) || seconds < 0) return "?";
  if (seconds < 60) return fmt::format("{:.1f}s", seconds);
  const auto s = static_cast<long long>(std::llround(seconds));
  if (s < 3600) return fmt::format("{}m{:02}s", s / 60, s % 60);
  return fmt::format("{}h{:02}m", s / 3600, (s % 3600) / 60);
}

Progress::Progress(std::string label, std::size_t total, ProgressOptions options)
    : label_(std::move(label)), total_(total), options_(options) {
  using Mode = ProgressOptions::Mode;
  bar_ = options_.mode == Mode::bar ||
         (options_.mode == Mode::automatic && ::isatty(STDERR_FILENO) == 1);
  start_ = last_draw_ = std::chrono::steady_clock::now();
  if (options_.mode == Mode::silent) finished_ = true;
}

Progress::~Progress() { finish(); }

double Progress::elapsed_s() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
}

std::size_t Progress::done() const {
  std::lock_guard lock(mutex_);
  return done_;
}

void Progress::advance(std::size_t n) {
  std::lock_guard lock(mutex_);
  if (finished_) {
    done_ += n;
    return;
  }
  done_ += n;
  const auto now = std::chrono::steady_clock::now();
  const double since = std::chrono::duration<double>(now - last_draw_).count();
  const double interval = bar_ ? options_.bar_interval_s : options_.line_interval_s;
  if (since >= interval || done_ == total_) {
    last_draw_ = now;
    draw_locked(/*final=*/false);
  }
}

void Progress::set_status(std::string status) {
  std::lock_guard lock(mutex_);
  status_ = std::move(status);
}

void Progress::finish() {
  std::lock_guard lock(mutex_);
  if (finished_) return;
  draw_locked(/*final=*/true);
  finished_ = true;
}

void Progress::draw_locked(bool final) {
  const double t = elapsed_s();
  const double rate = t > 0 ? static_cast<double>(done_) / t : 0.0;
  const double eta = rate > 0 && total_ > done_ ? static_cast<double>(total_ - done_) / rate : 0.0;
  const std::string status = status_.empty() ? "" : "  " + status_;
  if (bar_) {
    constexpr int kWidth = 30;
    const double frac = total_ > 0 ? std::min(1.0, static_cast<double>(done_) / total_) : 1.0;
    const int filled = static_cast<int>(frac * kWidth);
    // The bar is the one place the library writes to stderr directly: it redraws one line in place.
    std::fprintf(stderr, "\r%s [%s%s] %zu/%zu %.1f/s ETA %s%s\033[K", label_.c_str(),
                 std::string(filled, '#').c_str(), std::string(kWidth - filled, '.').c_str(), done_,
                 total_, rate, format_duration(eta).c_str(), status.c_str());
    if (final) std::fprintf(stderr, "\n");
    std::fflush(stderr);
    if (!final) return;
  }
  if (final) {
    log().info("{}: {}/{} done in {} ({:.2f}/s){}", label_, done_, total_, format_duration(t), rate,
               status);
  } else {
    log().info("{}: {}/{} ({:.0f}%), {:.2f}/s, ETA {}{}", label_, done_, total_,
               total_ ? 100.0 * done_ / total_ : 100.0, rate, format_duration(eta), status);
  }
}

}  // namespace lde
