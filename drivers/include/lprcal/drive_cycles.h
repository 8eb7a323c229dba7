#pragma once
// The bridge between the solver's Drive (metres, one row per range) and what
// the bus carries (millimetres, ranges grouped by the unit's cycle counter).

#include <string>
#include <vector>

#include "lprcal/drive.h"
#include "lprcal/frames.h"

namespace lprcal {

// Groups a drive's ranges by cycle, in cycle order, ranges in file order.
// Distances are rounded to whole millimetres (the wire's resolution). The
// cycle's rx times are the drive's time_s of its first range (0 if none).
// Throws InputError(drive.source, line, field, ...) for a value the wire
// cannot carry: transponder outside 1..65534, distance above 16777.214 m,
// cycle outside 0..4294967295, error code above 255, more than 64 ranges in
// one cycle.
std::vector<CycleRecord> cycles_from_drive(const Drive& drive);

// The drive lprcal solves from recorded cycles: one row per range, range in
// metres, time_s = receive time relative to the first cycle's. Cycle numbers
// are made monotonic across counter wraps and unit restarts.
Drive drive_from_cycles(const std::vector<CycleRecord>& cycles, const std::string& source);

}  // namespace lprcal

namespace lprcal {

// A drive recorded on site with can-utils (`candump -l`/`-L`), decoded by the
// same frame decoder and cycle assembler as the live SocketCAN driver (ids
// relative to `can_base_id`). Throws InputError naming path:line for a
// malformed line, or the file if it holds no complete cycle.
Drive read_candump_drive(const std::string& path, std::uint32_t can_base_id);

}  // namespace lprcal
