#pragma once
// The CAN protocol of docs/protocol.md as pure functions over a plain frame
// struct: no Linux headers, no sockets, so host tests, fuzzers, the candump
// importer and both ends of the live bus share one encoder and decoder.

#include <cstddef>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "lprcal/frames.h"
#include "lprcal/table_status.h"

namespace lprcal::can {

// One frame as a bus or a log carries it. `id` holds the bare identifier (11
// or 29 bits; for an error frame the error class bits); the flags say what
// the kernel's CAN_EFF_FLAG / CAN_RTR_FLAG / CAN_ERR_FLAG and CANFD_MTU would.
struct CanFrame {
  std::uint32_t id = 0;
  std::uint8_t len = 0;
  std::uint8_t data[64] = {};
  bool fd = false;
  bool error = false;
  bool remote = false;
  bool extended = false;
};

// Identifier offsets from the base id B.
enum class FrameKind : std::uint8_t {
  kRange = 0x00,
  kCycleEnd = 0x01,
  kTableBegin = 0x10,
  kTableData = 0x11,
  kTableCommit = 0x12,
  kTableAbort = 0x13,
  kTableRead = 0x14,
  kTableAck = 0x18,
  kUploadBegin = 0x19,
  kUploadData = 0x1A,
};
const char* frame_kind_name(FrameKind kind);

inline constexpr std::uint32_t kDefaultBaseId = 0x300;
inline constexpr std::uint32_t kIdSpan = 0x20;  // B .. B+0x1F belong to the protocol
inline constexpr std::uint32_t kMaxBaseId = 0x7FF - (kIdSpan - 1);
inline constexpr std::uint8_t kFrameLength = 8;
inline constexpr std::uint8_t kProtocolVersion = 1;
inline constexpr std::size_t kMaxRangesPerCycle = 64;
inline constexpr std::size_t kDataBytesPerFrame = 6;
inline constexpr std::size_t kBlockFrames = 32;  // flow control: an ACK after every 32 data frames
inline constexpr std::size_t kMaxUnitEntries = kMaxTableEntries;

// "" when `base` leaves room for B+0x1F within 11 bits, else the reason.
std::string base_id_problem(std::uint32_t base);

// What a received frame is to this protocol.
enum class Verdict {
  kOurs,       // a protocol id with DLC 8: decode it
  kIgnored,    // another id, a remote frame or an error frame: not ours
  kMalformed,  // a protocol id that breaks the protocol (DLC not 8, CAN FD)
};
// Classifies `frame`; for kOurs sets `kind`.
Verdict classify(std::uint32_t base, const CanFrame& frame, FrameKind* kind);

struct RangeFrame {
  std::uint8_t cycle_low = 0;
  RangeRecord range;
  bool operator==(const RangeFrame&) const = default;
};
struct CycleEndFrame {
  std::uint32_t cycle = 0;
  std::uint8_t range_count = 0;
  std::uint8_t flags = 0;  // bit 0: the unit's clock is synchronised
  std::uint16_t unit_time_ms = 0;
  bool operator==(const CycleEndFrame&) const = default;
};
struct TableBeginFrame {
  std::uint8_t transfer = 0;
  std::uint16_t count = 0;
  std::uint32_t crc = 0;
  std::uint8_t version = kProtocolVersion;
  bool operator==(const TableBeginFrame&) const = default;
};
// TABLE_DATA and TABLE_UPLOAD_DATA.
struct TableDataFrame {
  std::uint16_t sequence = 0;
  std::uint8_t bytes[kDataBytesPerFrame] = {};
  bool operator==(const TableDataFrame&) const = default;
};
struct TableCommitFrame {
  std::uint8_t transfer = 0;
  std::uint32_t crc = 0;
  bool operator==(const TableCommitFrame&) const = default;
};
struct TableAbortFrame {
  std::uint8_t transfer = 0;
  bool operator==(const TableAbortFrame&) const = default;
};
struct TableReadFrame {
  std::uint8_t request = 0;
  bool operator==(const TableReadFrame&) const = default;
};
struct TableAckFrame {
  std::uint8_t transfer = 0;
  std::uint8_t status = 0;  // a TableStatus code
  std::uint16_t next_sequence = 0;
  std::uint32_t active_crc = 0;
  bool operator==(const TableAckFrame&) const = default;
};
struct UploadBeginFrame {
  std::uint8_t request = 0;
  std::uint16_t count = 0;
  std::uint32_t crc = 0;
  bool operator==(const UploadBeginFrame&) const = default;
};

// Encoders. encode_range throws std::invalid_argument for a distance above
// the u24 field (cycles_from_drive never makes one).
CanFrame encode_range(std::uint32_t base, const RangeFrame& f);
CanFrame encode_cycle_end(std::uint32_t base, const CycleEndFrame& f);
CanFrame encode_table_begin(std::uint32_t base, const TableBeginFrame& f);
CanFrame encode_table_data(std::uint32_t base, const TableDataFrame& f);
CanFrame encode_table_commit(std::uint32_t base, const TableCommitFrame& f);
CanFrame encode_table_abort(std::uint32_t base, const TableAbortFrame& f);
CanFrame encode_table_read(std::uint32_t base, const TableReadFrame& f);
CanFrame encode_table_ack(std::uint32_t base, const TableAckFrame& f);
CanFrame encode_upload_begin(std::uint32_t base, const UploadBeginFrame& f);
CanFrame encode_upload_data(std::uint32_t base, const TableDataFrame& f);

// Decoders: nullopt unless classify() says kOurs with the matching kind.
std::optional<RangeFrame> decode_range(std::uint32_t base, const CanFrame& frame);
std::optional<CycleEndFrame> decode_cycle_end(std::uint32_t base, const CanFrame& frame);
std::optional<TableBeginFrame> decode_table_begin(std::uint32_t base, const CanFrame& frame);
std::optional<TableDataFrame> decode_table_data(std::uint32_t base, const CanFrame& frame);
std::optional<TableCommitFrame> decode_table_commit(std::uint32_t base, const CanFrame& frame);
std::optional<TableAbortFrame> decode_table_abort(std::uint32_t base, const CanFrame& frame);
std::optional<TableReadFrame> decode_table_read(std::uint32_t base, const CanFrame& frame);
std::optional<TableAckFrame> decode_table_ack(std::uint32_t base, const CanFrame& frame);
std::optional<UploadBeginFrame> decode_upload_begin(std::uint32_t base, const CanFrame& frame);
std::optional<TableDataFrame> decode_upload_data(std::uint32_t base, const CanFrame& frame);

// The frames of one cycle as the unit sends them: its RANGE frames, then
// CYCLE_END. Throws std::invalid_argument for more than 64 ranges.
std::vector<CanFrame> encode_cycle(std::uint32_t base, const CycleRecord& cycle,
                                   std::uint8_t flags = 0, std::uint16_t unit_time_ms = 0);

// ---------------------------------------------------------------------------
// Receiving cycles (lprcal side; the live driver and the candump importer).

struct AssemblerStats {
  std::uint64_t cycles = 0;             // cycles delivered
  std::uint64_t ranges = 0;             // ranges delivered
  std::uint64_t missed_cycles = 0;      // counter gaps between consecutive CYCLE_ENDs
  std::uint64_t incomplete_cycles = 0;  // cycles with fewer RANGE frames than announced
  std::uint64_t lost_ranges = 0;        // the shortfall summed
  std::uint64_t stray_frames = 0;       // RANGE frames that matched no CYCLE_END
  std::uint64_t malformed = 0;          // protocol ids with a bad DLC or CAN FD
  std::uint64_t unit_restarts = 0;      // counter did not advance
  std::uint64_t ignored = 0;            // other ids, remote and error frames
};

class CycleAssembler {
 public:
  explicit CycleAssembler(std::uint32_t base) : base_(base) {}

