#include "candump.h"
#include "lprcal/drive_cycles.h"
#include "lprcal/error.h"

namespace lprcal {

Drive read_candump_drive(const std::string& path, std::uint32_t can_base_id) {
  const std::vector<CycleRecord> cycles = can::cycles_from_candump(path, can_base_id);
  if (cycles.empty()) {
    throw InputError(path, 0, "",
                     "no cycle in this log: no CYCLE_END frame with id base+1 (base id " +
                         std::to_string(can_base_id) + ")");
  }
  return drive_from_cycles(cycles, path);
}

}  // namespace lprcal
