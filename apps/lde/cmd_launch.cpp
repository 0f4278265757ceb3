// lde launch: starts N local ranks of a data-parallel command (`lde launch --nproc 2 -- lde train
// ...`) with torchrun's environment (MASTER_ADDR, MASTER_PORT, WORLD_SIZE, RANK, LOCAL_RANK,
// LOCAL_WORLD_SIZE), forwards SIGINT/SIGTERM/SIGHUP to them, and when one rank fails stops the
// others (they get a grace period to report their own error, then SIGTERM, then SIGKILL), so no
// rank is left waiting. Several machines: one lde launch per machine (--nnodes, --node-rank),
// docs/distributed.md.
#include <arpa/inet.h>
#include <netdb.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <thread>
#include <vector>

#include "command.hpp"
#include "lde/core/error.hpp"
#include "lde/core/log.hpp"

namespace {

struct LaunchArgs {
  int nproc = 1;
  int nnodes = 1;
  int node_rank = 0;
  std::string master_addr = "127.0.0.1";
  int master_port = 29500;  // torchrun's default; 0: a free port (one machine only)
  double grace_s = 5;
  std::vector<std::string> command;
};

volatile std::sig_atomic_t g_signal = 0;
extern "C" void on_signal(int sig) { g_signal = sig; }

/// A TCP port that is free on this machine now (bind to port 0, read it back, close).
int free_port() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) throw lde::Error("lde launch: socket(): " + std::string(std::strerror(errno)));
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  addr.sin_port = 0;
  socklen_t len = sizeof(addr);
  if (::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0 ||
      ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len) != 0) {
    ::close(fd);
    throw lde::Error("lde launch: no free port: " + std::string(std::strerror(errno)));
  }
  ::close(fd);
  return ntohs(addr.sin_port);
}

std::string describe(int status) {
  if (WIFEXITED(status)) return "exited with code " + std::to_string(WEXITSTATUS(status));
  if (WIFSIGNALED(status)) {
    const int sig = WTERMSIG(status);
    return "was killed by signal " + std::to_string(sig) + " (" + std::string(strsignal(sig)) + ")";
  }
  return "ended with status " + std::to_string(status);
}

int exit_code(int status) {
  if (WIFEXITED(status)) return WEXITSTATUS(status);
  if (WIFSIGNALED(status)) return 128 + WTERMSIG(status);
  return 1;
}

