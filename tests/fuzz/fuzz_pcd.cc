// libFuzzer target: the PCD reader (our header check, then PCL's reader) on arbitrary bytes.
#include "tests/fuzz/fuzz_file_reader.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  mapalign::fuzz::LoadBytesAs(data, size, ".pcd");
  return 0;
}
