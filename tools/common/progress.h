// A one-line progress report of long work on stderr: label, percent, rate and elapsed time,
// redrawn in place at most every 200 ms. Silent unless stderr is a terminal (so logs and pipes
// stay clean) and not turned off (--quiet).
#pragma once

#include <chrono>
#include <cstdio>
#include <mutex>
#include <string>

namespace mapalign::tools {

/// True when stderr is a terminal.
bool StderrIsTerminal();

class Progress {
 public:
  /// `total` units of work (0: unknown, no percent); `unit` names them in the rate ("points");
  /// `enabled` false (or stderr not a terminal): every call does nothing.
  Progress(std::string label, double total, std::string unit, bool enabled = true);
  ~Progress();
  Progress(const Progress&) = delete;
  Progress& operator=(const Progress&) = delete;

  /// `done` units so far (thread-safe); `note` (optional) replaces the rate, e.g. a state.
  void Update(double done, const std::string& note = "");
  /// As Update, with the total work now `total` (known only as the work goes).
  void Update(double done, double total, const std::string& note);
  /// Draws the last state and ends the line (also done by the destructor).
  void Finish();
  bool enabled() const { return enabled_; }

 private:
  /// Both Updates: `total` null keeps the total.
  void Set(double done, const double* total, const std::string& note);
  void DrawLocked(bool final);

  std::string label_, unit_, note_;
  double total_ = 0.0, done_ = 0.0;
  bool enabled_ = false, drawn_ = false, finished_ = false;
  bool dirty_ = false;  ///< updated since the last draw
  std::chrono::steady_clock::time_point start_, last_draw_;
  std::mutex mu_;
};

}  // namespace mapalign::tools