  // Takes one received frame. Returns true when it was a CYCLE_END, with the
  // finished cycle in `out` stamped with the given receive times.
  bool feed(const CanFrame& frame, double rx_realtime_s, double rx_monotonic_s, CycleRecord& out);
  // Forgets RANGE frames waiting for their CYCLE_END (the link was lost:
  // they are counted as stray). The counter is kept so that cycles sent
  // while the link was down count as missed.
  void drop_pending();

  const AssemblerStats& stats() const { return stats_; }
  // The counter of the last CYCLE_END, if any.
  std::optional<std::uint32_t> last_cycle() const { return last_cycle_; }

 private:
  std::uint32_t base_;
  std::vector<RangeFrame> pending_;
  std::optional<std::uint32_t> last_cycle_;
  AssemblerStats stats_;
};

// ---------------------------------------------------------------------------
// Table write-back and read-back.

// Frames needed for `count` entries: ceil(14 * count / 6).
std::size_t table_frame_count(std::size_t count);
// The TABLE_DATA (or, with upload = true, TABLE_UPLOAD_DATA) frames carrying
// `table`'s canonical serialisation, sequence numbers from 0 (mod 65536).
std::vector<CanFrame> table_data_frames(std::uint32_t base, const TransponderTable& table,
                                        bool upload = false);
// True when the PC waits for a BLOCK_OK after data frame `index` (0-based)
// of `total`: after every 32nd and after the last.
bool block_ends_after(std::size_t index, std::size_t total);

// Everything the PC sends for one write, in order; the flow control between
// the data frames is the caller's (it owns the socket and the clock).
struct TransferPlan {
  std::uint8_t transfer = 0;
  std::uint16_t count = 0;
  std::uint32_t crc = 0;
  CanFrame begin;
  std::vector<CanFrame> data;
  CanFrame commit;
  CanFrame abort;
};
// Throws std::invalid_argument when the table has more entries than a u16 counts.
TransferPlan plan_table_transfer(std::uint32_t base, std::uint8_t transfer,
                                 const TransponderTable& table);

// The unit's side of a write: a state machine fed with PC -> unit frames.
// The commit rule itself is the unit's (UnitTable::commit), passed in, so
// this library does not depend on the virtual unit.
class TableTransferReceiver {
 public:
  using CommitFn = std::function<TableStatus(const TransponderTable& staged,
                                             std::size_t claimed_count, std::uint32_t claimed_crc)>;
  using ActiveCrcFn = std::function<std::uint32_t()>;

