#include "lde/pipeline/slurm.hpp"

#include <fmt/format.h>
#include <sys/wait.h>

#include <algorithm>
#include <cctype>
#include <cstdio>
#include <filesystem>

#include "lde/core/error.hpp"
#include "lde/io/atomic_file.hpp"

namespace lde::pipeline::slurm {

std::string shell_quote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

void write_script(const std::filesystem::path& path, const std::string& comment,
                  const std::vector<std::string>& argv) {
  std::string text = "#!/bin/sh\n# " + comment + "\nexec";
  for (const auto& a : argv) {
    text += ' ';
    text += shell_quote(a);
  }
  text += "\n";
  io::write_file_atomic(path, text);
  std::filesystem::permissions(
      path, std::filesystem::perms::owner_exec | std::filesystem::perms::group_exec,
      std::filesystem::perm_options::add);
}

std::string submit(const std::string& sbatch, const std::vector<std::string>& extra_args,
                   const Job& job) {
  std::string cmd = sbatch +
                    " --parsable --kill-on-invalid-dep=yes --job-name=" + shell_quote(job.name) +
                    " --output=" + shell_quote(job.log.string());
  if (!job.after.empty()) {
    std::string dep = "afterok";
    for (const auto& id : job.after) dep += ":" + id;
    cmd += " --dependency=" + dep;
  }
  for (const auto& a : extra_args) {
    cmd += ' ';
    cmd += shell_quote(a);
  }
  cmd += ' ';
  cmd += shell_quote(job.script.string());
  cmd += " 2>&1";
  std::FILE* p = ::popen(cmd.c_str(), "r");
  if (!p) throw IoError(sbatch, "cannot run sbatch");
  std::string out;
  char buf[512];
  while (std::fgets(buf, sizeof buf, p)) out += buf;
  const int status = ::pclose(p);
  // --parsable prints "<id>" or "<id>;<cluster>".
  std::string id = out.substr(0, out.find_first_of(";\n"));
  const bool numeric = !id.empty() && std::all_of(id.begin(), id.end(),
                                                  [](unsigned char c) { return std::isdigit(c); });
  if (status == -1 || !WIFEXITED(status) || WEXITSTATUS(status) != 0 || !numeric) {
    throw Error(fmt::format("sbatch failed for {} (`{}`): {}", job.name, cmd,
                            out.empty() ? "no output" : out));
  }
  return id;
}

}  // namespace lde::pipeline::slurm
