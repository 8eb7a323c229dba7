#pragma once
// Commits recorded cycles to the store on a thread of its own. A commit
// waits for its fsync (synchronous = FULL), and on a busy disk that takes
// tens of milliseconds; on the event loop it would hold every control request
// and the bus for that long (docs/reliability.md, load). The loop hands the
// cycles over and goes on; the writer commits them in transactions of at most
// kMaxCyclesPerTransaction, oldest first, and keeps what the store refuses
// (a full disk) to retry, so nothing handed over is lost while it runs.

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "lprcal/transport.h"
#include "store.h"

namespace lprcal {

class CycleWriter {
 public:
  static constexpr std::size_t kMaxCyclesPerTransaction = 1000;

  // Opens its own connection to `database` (SQLite connections are not shared
  // between threads here). `retry_interval`: how soon a refused commit is
  // tried again when nothing new arrives.
  CycleWriter(const std::string& database, std::chrono::milliseconds retry_interval);
  // Stops the thread without committing further: the caller flushes first.
  ~CycleWriter();
  CycleWriter(const CycleWriter&) = delete;
  CycleWriter& operator=(const CycleWriter&) = delete;

  // The recording the next cycles belong to. Only while nothing is pending.
  void begin(std::int64_t drive_id);
  // Hands cycles (arrival order) and the cycles counted missed since the last
  // hand-over to the writer; returns at once.
  void hand_over(std::vector<CycleRecord> cycles, std::uint64_t missed_cycles);
  // Commits everything handed over before returning (one attempt: a store that
  // refuses leaves the rest pending). Returns the number still pending.
  std::size_t flush();
  // Drops everything pending (a recording that failed for good).
  void discard();

  struct Status {
    std::size_t pending_cycles = 0;  // handed over, not yet committed
    std::string store_error;         // the last refusal; empty once a commit succeeds
    std::uint64_t committed_cycles = 0;
    std::uint64_t transactions = 0;
  };
  Status status() const;

 private:
  void run();
  // Commits until nothing is pending or the store refuses; called on the writer
  // thread with `lock` held, which it releases around each transaction.
  void commit_all(std::unique_lock<std::mutex>& lock);

  std::unique_ptr<Store> store_;
  std::chrono::milliseconds retry_interval_;
  mutable std::mutex mutex_;
  std::condition_variable work_;      // the writer waits here for cycles
  std::condition_variable finished_;  // flush() waits here for a pass to end
  std::int64_t drive_id_ = 0;
  std::deque<CycleRecord> pending_;
  std::uint64_t missed_pending_ = 0;
  std::uint64_t generation_ = 0;  // counts discard(): a transaction in flight then is not erased
  std::uint64_t passes_requested_ = 0;
  std::uint64_t passes_done_ = 0;
  Status status_;  // its pending_cycles is pending_.size(), filled in by status()
  bool stopping_ = false;
  std::thread thread_;
};

}  // namespace lprcal
