// libFuzzer target: the PLY reader (PCL's, then our field extraction) on arbitrary bytes.
#include "tests/fuzz/fuzz_file_reader.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  mapalign::fuzz::LoadBytesAs(data, size, ".ply");
  return 0;
}