int launch(const LaunchArgs& a) {
#if !LDE_HAVE_GLOO
  throw lde::UsageError(
      "lde launch: this lde was built without c10d/Gloo, so its ranks cannot train together (the "
      "headers come with Debian's libgloo-dev; install it with scripts/setup.sh and rebuild)");
#endif
  if (a.command.empty()) throw lde::UsageError("lde launch: no command after --");
  if (a.node_rank < 0 || a.node_rank >= a.nnodes) {
    throw lde::UsageError("lde launch: --node-rank must be in 0.." + std::to_string(a.nnodes - 1));
  }
  if (a.master_port == 0 && a.nnodes > 1) {
    throw lde::UsageError("lde launch: --master-port 0 (a free port) works on one machine only");
  }
  const int port = a.master_port == 0 ? free_port() : a.master_port;
  const int world = a.nproc * a.nnodes;

  // The command's program: "lde" is this very binary (so a build tree's lde launches itself).
  std::string program = a.command.front();
  if (program == "lde") program = "/proc/self/exe";

  struct sigaction sa{};
  sa.sa_handler = on_signal;
  sigemptyset(&sa.sa_mask);
  for (int sig : {SIGINT, SIGTERM, SIGHUP}) sigaction(sig, &sa, nullptr);

  struct Child {
    pid_t pid = -1;
    int rank = 0;
    bool done = false;
    int status = 0;
  };
  std::vector<Child> children;
  std::fflush(nullptr);
  for (int local = 0; local < a.nproc; ++local) {
    const int rank = a.node_rank * a.nproc + local;
    const pid_t pid = ::fork();
    if (pid < 0) throw lde::Error("lde launch: fork(): " + std::string(std::strerror(errno)));
    if (pid == 0) {
      struct sigaction dfl{};
      dfl.sa_handler = SIG_DFL;
      sigemptyset(&dfl.sa_mask);
      for (int sig : {SIGINT, SIGTERM, SIGHUP}) sigaction(sig, &dfl, nullptr);
      ::setenv("MASTER_ADDR", a.master_addr.c_str(), 1);
      ::setenv("MASTER_PORT", std::to_string(port).c_str(), 1);
      ::setenv("WORLD_SIZE", std::to_string(world).c_str(), 1);
      ::setenv("RANK", std::to_string(rank).c_str(), 1);
      ::setenv("LOCAL_RANK", std::to_string(local).c_str(), 1);
      ::setenv("LOCAL_WORLD_SIZE", std::to_string(a.nproc).c_str(), 1);
      ::setenv("GROUP_RANK", std::to_string(a.node_rank).c_str(), 1);
      std::vector<char*> argv;
      for (const auto& s : a.command) argv.push_back(const_cast<char*>(s.c_str()));
      argv.push_back(nullptr);
      ::execvp(program.c_str(), argv.data());
      std::fprintf(stderr, "lde launch: cannot run %s: %s\n", a.command.front().c_str(), std::strerror(errno));
      ::_exit(127);
    }
    children.push_back({pid, rank});
  }
  lde::log().info("lde launch: {} rank(s) {}..{} of {} via {}:{}", a.nproc, a.node_rank * a.nproc,
                  a.node_rank * a.nproc + a.nproc - 1, world, a.master_addr, port);

  using clock = std::chrono::steady_clock;
  auto signal_live = [&](int sig) {
    for (const auto& c : children) {
      if (!c.done) ::kill(c.pid, sig);
    }
  };
  int first_failure = -1;        // index of the first rank that failed
  int forwarded = 0;             // last signal forwarded (a requested stop)
  clock::time_point term_at{}, kill_at{};
  bool term_sent = false, kill_sent = false;
  std::size_t live = children.size();
  while (live > 0) {
    if (const int sig = g_signal) {
      g_signal = 0;
      forwarded = sig;
      signal_live(sig);
    }
    int status = 0;
    const pid_t pid = ::waitpid(-1, &status, WNOHANG);
    if (pid > 0) {
      for (std::size_t i = 0; i < children.size(); ++i) {
        auto& c = children[i];
        if (c.pid != pid) continue;
        c.done = true;
        c.status = status;
        --live;
        const bool ok = WIFEXITED(status) && (WEXITSTATUS(status) == 0 ||
                                              (forwarded == SIGINT && WEXITSTATUS(status) == 130));
        if (!ok && first_failure < 0 && !(forwarded && WIFSIGNALED(status))) {
          first_failure = static_cast<int>(i);
          if (live > 0) {
            std::fprintf(stderr, "lde launch: rank %d (pid %d) %s; stopping the other %zu rank(s)\n",
                         c.rank, static_cast<int>(c.pid), describe(status).c_str(), live);
            term_at = clock::now() + std::chrono::duration_cast<clock::duration>(
                                         std::chrono::duration<double>(a.grace_s));
            kill_at = term_at + std::chrono::duration_cast<clock::duration>(
                                    std::chrono::duration<double>(a.grace_s));
          }
        }
      }
      continue;
    }
    if (first_failure >= 0 && live > 0) {
      const auto now = clock::now();
      if (!term_sent && now >= term_at) {
        signal_live(SIGTERM);
        term_sent = true;
      } else if (term_sent && !kill_sent && now >= kill_at) {
        signal_live(SIGKILL);
        kill_sent = true;
      }
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }

  if (first_failure >= 0) {
    const auto& c = children[static_cast<std::size_t>(first_failure)];
    std::fprintf(stderr, "lde launch: failed: rank %d %s\n", c.rank, describe(c.status).c_str());
    const int code = exit_code(c.status);
    return code == 0 ? 1 : code;
  }
  if (forwarded) {
    for (const auto& c : children) {
      if (exit_code(c.status) != 0) return exit_code(c.status);
    }
  }
  return 0;
}

lde::cli::Register reg{
    "launch",
    "Start N local ranks of a data-parallel command: lde launch --nproc N -- lde train ...",
    [](CLI::App& app) {
      auto a = std::make_shared<LaunchArgs>();
      app.add_option("--nproc", a->nproc, "Ranks on this machine")->capture_default_str()->check(CLI::PositiveNumber);
      app.add_option("--nnodes", a->nnodes, "Machines, each running one lde launch")
          ->capture_default_str()
          ->check(CLI::PositiveNumber);
      app.add_option("--node-rank", a->node_rank, "This machine's index (0 hosts rank 0)")
          ->capture_default_str()
          ->check(CLI::NonNegativeNumber);
      app.add_option("--master-addr", a->master_addr, "Host of rank 0 (MASTER_ADDR)")->capture_default_str();
      app.add_option("--master-port", a->master_port, "Port of rank 0's rendezvous (0: a free one)")
          ->capture_default_str()
          ->check(CLI::Range(0, 65535));
      app.add_option("--grace", a->grace_s,
                     "Seconds the other ranks get to exit on their own after one fails, before "
                     "SIGTERM (and as long again before SIGKILL)")
          ->capture_default_str()
          ->check(CLI::NonNegativeNumber);
      app.add_option("command", a->command, "The command to run per rank, after --")->required();
      return [a] { return launch(*a); };
    }};

}  // namespace
