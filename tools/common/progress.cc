#include "tools/common/progress.h"

#include <unistd.h>

#include <algorithm>
#include <utility>

namespace mapalign::tools {

bool StderrIsTerminal() { return isatty(STDERR_FILENO) == 1; }

Progress::Progress(std::string label, double total, std::string unit, bool enabled)
    : label_(std::move(label)),
      unit_(std::move(unit)),
      total_(total),
      enabled_(enabled && StderrIsTerminal()),
      start_(std::chrono::steady_clock::now()),
      last_draw_(start_) {}

Progress::~Progress() { Finish(); }

void Progress::Update(double done, const std::string& note) { Set(done, nullptr, note); }

void Progress::Update(double done, double total, const std::string& note) {
  Set(done, &total, note);
}

void Progress::Set(double done, const double* total, const std::string& note) {
  if (!enabled_) return;
  std::lock_guard<std::mutex> lock(mu_);
  if (finished_) return;
  if (total != nullptr) total_ = *total;
  done_ = done;
  note_ = note;
  dirty_ = true;
  const auto now = std::chrono::steady_clock::now();
  if (drawn_ && now - last_draw_ < std::chrono::milliseconds(200)) return;
  last_draw_ = now;
  DrawLocked(false);
}

void Progress::Finish() {
  if (!enabled_) return;
  std::lock_guard<std::mutex> lock(mu_);
  if (finished_) return;
  finished_ = true;
  if (!drawn_) return;
  // The last state once more when an update since the last draw was not shown; else only the end
  // of the line.
  if (dirty_) {
    DrawLocked(true);
  } else {
    std::fputc('\n', stderr);
    std::fflush(stderr);
  }
}

void Progress::DrawLocked(bool final) {
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  std::string line = label_;
  char buf[96];
  if (total_ > 0) {
    std::snprintf(buf, sizeof(buf), " %3.0f%%", 100.0 * std::min(1.0, done_ / total_));
    line += buf;
  }
  if (!note_.empty()) {
    line += " " + note_;
  } else if (s > 0 && !unit_.empty()) {
    const double rate = done_ / s;
    const char* scale = rate >= 1e6 ? "M" : rate >= 1e3 ? "k" : "";
    const double shown = rate >= 1e6 ? rate / 1e6 : rate >= 1e3 ? rate / 1e3 : rate;
    std::snprintf(buf, sizeof(buf), ", %.1f %s%s/s", shown, scale, unit_.c_str());
    line += buf;
  }
  std::snprintf(buf, sizeof(buf), " (%.1f s)", s);
  line += buf;
  // \r and erase-to-end-of-line: the line is redrawn in place.
  std::fprintf(stderr, "\r%s\033[K%s", line.c_str(), final ? "\n" : "");
  std::fflush(stderr);
  drawn_ = true;
  dirty_ = false;
}

}  // namespace mapalign::tools
