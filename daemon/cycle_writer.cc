#include "cycle_writer.h"

#include <algorithm>
#include <utility>

namespace lprcal {

CycleWriter::CycleWriter(const std::string& database, std::chrono::milliseconds retry_interval)
    : store_(std::make_unique<Store>(database)), retry_interval_(retry_interval) {
  thread_ = std::thread([this] { run(); });
}

CycleWriter::~CycleWriter() {
  {
    const std::lock_guard<std::mutex> lock(mutex_);
    stopping_ = true;
  }
  work_.notify_all();
  thread_.join();
}

void CycleWriter::begin(std::int64_t drive_id) {
  const std::lock_guard<std::mutex> lock(mutex_);
  // Cycles of one drive never go to another: record stop refuses while any
  // are pending, and a failed recording discards them.
  if (!pending_.empty()) {
    throw std::logic_error("CycleWriter::begin with cycles of drive " + std::to_string(drive_id_) +
                           " pending");
  }
  drive_id_ = drive_id;
  missed_pending_ = 0;
  status_.store_error.clear();
}

void CycleWriter::hand_over(std::vector<CycleRecord> cycles, std::uint64_t missed_cycles) {
  if (cycles.empty() && missed_cycles == 0) {
    return;
  }
  {
    const std::lock_guard<std::mutex> lock(mutex_);
    for (CycleRecord& cycle : cycles) {
      pending_.push_back(std::move(cycle));
    }
    missed_pending_ += missed_cycles;
    ++passes_requested_;
  }
  work_.notify_one();
}

std::size_t CycleWriter::flush() {
  std::unique_lock<std::mutex> lock(mutex_);
  const std::uint64_t wanted = ++passes_requested_;
  work_.notify_one();
  finished_.wait(lock, [&] { return passes_done_ >= wanted; });
  return pending_.size();
}

void CycleWriter::discard() {
  const std::lock_guard<std::mutex> lock(mutex_);
  pending_.clear();
  missed_pending_ = 0;
  ++generation_;
}

CycleWriter::Status CycleWriter::status() const {
  const std::lock_guard<std::mutex> lock(mutex_);
  Status status = status_;
  status.pending_cycles = pending_.size();
  return status;
}

void CycleWriter::run() {
  std::unique_lock<std::mutex> lock(mutex_);
  while (true) {
    const bool retrying = !status_.store_error.empty() && !pending_.empty();
    const auto asked = [&] { return stopping_ || passes_requested_ > passes_done_; };
    if (retrying) {
      work_.wait_for(lock, retry_interval_, asked);
    } else {
      work_.wait(lock, asked);
    }
    if (stopping_) {
      break;
    }
    const std::uint64_t pass = passes_requested_;
    commit_all(lock);
    passes_done_ = std::max(passes_done_, pass);
    finished_.notify_all();
  }
  // A flush that raced the stop must not wait for good.
  passes_done_ = passes_requested_;
  finished_.notify_all();
}

void CycleWriter::commit_all(std::unique_lock<std::mutex>& lock) {
  while (!pending_.empty() || missed_pending_ > 0) {
    const std::size_t n = std::min(pending_.size(), kMaxCyclesPerTransaction);
    const std::vector<CycleRecord> slice(pending_.begin(),
                                         pending_.begin() + static_cast<std::ptrdiff_t>(n));
    const std::uint64_t missed = missed_pending_;
    const std::int64_t drive_id = drive_id_;
    const std::uint64_t generation = generation_;
    lock.unlock();
    std::string error;
    try {
      store_->append_cycles(drive_id, slice, missed);
    } catch (const StoreError& e) {
      error = e.what();
    }
    lock.lock();
    if (!error.empty()) {
      // Kept, in order, for the next attempt: a full disk that is cleared loses nothing.
      status_.store_error = error;
      return;
    }
    // What discard() dropped while the lock was released is gone already.
    if (generation == generation_) {
      pending_.erase(pending_.begin(), pending_.begin() + static_cast<std::ptrdiff_t>(n));
      missed_pending_ -= missed;
    }
    status_.committed_cycles += n;
    ++status_.transactions;
    status_.store_error.clear();
  }
}

}  // namespace lprcal
