#pragma once
// The virtual unit's transponder table: one active table, persisted so that a
// unit killed at any moment restarts with exactly the old or the new table,
// and the commit rule both transports share (docs/protocol.md).

#include <cstdint>
#include <mutex>
#include <string>

#include "lprcal/frames.h"
#include "lprcal/table_status.h"

namespace lprcal {

class UnitTable {
 public:
  // Loads the active table from `store_path` (CSV written by this class; an
  // absent file is the empty table). Throws InputError for a corrupt file.
  explicit UnitTable(std::string store_path);

  TransponderTable active() const;
  std::uint32_t active_crc() const;
  // The commit rule: `staged` must have `claimed_count` entries, CRC
  // `claimed_crc`, and pass table_problem(). On success persists (tmp,
  // fsync, rename) and makes it active; returns kApplied. Otherwise the
  // active table is untouched and the refusal is returned.
  TableStatus commit(const TransponderTable& staged, std::size_t claimed_count,
                     std::uint32_t claimed_crc);

 private:
  std::string store_path_;
  mutable std::mutex mutex_;
  TransponderTable active_;
  std::uint32_t active_crc_ = 0;
};

// CSV form of a table: header `transponder,x_mm,y_mm,height_mm`.
std::string format_table_store(const TransponderTable& table);
TransponderTable parse_table_store(const std::string& text, const std::string& source);

}  // namespace lprcal