  TableTransferReceiver(std::uint32_t base, CommitFn commit, ActiveCrcFn active_crc);

  // What one frame asks of the unit.
  struct Reply {
    std::optional<CanFrame> ack;               // TABLE_ACK to send
    std::optional<std::uint8_t> read_request;  // TABLE_READ: upload the active table
  };
  // Handles one frame from the bus; frames of other kinds are ignored.
  Reply handle(const CanFrame& frame);

  bool staged() const { return staged_.has_value(); }
  std::uint64_t malformed() const { return malformed_; }
  // The status of the last ACK sent (for logs and tests).
  std::optional<TableStatus> last_status() const { return last_status_; }

 private:
  struct Staged {
    std::uint8_t transfer = 0;
    std::uint16_t count = 0;
    std::uint32_t crc = 0;
    std::size_t frames = 0;
    std::size_t received = 0;
    std::vector<std::uint8_t> bytes;
  };
  CanFrame ack(std::uint8_t transfer, TableStatus status, std::uint16_t next);

  std::uint32_t base_;
  CommitFn commit_;
  ActiveCrcFn active_crc_;
  std::optional<Staged> staged_;
  // After a transfer was dropped (or data came for none), the rest of its
  // data frames are ignored until the next BEGIN: one answer per problem.
  bool quiet_until_begin_ = false;
  std::uint8_t last_transfer_ = 0;
  std::uint64_t malformed_ = 0;
  std::optional<TableStatus> last_status_;
};

// The frames the unit sends for TABLE_READ: TABLE_UPLOAD_BEGIN, then the
// active table's TABLE_UPLOAD_DATA frames.
std::vector<CanFrame> upload_frames(std::uint32_t base, std::uint8_t request,
                                    const TransponderTable& active);

// The PC's side of a read-back, fed with TABLE_UPLOAD_* frames.
class TableUploadReceiver {
 public:
  TableUploadReceiver(std::uint32_t base, std::uint8_t request) : base_(base), request_(request) {}

  enum class State { kWaitingBegin, kReceiving, kDone, kFailed };
  // Returns the state after this frame; other frames leave it unchanged.
  State handle(const CanFrame& frame);
  State state() const { return state_; }
  // kDone: the table read back (its CRC matched the announced one).
  const TransponderTable& table() const { return table_; }
  std::uint32_t announced_crc() const { return crc_; }
  // kFailed: why, one line.
  const std::string& problem() const { return problem_; }

 private:
  std::uint32_t base_;
  std::uint8_t request_;
  State state_ = State::kWaitingBegin;
  std::uint16_t count_ = 0;
  std::uint32_t crc_ = 0;
  std::size_t frames_ = 0;
  std::size_t received_ = 0;
  std::vector<std::uint8_t> bytes_;
  TransponderTable table_;
  std::string problem_;
};

}  // namespace lprcal::can
