#pragma once
// candump logs (can-utils `candump -l` files and `candump -L` output): a
// drive recorded on site is imported through the same decoder and cycle
// assembler as the live bus (docs/protocol.md, "candump logs").

#include <cstdint>
#include <fstream>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "can_codec.h"
#include "lprcal/frames.h"

namespace lprcal::can {

// One line of a log: `(1700000000.123456) can0 300#0105000A8C00C400`.
struct CandumpRecord {
  double time_s = 0.0;  // the log's timestamp (the recorder's CLOCK_REALTIME)
  std::string interface;
  CanFrame frame;
  int line = 0;
};

// Parses one line. Returns nullopt for a blank line; throws InputError(source,
// line, field, problem) naming the field ('timestamp', 'interface', 'frame')
// for anything else candump does not write.
std::optional<CandumpRecord> parse_candump_line(std::string_view text, const std::string& source,
                                                int line);

// Reads a log line by line, so a log of any length is replayed in constant memory.
class CandumpReader {
 public:
  // Throws InputError(path, 0, "", strerror) when the file cannot be opened.
  explicit CandumpReader(const std::string& path);
  // The next frame; false at the end of the file. Throws InputError for a malformed line.
  bool next(CandumpRecord& out);
  const std::string& path() const { return path_; }

 private:
  std::string path_;
  std::ifstream in_;
  int line_ = 0;
};

struct CandumpStats {
  std::uint64_t lines = 0;          // frame lines read (blank lines not counted)
  std::uint64_t fd_frames = 0;      // CAN FD frames: not part of the protocol, skipped
  std::uint64_t error_frames = 0;   // error frames: skipped
  std::uint64_t remote_frames = 0;  // remote frames: skipped
  AssemblerStats assembler;         // everything else went through the cycle assembler
};

// Turns log records into cycles, stamping each cycle with the timestamp of
// its CYCLE_END line (as rx_realtime_s and rx_monotonic_s: a log has one clock).
class CandumpDecoder {
 public:
  explicit CandumpDecoder(std::uint32_t base) : assembler_(base) {}
  bool feed(const CandumpRecord& record, CycleRecord& out);
  CandumpStats stats() const;

 private:
  CycleAssembler assembler_;
  CandumpStats stats_;
};

// The whole log at once. Throws InputError for a file that cannot be read or
// a malformed line.
std::vector<CycleRecord> cycles_from_candump(const std::string& path, std::uint32_t base,
                                             CandumpStats* stats = nullptr);
std::vector<CycleRecord> cycles_from_candump_text(const std::string& text,
                                                  const std::string& source, std::uint32_t base,
                                                  CandumpStats* stats = nullptr);

// One line in candump's log format (no line end). Throws std::invalid_argument
// for a negative time.
std::string format_candump_line(double time_s, const std::string& interface, const CanFrame& frame);
// The log a unit sending `cycles` would leave: each cycle's RANGE frames and
// CYCLE_END at the cycle's rx_realtime_s + time_offset_s.
std::string format_candump(const std::vector<CycleRecord>& cycles, std::uint32_t base,
                           const std::string& interface, double time_offset_s = 0.0);

}  // namespace lprcal::can
