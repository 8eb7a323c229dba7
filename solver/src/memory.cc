#include "lprcal/memory.h"

#include <unistd.h>

#include <cstdio>

#if defined(__GLIBC__)
#include <malloc.h>
#endif

namespace lprcal {

namespace {

// Resident bytes from /proc/self/statm; -1 where it cannot be read.
long long resident_bytes() {
  std::FILE* file = std::fopen("/proc/self/statm", "r");
  if (file == nullptr) {
    return -1;
  }
  long long size_pages = 0;
  long long resident_pages = 0;
  const int read = std::fscanf(file, "%lld %lld", &size_pages, &resident_pages);
  std::fclose(file);
  if (read != 2) {
    return -1;
  }
  return resident_pages * static_cast<long long>(sysconf(_SC_PAGESIZE));
}

}  // namespace

bool keep_freed_memory_for_reuse() {
#if defined(__GLIBC__)
  // Blocks come from the heap, and the heap is not trimmed. A thread's arena
  // still maps a block larger than its 64 MB heaps: nothing else can hold it.
  constexpr int kNeverTrim = 2147483647;  // bytes free at the heap's top: the largest int
  return mallopt(M_MMAP_MAX, 0) == 1 && mallopt(M_TRIM_THRESHOLD, kNeverTrim) == 1;
#else
  return false;
#endif
}

long long release_freed_memory() {
#if defined(__GLIBC__)
  const long long before = resident_bytes();
  malloc_trim(0);
  const long long after = resident_bytes();
  return before >= 0 && after >= 0 && before > after ? before - after : 0;
#else
  return 0;
#endif
}

}  // namespace lprcal
