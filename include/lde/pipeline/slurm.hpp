#pragma once
// Submitting stages to Slurm (the Slurm executor; docs/experiments.md#executors):
// one job per stage, `sbatch --dependency=afterok:…` on the jobs of its inputs, the artefact store
// in a directory every node sees. Torch-free.

#include <filesystem>
#include <string>
#include <vector>

namespace lde::pipeline::slurm {

/// `s` quoted for a POSIX shell (single quotes; a quote inside becomes '\'').
std::string shell_quote(const std::string& s);

struct Job {
  std::string name;                // --job-name
  std::filesystem::path script;    // written by write_script
  std::filesystem::path log;       // --output
  std::vector<std::string> after;  // job ids this one needs finished successfully
};

/// Writes an executable sh script that runs `argv` (exec, each argument quoted), atomically.
void write_script(const std::filesystem::path& path, const std::string& comment,
                  const std::vector<std::string>& argv);

/// Submits `job` with `sbatch` (a command, e.g. "sbatch" or a path) and the user's extra
/// arguments; returns the job id. sbatch runs with --parsable and --kill-on-invalid-dep=yes (a job
/// whose input failed is cancelled, not left pending). Throws lde::Error naming the command and
/// its output when sbatch fails or prints no job id.
std::string submit(const std::string& sbatch, const std::vector<std::string>& extra_args,
                   const Job& job);

}  // namespace lde::pipeline::slurm
