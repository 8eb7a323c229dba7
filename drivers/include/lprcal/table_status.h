#pragma once
// The unit's answer to a table write step: CAN TABLE_ACK byte 1 and Modbus
// holding register 1004 carry the same codes (docs/protocol.md). Both sides
// need the names: the unit to log, the PC to report a refusal.

#include <cstdint>

namespace lprcal {

enum class TableStatus : std::uint8_t {
  kReady = 0,
  kBlockOk = 1,
  kApplied = 2,
  kAborted = 3,
  kBadCrc = 16,
  kSequenceError = 17,
  kIncomplete = 18,
  kTooLarge = 19,
  kNoTransfer = 20,
  kBadTable = 21,
  kStorageError = 22,
};

// "READY", "BAD_CRC", ... as in docs/protocol.md.
const char* table_status_name(TableStatus status);
// The same for a code off the wire; "UNKNOWN(0x..)" for a code not in the protocol.
const char* table_status_name(std::uint8_t code);

}  // namespace lprcal
