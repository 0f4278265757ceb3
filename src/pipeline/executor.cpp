#include "lde/pipeline/executor.hpp"

#include <fcntl.h>
#include <fmt/format.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <csignal>
#include <cstring>
#include <map>

#include "lde/core/error.hpp"
#include "lde/core/log.hpp"
#include "lde/io/atomic_file.hpp"
#include "lde/pipeline/slurm.hpp"

namespace lde::pipeline {

namespace fs = std::filesystem;
using json = nlohmann::ordered_json;

namespace {

double seconds_since(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

bool is_done(StageState s) { return s == StageState::cached || s == StageState::shipped; }

/// Why the run must stop now, or empty.
std::string stop_reason(const ExecuteOptions& o) {
  if (o.stop && o.stop->load()) return "interrupted";
  if (o.max_seconds > 0 && seconds_since(o.t0) >= o.max_seconds) return "time box";
  return "";
}

}  // namespace

void run_stage(const Plan& plan, int i, Store& store) {
  const Stage& s = plan[i];
  const fs::path dir = store.dir(s.kind, s.key);
  fs::create_directories(dir);
  const auto t = std::chrono::steady_clock::now();
  const std::vector<std::string> files = s.run(dir);
  json what = s.what;
  what["seconds"] = seconds_since(t);
  store.finish(s.kind, s.key, files, what);
}

ExecuteResult SequentialExecutor::execute(const Plan& plan, Store& store, const ExecuteOptions& o) {
  ExecuteResult result;
  std::vector<int> todo;
  double todo_s = 0;
  for (int i = 0; i < static_cast<int>(plan.size()); ++i) {
    if (is_done(plan.state(i, store))) continue;
    todo.push_back(i);
    todo_s += plan[i].estimate_s;
  }
  double done_s = 0;
  const auto t_run = std::chrono::steady_clock::now();
  try {
    for (std::size_t k = 0; k < todo.size(); ++k) {
      const Stage& s = plan[todo[k]];
      if (std::string why = stop_reason(o); !why.empty()) throw Stopped{why};
      const double spent = seconds_since(t_run);
      const double eta = done_s > 0 ? spent / done_s * (todo_s - done_s) : todo_s - done_s;
      log().info("stage {}/{}: {} {} (estimate {}; experiment ETA {})", k + 1, todo.size(), s.kind,
                 s.name, format_duration_s(s.estimate_s), format_duration_s(std::max(0.0, eta)));
      run_stage(plan, todo[k], store);
      done_s += s.estimate_s;
      ++result.ran;
    }
  } catch (const Stopped& st) {
    result.stopped = st.why;
  }
  return result;
}

ExecuteResult execute_one(const Plan& plan, Store& store, const std::string& id) {
  ExecuteResult result;
  const int i = plan.find(id);
  if (i < 0) throw UsageError(fmt::format("--only-stage {}: no such stage in the plan", id));
  const Stage& s = plan[i];
  if (is_done(plan.state(i, store))) {
    log().info("stage {} {} is complete already", s.kind, s.name);
    return result;
  }
  for (int d : s.deps) {
    const Stage& in = plan[d];
    if (in.shipped.empty() && !store.complete(in.kind, in.key))
      throw UsageError(fmt::format("--only-stage {}: its input {}/{} ({}) is not complete", id,
                                   in.kind, in.key, in.name));
  }
  log().info("stage {} {} (estimate {})", s.kind, s.name, format_duration_s(s.estimate_s));
  try {
    run_stage(plan, i, store);
    result.ran = 1;
  } catch (const Stopped& st) {
    result.stopped = st.why;
  }
  return result;
}

// ---------------------------------------------------------------------------------------------
// Worker processes

pid_t spawn_process(const std::vector<std::string>& argv, const fs::path& log) {
  std::vector<char*> args;
  for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) throw IoError(log.string(), std::strerror(errno));
  const pid_t parent = ::getpid();
  const pid_t pid = ::fork();
  if (pid == 0) {  // only async-signal-safe calls until exec
    ::prctl(PR_SET_PDEATHSIG, SIGKILL);
    if (::getppid() != parent) ::_exit(127);
    ::dup2(fd, STDOUT_FILENO);
    ::dup2(fd, STDERR_FILENO);
    ::execv(args[0], args.data());
    ::_exit(127);
  }
  ::close(fd);
  if (pid < 0)
    throw IoError(argv[0], std::string("cannot start a worker: ") + std::strerror(errno));
  return pid;
}

ParallelExecutor::ParallelExecutor(int jobs, int threads, fs::path logs, Launch launch)
    : jobs_(std::max(1, jobs)),
      threads_(threads),
      logs_(std::move(logs)),
      launch_(std::move(launch)) {}

ExecuteResult ParallelExecutor::execute(const Plan& plan, Store& store, const ExecuteOptions& o) {
  ExecuteResult result;
  fs::create_directories(logs_);
  const int threads = std::max(1, threads_ / jobs_);
  std::vector<int> todo;
  std::vector<bool> done(plan.size(), false);
  for (int i = 0; i < static_cast<int>(plan.size()); ++i) {
    if (is_done(plan.state(i, store)))
      done[i] = true;
    else
      todo.push_back(i);
  }
  const int total = static_cast<int>(todo.size());
  const std::vector<double> chain = plan.chains(done);
  const auto is_ready = [&](int i) {
    return std::all_of(plan[i].deps.begin(), plan[i].deps.end(), [&](int d) { return done[d]; });
  };
  const auto log_of = [&](const Stage& s) { return logs_ / (s.kind + "-" + s.key + ".log"); };
  std::map<pid_t, std::pair<int, std::chrono::steady_clock::time_point>> running;
  std::string failure;
  int started = 0;
  while (!todo.empty() || !running.empty()) {
    if (std::string why = stop_reason(o); !why.empty() && result.stopped.empty())
      result.stopped = why;
    while (failure.empty() && result.stopped.empty() && static_cast<int>(running.size()) < jobs_) {
      auto ready = todo.end();
      for (auto t = todo.begin(); t != todo.end(); ++t)
        if (is_ready(*t) && (ready == todo.end() || chain[*t] > chain[*ready])) ready = t;
      if (ready == todo.end()) break;
      const int i = *ready;
      todo.erase(ready);
      const Stage& s = plan[i];
      // A stage that will run alone (nothing else running or ready) gets every thread.
      const bool alone = running.empty() && std::none_of(todo.begin(), todo.end(), is_ready);
      const double minutes_left =
          o.max_seconds > 0 ? (o.max_seconds - seconds_since(o.t0)) / 60 : 0;
      const pid_t pid = launch_(s, alone ? threads_ : threads, minutes_left, log_of(s));
      running[pid] = {i, std::chrono::steady_clock::now()};
      log().info("stage {}/{} started: {} {} (estimate {}; log {})", ++started, total, s.kind,
                 s.name, format_duration_s(s.estimate_s), log_of(s).string());
    }
    if (running.empty()) break;  // nothing runnable: stopped, failed, or (never) a cycle
    int status = 0;
    const pid_t pid = ::waitpid(-1, &status, 0);
    if (pid < 0) {
      if (errno == EINTR) continue;  // Ctrl-C: the workers got it too and stop at a checkpoint
      throw IoError("waitpid", std::strerror(errno));
    }
    const auto it = running.find(pid);
    if (it == running.end()) continue;
    const auto [i, t0] = it->second;
    running.erase(it);
    const Stage& s = plan[i];
    const int code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    if (code == 0 && store.complete(s.kind, s.key)) {
      done[i] = true;
      ++result.ran;
      log().info("stage finished: {} {} in {} ({} running, {} to start)", s.kind, s.name,
                 format_duration_s(seconds_since(t0)), running.size(), todo.size());
    } else if (code == 75 || code == 130) {
      if (result.stopped.empty()) result.stopped = code == 130 ? "interrupted" : "time box";
    } else if (failure.empty()) {
      failure = fmt::format("stage {} {} failed ({}); its output: {}", s.kind, s.name,
                            WIFEXITED(status) ? fmt::format("exit {}", code)
                                              : fmt::format("signal {}", WTERMSIG(status)),
                            log_of(s).string());
    }
  }
  if (!failure.empty()) throw Error(failure);
  return result;
}

// ---------------------------------------------------------------------------------------------
// Slurm

ExecuteResult SlurmExecutor::execute(const Plan& plan, Store& store, const ExecuteOptions&) {
  ExecuteResult result;
  fs::create_directories(o_.dir);
  std::map<int, std::string> job_of;
  json jobs = json::object();
  for (int i = 0; i < static_cast<int>(plan.size()); ++i) {
    if (is_done(plan.state(i, store))) continue;
    const Stage& s = plan[i];
    slurm::Job job;
    const std::string id = s.kind + "/" + s.key;
    job.name = "lde-" + s.kind + "-" + s.key.substr(0, 8);
    job.script = o_.dir / (s.kind + "-" + s.key + ".sh");
    job.log = o_.dir / (s.kind + "-" + s.key + ".log");
    for (int d : s.deps)
      if (auto j = job_of.find(d); j != job_of.end()) job.after.push_back(j->second);
    std::vector<std::string> argv = o_.command;
    argv.insert(argv.end(), {"--only-stage", id});
    slurm::write_script(job.script,
                        fmt::format("lde experiment {}: stage {} ({})", o_.name, s.name, id), argv);
    job_of[i] = slurm::submit(o_.sbatch, o_.args, job);
    jobs[id] = {{"job", job_of[i]}, {"name", s.name}, {"after", job.after}};
    result.jobs.emplace_back(id, job_of[i]);
    log().info(
        "submitted {} {} as job {}{}", s.kind, s.name, job_of[i],
        job.after.empty() ? "" : " (after " + fmt::format("{}", fmt::join(job.after, ", ")) + ")");
  }
  // The tables, results.json and report: this same command, every stage then cached.
  slurm::Job report;
  report.name = "lde-report-" + o_.name;
  report.script = o_.dir / "report.sh";
  report.log = o_.dir / "report.log";
  for (const auto& [i, id] : job_of) report.after.push_back(id);
  slurm::write_script(report.script,
                      fmt::format("lde experiment {}: the tables and report", o_.name), o_.command);
  const std::string rid = slurm::submit(o_.sbatch, o_.args, report);
  jobs["report"] = {{"job", rid}, {"after", report.after}};
  result.jobs.emplace_back("report", rid);
  io::write_file_atomic(o_.dir / "jobs.json", jobs.dump(2) + "\n");
  return result;
}

}  // namespace lde::pipeline
