// The allocator settings of lprcal/memory.h, each looked at in a child
// process of its own: they are process-wide, and the other tests run under
// the default.

#include <gtest/gtest.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <cstring>

#include "lprcal/memory.h"

namespace lprcal {
namespace {

constexpr std::size_t kBlockBytes = std::size_t{48} << 20;  // above glibc's 32 MB mapping limit

long minor_faults() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return usage.ru_minflt;
}

// Allocates a block, writes every page of it, frees it; returns the page faults that took.
long faults_of_one_block() {
  const long before = minor_faults();
  char* block = static_cast<char*>(std::malloc(kBlockBytes));
  if (block == nullptr) {
    return -1;
  }
  std::memset(block, 1, kBlockBytes);
  // Keeps the compiler from dropping the unread block.
  asm volatile("" : : "r"(block) : "memory");
  std::free(block);
  return minor_faults() - before;
}

// Runs `child` in a child process and returns its exit code: 0 as expected,
// 1 not, 2 the allocator did not take the settings; -1 where it did not exit.
int run_in_child(int (*child)()) {
  std::fflush(nullptr);
  const pid_t pid = fork();
  if (pid < 0) {
    return -1;
  }
  if (pid == 0) {
    _exit(child());
  }
  int status = 0;
  if (waitpid(pid, &status, 0) != pid || !WIFEXITED(status)) {
    return -1;
  }
  return WEXITSTATUS(status);
}

int settings_child() {
  return keep_freed_memory_for_reuse() ? 0 : 2;
}

// Two blocks one after the other: the first must fault in at least half its
// pages, the second between `min_percent` and `max_percent` of them.
int two_blocks(long min_percent, long max_percent) {
  const long first = faults_of_one_block();
  const long second = faults_of_one_block();
  const long pages =
      static_cast<long>(kBlockBytes / static_cast<std::size_t>(sysconf(_SC_PAGESIZE)));
  if (first < pages / 2 || 100 * second < min_percent * pages ||
      100 * second > max_percent * pages) {
    std::fprintf(stderr, "faults: first block %ld, second %ld, of %ld pages\n", first, second,
                 pages);
    return 1;
  }
  return 0;
}

int reuse_child() {
  if (!keep_freed_memory_for_reuse()) {
    return 2;
  }
  return two_blocks(0, 5);
}

int default_child() {
  return two_blocks(50, 200);
}

int release_child() {
  if (!keep_freed_memory_for_reuse()) {
    return 2;
  }
  if (faults_of_one_block() < 0) {
    return 1;
  }
  const long long released = release_freed_memory();
  if (released < static_cast<long long>(kBlockBytes) / 2) {
    std::fprintf(stderr, "released %lld bytes of a freed %zu-byte block\n", released, kBlockBytes);
    return 1;
  }
  return 0;
}

// Under a sanitizer's allocator mallopt does nothing, and what glibc does
// by default is not what happens either.
#define SKIP_UNLESS_GLIBC_ALLOCATOR()                                                         \
  if (run_in_child(settings_child) != 0) {                                                    \
    GTEST_SKIP() << "the allocator does not take the settings (not glibc's: a sanitizer's?)"; \
  }

TEST(ProcessMemory, ByDefaultEveryLargeBlockIsFaultedInAgain) {
  SKIP_UNLESS_GLIBC_ALLOCATOR();
  // What the settings are for: without them glibc maps a block this large
  // afresh each time, so every page of it faults again.
  EXPECT_EQ(run_in_child(default_child), 0);
}

TEST(ProcessMemory, FreedBlocksAreReusedWithoutFaultingTheirPagesAgain) {
  SKIP_UNLESS_GLIBC_ALLOCATOR();
  EXPECT_EQ(run_in_child(reuse_child), 0);
}

TEST(ProcessMemory, ReleasingGivesTheFreedBlockBackToTheKernel) {
  SKIP_UNLESS_GLIBC_ALLOCATOR();
  EXPECT_EQ(run_in_child(release_child), 0);
}

}  // namespace
}  // namespace lprcal
