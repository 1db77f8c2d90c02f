#pragma once
// The built splamd run in a child process, for the tests of this folder: a fresh scratch folder,
// spawn and wait, a file's text, a run's summary and its estimate.
#include <fcntl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "tests/support/shared_data.hpp"

namespace splam::test {

inline std::filesystem::path splamd() { return binary_dir() / "bin" / "splamd"; }

/// An empty folder of its own under the temporary directory (tag and the pid in its name).
inline std::filesystem::path fresh_dir(const std::string& tag) {
  const std::filesystem::path d =
      std::filesystem::temp_directory_path() / ("splamd-test-" + tag + "-" + std::to_string(::getpid()));
  std::filesystem::remove_all(d);
  std::filesystem::create_directories(d);
  return d;
}

/// Starts splamd with args, its output into log; returns the pid.
inline pid_t spawn(const std::vector<std::string>& args, const std::filesystem::path& log) {
  const pid_t pid = ::fork();
  if (pid == 0) {
    const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    ::dup2(fd, 1);
    ::dup2(fd, 2);
    std::vector<char*> argv;
    const std::string exe = splamd().string();
    argv.push_back(const_cast<char*>(exe.c_str()));
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    ::execv(exe.c_str(), argv.data());
    ::_exit(127);
  }
  return pid;
}

/// Its exit code (128 + the signal when killed).
inline int wait_exit(pid_t pid) {
  int st = 0;
  ::waitpid(pid, &st, 0);
  return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
}

inline int run(const std::vector<std::string>& args, const std::filesystem::path& log) {
  return wait_exit(spawn(args, log));
}

inline std::string slurp(const std::filesystem::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

/// splamd with `base` and then `extra` as arguments and `--out dir/out`; its output in dir/out.log.
inline int run_with(const std::vector<std::string>& base, const std::vector<std::string>& extra,
                    const std::filesystem::path& dir, const std::string& out) {
  std::vector<std::string> a = base;
  a.insert(a.end(), extra.begin(), extra.end());
  a.push_back("--out");
  a.push_back((dir / out).string());
  return run(a, dir / (out + ".log"));
}

inline nlohmann::json summary(const std::filesystem::path& out) { return nlohmann::json::parse(slurp(out / "summary.json")); }

/// trajectory.csv's estimate columns (t, est_x, est_y, est_th), as text.
inline std::string estimate_columns(const std::filesystem::path& out) {
  std::istringstream in(slurp(out / "trajectory.csv"));
  std::string line, cols;
  while (std::getline(in, line)) {
    std::istringstream ls(line);
    std::string f;
    for (int i = 0; i < 4 && std::getline(ls, f, ','); ++i) cols += f + ",";
    cols += "\n";
  }
  return cols;
}

}  // namespace splam::test
