// The experiment runner's torch-free engine (lde/pipeline): the store's completeness checks, the
// plan's dependencies, states and chains, and the executors — sequential, worker processes, one
// stage — run over stub stages that write small files.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <filesystem>
#include <fstream>

#include "lde/core/error.hpp"
#include "lde/pipeline/executor.hpp"
#include "lde/pipeline/plan.hpp"
#include "lde/pipeline/store.hpp"

namespace {

namespace fs = std::filesystem;
using json = nlohmann::ordered_json;
using lde::pipeline::ExecuteOptions;
using lde::pipeline::Plan;
using lde::pipeline::Stage;
using lde::pipeline::StageState;
using lde::pipeline::Store;

fs::path temp_dir(const std::string& name) {
  const fs::path d =
      fs::temp_directory_path() / ("lde_test_pipeline_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

std::string read(const fs::path& p) {
  std::ifstream in(p);
  return {std::istreambuf_iterator<char>(in), {}};
}

/// The order in which stage bodies ran (in this process).
struct Journal {
  std::vector<std::string> ran;
};

/// A stage that writes out.txt = its name + the contents of its inputs' out.txt; `fail` throws,
/// `stop` throws Stopped (a time box).
Stage stub(const std::string& name, std::vector<std::string> input_keys, Store& store,
           Journal* journal, bool fail = false, bool stop = false) {
  Stage s;
  s.kind = "stub";
  s.what = {{"name", name}, {"inputs", input_keys}};
  s.key = lde::pipeline::stage_key(s.what);
  s.name = name;
  s.estimate_s = 1;
  s.run = [name, input_keys, &store, journal, fail,
           stop](const fs::path& dir) -> std::vector<std::string> {
    if (fail) throw lde::Error("stage " + name + " failed on purpose");
    if (stop) throw lde::pipeline::Stopped{"time box"};
    std::string content = name;
    for (const auto& k : input_keys) {
      const fs::path in = store.dir("stub", k) / "out.txt";
      if (!fs::exists(in)) throw lde::Error(name + ": input " + k + " is not there");
      content += "+" + read(in);
    }
    std::ofstream(dir / "out.txt") << content;
    if (journal) journal->ran.push_back(name);
    return {"out.txt"};
  };
  return s;
}

TEST(StageKey, IsTheDigestOfTheCanonicalFormWhateverTheFieldOrder) {
  const json a{{"x", 1}, {"y", {{"b", 2}, {"a", 3}}}};
  const json b{{"y", {{"a", 3}, {"b", 2}}}, {"x", 1}};
  EXPECT_EQ(lde::pipeline::stage_key(a), lde::pipeline::stage_key(b));
  EXPECT_EQ(lde::pipeline::stage_key(a).size(), 16u);
  EXPECT_NE(lde::pipeline::stage_key(a),
            lde::pipeline::stage_key(json{{"x", 2}, {"y", {{"a", 3}, {"b", 2}}}}));
}

TEST(Store, CompleteOnlyWhenEveryFileMatchesAndDamageIsRemoved) {
  const fs::path root = temp_dir("store");
  Store store(root);
  const fs::path d = store.dir("k", "abc");
  fs::create_directories(d);
  std::ofstream(d / "a.txt") << "hello";
  EXPECT_FALSE(store.complete("k", "abc"));  // no done.json yet
  store.finish("k", "abc", {"a.txt"}, json{{"what", 1}});
  EXPECT_TRUE(store.complete("k", "abc"));
  const json done = lde::pipeline::read_json(d / "done.json");
  EXPECT_EQ(done["files"]["a.txt"]["bytes"], 5);
  EXPECT_EQ(done["what"]["what"], 1);

  // A fresh store (another process) checks again: same size, other bytes → damaged, removed.
  std::ofstream(d / "a.txt") << "HELLO";
  Store other(root);
  EXPECT_FALSE(other.complete("k", "abc"));
  EXPECT_FALSE(fs::exists(d));
  fs::remove_all(root);
}

TEST(Store, UnreadableDoneJsonIsNotComplete) {
  const fs::path root = temp_dir("store_bad");
  Store store(root);
  fs::create_directories(store.dir("k", "x"));
  std::ofstream(store.dir("k", "x") / "done.json") << "{not json";
  EXPECT_FALSE(store.complete("k", "x"));
  EXPECT_THROW(lde::pipeline::read_json(root / "missing.json"), lde::IoError);
  std::ofstream(root / "bad.json") << "[1,";
  EXPECT_THROW(lde::pipeline::read_json(root / "bad.json"), lde::DataError);
  fs::remove_all(root);
}

TEST(Plan, AddsOnceAndFindsInputsByTheKeysTheirOptionsName) {
  Store store(temp_dir("plan"));
  Plan plan;
  const int a = plan.add(stub("a", {}, store, nullptr));
  const int b = plan.add(stub("b", {plan[a].key}, store, nullptr));
  const int again = plan.add(stub("b", {plan[a].key}, store, nullptr));
  EXPECT_EQ(again, b);
  EXPECT_EQ(plan.size(), 2u);
  ASSERT_EQ(plan[b].deps.size(), 1u);
  EXPECT_EQ(plan[b].deps[0], a);
  EXPECT_EQ(plan.find("stub/" + plan[b].key), b);
  EXPECT_EQ(plan.find("stub/nothing"), -1);
  EXPECT_EQ(plan.find_key(plan[a].key), a);
  // Chains: a heads a + b.
  const auto chain = plan.chains({false, false});
  EXPECT_DOUBLE_EQ(chain[a], 2);
  EXPECT_DOUBLE_EQ(chain[b], 1);
  EXPECT_DOUBLE_EQ(plan.chains({true, false})[a], 1);
  EXPECT_EQ(plan.state(a, store), StageState::to_run);
  fs::remove_all(store.root());
}

TEST(Plan, StatesAndTheirText) {
  Store store(temp_dir("states"));
  Plan plan;
  Stage shipped = stub("shipped", {}, store, nullptr);
  shipped.shipped = "/models/x.pt";
  const int s = plan.add(shipped);
  Stage partial = stub("partial", {}, store, nullptr);
  partial.partial = "model.pt";
  const int p = plan.add(partial);
  fs::create_directories(store.dir("stub", plan[p].key));
  std::ofstream(store.dir("stub", plan[p].key) / "model.pt") << "x";
  EXPECT_EQ(plan.state(s, store), StageState::shipped);
  EXPECT_EQ(plan.state(p, store), StageState::partial);
  const std::string text = lde::pipeline::format_plan(plan.states(store));
  EXPECT_NE(text.find("2 stages: 0 cached, 1 shipped, 1 partial, 0 to run"), std::string::npos)
      << text;
  EXPECT_EQ(lde::pipeline::format_duration_s(30), "30 s");
  EXPECT_EQ(lde::pipeline::format_duration_s(600), "10 min");
  EXPECT_EQ(lde::pipeline::format_duration_s(7200), "2.0 h");
  fs::remove_all(store.root());
}

/// a → b → d, a → c → d, e alone.
struct Diamond {
  explicit Diamond(const std::string& name, bool fail_c = false, bool stop_c = false)
      : root(temp_dir(name)), store(root / "store") {
    a = plan.add(stub("a", {}, store, &journal));
    b = plan.add(stub("b", {plan[a].key}, store, &journal));
    c = plan.add(stub("c", {plan[a].key}, store, &journal, fail_c, stop_c));
    d = plan.add(stub("d", {plan[b].key, plan[c].key}, store, &journal));
    e = plan.add(stub("e", {}, store, &journal));
  }
  ~Diamond() { fs::remove_all(root); }
  std::string out(int i) { return read(store.dir("stub", plan[i].key) / "out.txt"); }
  fs::path root;
  Store store;
  Plan plan;
  Journal journal;
  int a, b, c, d, e;
};

TEST(SequentialExecutor, RunsInDependencyOrderAndARerunRunsNothing) {
  Diamond t("seq");
  lde::pipeline::SequentialExecutor ex;
  const auto r = ex.execute(t.plan, t.store, {});
  EXPECT_EQ(r.ran, 5);
  EXPECT_TRUE(r.stopped.empty());
  EXPECT_EQ(t.journal.ran, (std::vector<std::string>{"a", "b", "c", "d", "e"}));
  EXPECT_EQ(t.out(t.d), "d+b+a+c+a");
  Store fresh(t.root / "store");
  EXPECT_EQ(ex.execute(t.plan, fresh, {}).ran, 0);
}

TEST(SequentialExecutor, AStoppedStageEndsTheRunResumablyAndTheRestRunsLater) {
  Diamond t("seq_stop", /*fail_c=*/false, /*stop_c=*/true);
  lde::pipeline::SequentialExecutor ex;
  const auto r = ex.execute(t.plan, t.store, {});
  EXPECT_EQ(r.stopped, "time box");
  EXPECT_EQ(r.ran, 2);  // a, b
  EXPECT_EQ(t.plan.state(t.c, t.store), StageState::to_run);
  // Resume with a working c: only c, d, e run.
  Plan plan2;
  Journal j2;
  plan2.add(stub("a", {}, t.store, &j2));
  plan2.add(stub("b", {t.plan[t.a].key}, t.store, &j2));
  plan2.add(stub("c", {t.plan[t.a].key}, t.store, &j2));
  plan2.add(stub("d", {t.plan[t.b].key, t.plan[t.c].key}, t.store, &j2));
  plan2.add(stub("e", {}, t.store, &j2));
  EXPECT_EQ(ex.execute(plan2, t.store, {}).ran, 3);
  EXPECT_EQ(j2.ran, (std::vector<std::string>{"c", "d", "e"}));
}

TEST(SequentialExecutor, AFailingStageThrowsAndLeavesTheStagesBeforeItComplete) {
  Diamond t("seq_fail", /*fail_c=*/true);
  lde::pipeline::SequentialExecutor ex;
  EXPECT_THROW(ex.execute(t.plan, t.store, {}), lde::Error);
  EXPECT_EQ(t.plan.state(t.b, t.store), StageState::cached);
  EXPECT_EQ(t.plan.state(t.c, t.store), StageState::to_run);
}

TEST(SequentialExecutor, StopsBeforeTheNextStageWhenInterrupted) {
  Diamond t("seq_int");
  std::atomic<bool> stop{true};
  ExecuteOptions o;
  o.stop = &stop;
  const auto r = lde::pipeline::SequentialExecutor().execute(t.plan, t.store, o);
  EXPECT_EQ(r.stopped, "interrupted");
  EXPECT_EQ(r.ran, 0);
}

TEST(ExecuteOne, RunsOneStageOnlyWhenItsInputsAreComplete) {
  Diamond t("one");
  EXPECT_THROW(lde::pipeline::execute_one(t.plan, t.store, "stub/" + t.plan[t.b].key),
               lde::UsageError);
  EXPECT_THROW(lde::pipeline::execute_one(t.plan, t.store, "stub/0000"), lde::UsageError);
  EXPECT_EQ(lde::pipeline::execute_one(t.plan, t.store, "stub/" + t.plan[t.a].key).ran, 1);
  EXPECT_EQ(lde::pipeline::execute_one(t.plan, t.store, "stub/" + t.plan[t.b].key).ran, 1);
  EXPECT_EQ(lde::pipeline::execute_one(t.plan, t.store, "stub/" + t.plan[t.b].key).ran,
            0);  // complete
  EXPECT_EQ(t.journal.ran, (std::vector<std::string>{"a", "b"}));
}

/// Workers as forked children running the stage body (what `lde experiment --only-stage` does in
/// a worker process); the parent records when each started and which were running at once.
struct ForkLaunch {
  const Plan* plan = nullptr;
  Store* store = nullptr;
  std::vector<std::string> started;
  std::vector<int> threads;
  pid_t operator()(const Stage& s, int t, double, const fs::path&) {
    started.push_back(s.name);
    threads.push_back(t);
    const int i = plan->find(s.kind + "/" + s.key);
    const pid_t pid = ::fork();
    if (pid == 0) {
      int code = 0;
      try {
        Store own(store->root());
        lde::pipeline::run_stage(*plan, i, own);
      } catch (const lde::pipeline::Stopped&) {
        code = 75;
      } catch (...) {
        code = 1;
      }
      ::_exit(code);
    }
    return pid;
  }
};

TEST(ParallelExecutor, RunsEachStageOnceItsInputsAreCompleteUpToJobsAtATime) {
  Diamond t("par");
  ForkLaunch launch{&t.plan, &t.store};
  lde::pipeline::ParallelExecutor ex(
      2, 4, t.root / "logs",
      [&](const Stage& s, int th, double m, const fs::path& l) { return launch(s, th, m, l); });
  const auto r = ex.execute(t.plan, t.store, {});
  EXPECT_EQ(r.ran, 5);
  EXPECT_EQ(t.out(t.d), "d+b+a+c+a");  // d ran after both of its inputs were complete
  ASSERT_EQ(launch.started.size(), 5u);
  // a heads the longest chain (a, b|c, d): it starts first; d starts last.
  EXPECT_EQ(launch.started.front(), "a");
  EXPECT_EQ(launch.started.back(), "d");
  EXPECT_EQ(launch.threads.front(), 2);  // two stages ready at once (a, e): 4 threads / 2 jobs
  EXPECT_EQ(launch.threads.back(), 4);   // d alone: every thread
  EXPECT_EQ(lde::pipeline::ParallelExecutor(2, 4, t.root / "logs", launch)
                .execute(t.plan, t.store, {})
                .ran,
            0);
}

TEST(ParallelExecutor, AFailedWorkerFailsTheRunAfterTheOthersFinishAndKeepsTheirStages) {
  Diamond t("par_fail", /*fail_c=*/true);
  ForkLaunch launch{&t.plan, &t.store};
  lde::pipeline::ParallelExecutor ex(
      2, 2, t.root / "logs",
      [&](const Stage& s, int th, double m, const fs::path& l) { return launch(s, th, m, l); });
  try {
    ex.execute(t.plan, t.store, {});
    FAIL() << "no error";
  } catch (const lde::Error& e) {
    EXPECT_NE(std::string(e.what()).find("stage stub c failed (exit 1)"), std::string::npos)
        << e.what();
  }
  EXPECT_EQ(t.plan.state(t.a, t.store), StageState::cached);
  EXPECT_EQ(t.plan.state(t.d, t.store), StageState::to_run);  // never started
  EXPECT_EQ(std::count(launch.started.begin(), launch.started.end(), "d"), 0);
}

TEST(ParallelExecutor, AWorkerStoppedAtTheTimeBoxStopsTheRunResumably) {
  Diamond t("par_stop", /*fail_c=*/false, /*stop_c=*/true);
  ForkLaunch launch{&t.plan, &t.store};
  lde::pipeline::ParallelExecutor ex(
      1, 1, t.root / "logs",
      [&](const Stage& s, int th, double m, const fs::path& l) { return launch(s, th, m, l); });
  const auto r = ex.execute(t.plan, t.store, {});
  EXPECT_EQ(r.stopped, "time box");
  EXPECT_EQ(t.plan.state(t.d, t.store), StageState::to_run);
}

TEST(SpawnProcess, RunsTheCommandWithItsOutputInTheLog) {
  const fs::path root = temp_dir("spawn");
  const pid_t pid =
      lde::pipeline::spawn_process({"/bin/sh", "-c", "echo worker-out; exit 3"}, root / "w.log");
  int status = 0;
  ASSERT_EQ(::waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 3);
  EXPECT_EQ(read(root / "w.log"), "worker-out\n");
  fs::remove_all(root);
}

}  // namespace
