#pragma once
// Ctrl-C for the long commands (train, train-cp, adapt, experiment): while a StopOnSigint is alive,
// SIGINT does not kill the process but sets a flag that the library polls (TrainRunOptions::stop,
// AdaptOptions::stop, experiment::RunOptions::stop); the run then saves what it has and returns,
// and the command exits 130.
#include <atomic>
#include <csignal>

namespace lde::cli {

/// The one flag and handler of the process: a second extern "C" on_sigint elsewhere would be the
/// same symbol as this one and silently take over its handler.
inline std::atomic<bool> g_stop{false};
extern "C" inline void on_sigint(int) { g_stop.store(true); }

/// Scoped SIGINT handler: clears the flag and installs on_sigint on construction, puts the previous
/// handler back on destruction (also when an exception leaves the scope). The flag stays set after
/// it is gone, for the exit code:
///
///   nn::TrainResult result;
///   {
///     const StopOnSigint sigint;
///     run.stop = sigint.flag();
///     result = train(run);
///   }
///   return result.interrupted && StopOnSigint::requested() ? 130 : 0;
class StopOnSigint {
 public:
  StopOnSigint() : previous_(install()) {}
  ~StopOnSigint() { std::signal(SIGINT, previous_); }
  StopOnSigint(const StopOnSigint&) = delete;
  StopOnSigint& operator=(const StopOnSigint&) = delete;

  /// The flag to hand to the library as its stop request.
  [[nodiscard]] std::atomic<bool>* flag() const { return &g_stop; }
  /// True once Ctrl-C was pressed under the last StopOnSigint (until the next one is made).
  [[nodiscard]] static bool requested() { return g_stop.load(); }

 private:
  using Handler = void (*)(int);
  static Handler install() {
    g_stop.store(false);  // before the handler, so that no Ctrl-C is lost
    return std::signal(SIGINT, on_sigint);
  }
  Handler previous_;
};

}  // namespace lde::cli
