#include "lprcal/table_status.h"

#include <array>
#include <cstdio>

namespace lprcal {

const char* table_status_name(TableStatus status) {
  return table_status_name(static_cast<std::uint8_t>(status));
}

const char* table_status_name(std::uint8_t code) {
  switch (static_cast<TableStatus>(code)) {
    case TableStatus::kReady:
      return "READY";
    case TableStatus::kBlockOk:
      return "BLOCK_OK";
    case TableStatus::kApplied:
      return "APPLIED";
    case TableStatus::kAborted:
      return "ABORTED";
    case TableStatus::kBadCrc:
      return "BAD_CRC";
    case TableStatus::kSequenceError:
      return "SEQUENCE_ERROR";
    case TableStatus::kIncomplete:
      return "INCOMPLETE";
    case TableStatus::kTooLarge:
      return "TOO_LARGE";
    case TableStatus::kNoTransfer:
      return "NO_TRANSFER";
    case TableStatus::kBadTable:
      return "BAD_TABLE";
    case TableStatus::kStorageError:
      return "STORAGE_ERROR";
  }
  // One static string per possible code, so the pointer stays valid and
  // callers on different threads never share a buffer that is rewritten.
  static const std::array<std::array<char, 16>, 256> unknown = [] {
    std::array<std::array<char, 16>, 256> names{};
    for (std::size_t i = 0; i < names.size(); ++i) {
      std::snprintf(names[i].data(), names[i].size(), "UNKNOWN(0x%02X)", static_cast<unsigned>(i));
    }
    return names;
  }();
  return unknown[code].data();
}

}  // namespace lprcal
