// Helpers of the end-to-end tests: run a command, and a real mapalign-server child process on
// loopback. Needs MAPALIGN_SERVER_PATH (tests/CMakeLists.txt defines it for service/e2e tests).
#pragma once

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <thread>
#include <vector>

#include "tests/test_paths.h"

namespace mapalign::e2e {

/// What a child command printed and how it exited.
struct CommandRun {
  int exit_code = -1;
  std::string out;
  std::string err;
};

/// Runs `cmd` through the shell, stdout captured, stderr into err_path (then read back).
inline CommandRun RunCommand(const std::string& cmd, const std::string& err_path) {
  CommandRun r;
  FILE* p = popen((cmd + " 2>" + err_path).c_str(), "r");
  if (p == nullptr) return r;
  char buf[4096];
  std::size_t n;
  while ((n = fread(buf, 1, sizeof(buf), p)) > 0) r.out.append(buf, n);
  const int status = pclose(p);
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  std::ifstream e(err_path);
  r.err.assign(std::istreambuf_iterator<char>(e), std::istreambuf_iterator<char>());
  return r;
}

// A mapalign-server child on 127.0.0.1 (port 0: the kernel picks), stopped with SIGTERM (or any
// signal: Signal).
// Plaintext without tokens: loopback only, which is what --insecure is for.
class ServerProcess {
 public:
  ServerProcess(const std::string& dir, const std::vector<std::string>& args) {
    port_file_ = dir + "/port";
    std::filesystem::remove(port_file_);
    log_ = dir + "/server.log";
    std::vector<std::string> argv = {MAPALIGN_SERVER_PATH, "--listen", "127.0.0.1:0",
                                     "--port-file",        port_file_, "--insecure"};
    argv.insert(argv.end(), args.begin(), args.end());
    pid_ = fork();
    if (pid_ == 0) {
      FILE* f = std::freopen(log_.c_str(), "a", stderr);
      (void)f;
      std::vector<char*> cargv;
      for (auto& a : argv) cargv.push_back(a.data());
      cargv.push_back(nullptr);
      execv(cargv[0], cargv.data());
      _exit(127);
    }
  }
  ~ServerProcess() {
    if (pid_ > 0) Stop();
  }

  int WaitForPort() {
    for (int i = 0; i < 3000; ++i) {
      std::ifstream f(port_file_);
      int port = 0;
      if (f >> port && port > 0) return port;
      int status = 0;
      if (waitpid(pid_, &status, WNOHANG) == pid_) {
        pid_ = -1;
        return 0;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return 0;
  }

  // True while the process has not exited.
  bool Alive() {
    if (pid_ <= 0) return false;
    int status = 0;
    if (waitpid(pid_, &status, WNOHANG) == pid_) {
      pid_ = -1;
      return false;
    }
    return true;
  }

  // A field of /proc/PID/status in kB (VmRSS, VmHWM), -1 when unreadable.
  long StatusKb(const std::string& field) const {
    std::ifstream f("/proc/" + std::to_string(pid_) + "/status");
    std::string line;
    while (std::getline(f, line)) {
      if (line.rfind(field + ":", 0) == 0) return std::stol(line.substr(field.size() + 1));
    }
    return -1;
  }

  // Waits up to `limit` for the process to exit by itself and reaps it: its exit code, -1 when a
  // signal killed it, -2 when it still ran at the limit (then it is killed with SIGKILL).
  int WaitForExit(std::chrono::milliseconds limit) {
    if (pid_ <= 0) return -1;
    const auto until = std::chrono::steady_clock::now() + limit;
    int status = 0;
    while (waitpid(pid_, &status, WNOHANG) != pid_) {
      if (std::chrono::steady_clock::now() > until) {
        Signal(SIGKILL);
        return -2;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    pid_ = -1;
    return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  }

  // Sends SIGTERM and reaps: the exit code, or -1 when killed by a signal.
  int Stop() { return Signal(SIGTERM); }

  // Stops every thread of the process (SIGSTOP) and waits until it is stopped: true then, false
  // when it had exited. What it was doing can then be read from outside, frozen at that point.
  bool Freeze() {
    if (pid_ <= 0) return false;
    kill(pid_, SIGSTOP);
    int status = 0;
    if (waitpid(pid_, &status, WUNTRACED) != pid_) return false;
    if (WIFSTOPPED(status)) return true;
    pid_ = -1;
    return false;
  }

  // Lets a frozen process go on (SIGCONT).
  void Resume() {
    if (pid_ > 0) kill(pid_, SIGCONT);
  }

  // Sends `sig` and reaps: the exit code, or -1 when killed by a signal (or already gone).
  int Signal(int sig) {
    if (pid_ <= 0) return -1;
    kill(pid_, sig);
    int status = 0;
    waitpid(pid_, &status, 0);
    pid_ = -1;
    return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  }

  std::string Log() const {
    std::ifstream e(log_);
    return std::string(std::istreambuf_iterator<char>(e), std::istreambuf_iterator<char>());
  }

 private:
  std::string port_file_, log_;
  pid_t pid_ = -1;
};

}  // namespace mapalign::e2e
