#pragma once
// The process's allocator, set for large solves. Process-wide, so only a
// program's main() calls these; the library itself never does.
//
// glibc maps every block above 32 MB afresh from the kernel and unmaps it on
// free, and gives the top of its heap back beyond a small threshold. A solve
// of a large site allocates and frees blocks of that size dozens of times (one
// refinement's per-range blocks are 39 MB on the full port), and each time
// every page is faulted in and zeroed again: on the full port that was a
// seventh of the solve's wall time, on the 10^6-cycle terminal a quarter.

namespace lprcal {

// Freed memory stays with the process for the next allocation: no mapping
// per block, no trimming of the heap. Returns false where the allocator does
// not take the settings (not glibc's: a sanitizer's, say).
bool keep_freed_memory_for_reuse();

// Gives the freed memory back to the kernel, after a solve in a process that
// lives on (the daemon between calibrations). Returns the bytes the
// process's resident set shrank by, as far as it can tell; 0 where not known.
long long release_freed_memory();

}  // namespace lprcal
