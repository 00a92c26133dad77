// libFuzzer target: the LAS reader on arbitrary bytes (in memory). Any status is fine; a crash,
// a sanitizer report or an out-of-memory is a bug.
#include <cstddef>
#include <cstdint>

#include "core/cloud/las_reader.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  auto points = mapalign::ParseLas(data, size);
  if (points.ok()) {
    // Touch every point so a wrong size shows up under ASan.
    double sum = 0;
    for (const auto& p : points->xyz) sum += p.x();
    for (auto c : points->classification) sum += c;
    (void)sum;
  }
  return 0;
}
