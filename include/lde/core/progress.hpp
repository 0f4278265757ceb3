#pragma once

#include <chrono>
#include <cstddef>
#include <mutex>
#include <string>

namespace lde {

struct ProgressOptions {
  /// Where to draw: `auto` draws a bar when stderr is a terminal and plain lines otherwise.
  enum class Mode { automatic, bar, lines, silent };
  Mode mode = Mode::automatic;
  double line_interval_s = 10.0;  // seconds between plain progress lines (non-terminal)
  double bar_interval_s = 0.1;    // seconds between bar redraws (terminal)
};

/// Progress of a long job: a bar with rate and ETA on a terminal, periodic log lines otherwise.
/// Thread-safe: `advance` may be called from worker threads.
class Progress {
 public:
  Progress(std::string label, std::size_t total, ProgressOptions options = {});
  ~Progress();
  Progress(const Progress&) = delete;
  Progress& operator=(const Progress&) = delete;

  /// Marks `n` more units done.
  void advance(std::size_t n = 1);
  /// A short status shown after the counts (for example "loss 0.412").
  void set_status(std::string status);
  /// Draws the final state and a summary line; called by the destructor if not called before.
  void finish();

  std::size_t done() const;
  std::size_t total() const { return total_; }

 private:
  void draw_locked(bool final);
  double elapsed_s() const;

  std::string label_;
  std::size_t total_;
  ProgressOptions options_;
  bool bar_ = false;
  bool finished_ = false;
  std::size_t done_ = 0;
  std::string status_;
  std::chrono::steady_clock::time_point start_;
  std::chrono::steady_clock::time_point last_draw_;
  mutable std::mutex mutex_;
};

/// "1h02m", "3m05s", "12.3s".
std::string format_duration(double seconds);

}  // namespace lde
