// Tests of core/util/file.h: an atomic write replaces the file whole and leaves no temporary, and
// the sweep of stale temporaries removes those of dead writers (and this process's) only.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>

#include "core/util/file.h"

namespace mapalign {
namespace {

namespace fs = std::filesystem;

std::string Read(const fs::path& p) {
  std::ifstream f(p);
  return std::string(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
}

void Touch(const fs::path& p) { std::ofstream(p) << "partial"; }

// A fresh, empty folder under the test's temporary directory.
fs::path FreshDir(const std::string& name) {
  const fs::path dir = fs::path(::testing::TempDir()) / (name + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

// The PID of a process that has exited and been reaped.
pid_t DeadPid() {
  const pid_t child = ::fork();
  if (child == 0) ::_exit(0);
  int status = 0;
  ::waitpid(child, &status, 0);
  return child;
}

TEST(AtomicFileTest, ReplacesTheFileWholeAndLeavesNoTemporary) {
  const fs::path dir = FreshDir("atomic_file_");
  const fs::path path = dir / "entry.bin";
  ASSERT_TRUE(WriteFileAtomically(path.string(), "first").ok());
  ASSERT_TRUE(WriteFileAtomically(path.string(), std::string(100000, 'x')).ok());
  EXPECT_EQ(Read(path), std::string(100000, 'x'));
  EXPECT_EQ(std::distance(fs::directory_iterator(dir), fs::directory_iterator()), 1);
  // A folder that does not exist: INTERNAL, with the path in the message.
  const absl::Status st = WriteFileAtomically((dir / "no" / "such").string(), "x");
  EXPECT_EQ(st.code(), absl::StatusCode::kInternal);
  EXPECT_NE(st.message().find("no/such"), std::string::npos) << st;
  fs::remove_all(dir);
}

TEST(AtomicFileTest, RemovesOnlyTheTemporariesOfWritersThatAreGone) {
  const fs::path dir = FreshDir("stale_tmp_");
  const std::string dead = std::to_string(DeadPid());
  Touch(dir / ("a.mapidx.tmp." + dead));                      // a killed writer's
  Touch(dir / ("b.fmap.tmp." + std::to_string(::getpid())));  // this process's, not writing
  Touch(dir / "c.mapidx.tmp.1");                              // a live process's (init)
  Touch(dir / "d.mapidx");                                    // a finished entry
  Touch(dir / "e.tmp.notapid");                               // not a temporary's name
  fs::create_directories(dir / "sub");
  Touch(dir / "sub" / ("f.tmp." + dead));  // subfolders are not swept
  auto removed = RemoveStaleTemporaries(dir.string());
  ASSERT_TRUE(removed.ok()) << removed.status();
  EXPECT_EQ(*removed, 2);
  EXPECT_FALSE(fs::exists(dir / ("a.mapidx.tmp." + dead)));
  EXPECT_FALSE(fs::exists(dir / ("b.fmap.tmp." + std::to_string(::getpid()))));
  EXPECT_TRUE(fs::exists(dir / "c.mapidx.tmp.1"));
  EXPECT_TRUE(fs::exists(dir / "d.mapidx"));
  EXPECT_TRUE(fs::exists(dir / "e.tmp.notapid"));
  EXPECT_TRUE(fs::exists(dir / "sub" / ("f.tmp." + dead)));
  // A folder that does not exist has none; one that is a file cannot be listed.
  auto none = RemoveStaleTemporaries((dir / "missing").string());
  ASSERT_TRUE(none.ok());
  EXPECT_EQ(*none, 0);
  EXPECT_EQ(RemoveStaleTemporaries((dir / "d.mapidx").string()).status().code(),
            absl::StatusCode::kInternal);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace mapalign
