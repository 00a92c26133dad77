// Helpers shared by the pipeline's stages (internal to core/pipeline).
#pragma once

#include <chrono>
#include <functional>

#include "absl/status/status.h"

namespace mapalign::internal {

/// Milliseconds since t0 on the steady clock.
inline double MsSince(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

/// The caller's between-stages check, or OK when there is none.
inline absl::Status CheckContinue(const std::function<absl::Status()>& check) {
  return check ? check() : absl::OkStatus();
}

}  // namespace mapalign::internal
