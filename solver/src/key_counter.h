#pragma once

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <utility>
#include <vector>

namespace lprcal::internal {

// How often each 64-bit key was added, by open addressing. The block
// candidates count every four-transponder subset of every sampled cycle (up
// to 70 subsets in each of some 30 000 cycles on the full port), where
// std::unordered_map's hashing and node per key were 2.4 % of the whole
// solve's samples, on one thread.
class KeyCounter {
 public:
  void add(std::uint64_t key) {
    if (2 * (size_ + 1) > slots_.size()) {
      grow();
    }
    Slot& slot = find(key);
    if (slot.count == 0) {
      slot.key = key;
      ++size_;
    }
    ++slot.count;
  }
  template <typename Visit>
  void for_each(Visit visit) const {
    for (const Slot& slot : slots_) {
      if (slot.count > 0) {
        visit(slot.key, slot.count);
      }
    }
  }

 private:
  struct Slot {
    std::uint64_t key = 0;
    int count = 0;  // 0: empty
  };
  static std::size_t hash(std::uint64_t key) {
    // splitmix64's finaliser: the packed transponder indices differ in few bits.
    key ^= key >> 30;
    key *= 0xbf58476d1ce4e5b9ULL;
    key ^= key >> 27;
    key *= 0x94d049bb133111ebULL;
    key ^= key >> 31;
    return static_cast<std::size_t>(key);
  }
  Slot& find(std::uint64_t key) {
    const std::size_t mask = slots_.size() - 1;
    std::size_t i = hash(key) & mask;
    while (slots_[i].count != 0 && slots_[i].key != key) {
      i = (i + 1) & mask;
    }
    return slots_[i];
  }
  void grow() {
    std::vector<Slot> old = std::move(slots_);
    slots_.assign(std::max<std::size_t>(1024, 2 * old.size()), Slot{});
    for (const Slot& slot : old) {
      if (slot.count > 0) {
        find(slot.key) = slot;
      }
    }
  }
  std::vector<Slot> slots_;
  std::size_t size_ = 0;
};

}  // namespace lprcal::internal
