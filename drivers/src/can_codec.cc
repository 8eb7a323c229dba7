#include "can_codec.h"

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <stdexcept>

namespace lprcal::can {
namespace {

void put_u16(std::uint8_t* p, std::uint16_t v) {
  p[0] = static_cast<std::uint8_t>(v & 0xFFU);
  p[1] = static_cast<std::uint8_t>(v >> 8);
}

void put_u32(std::uint8_t* p, std::uint32_t v) {
  for (int i = 0; i < 4; ++i) {
    p[i] = static_cast<std::uint8_t>((v >> (8 * i)) & 0xFFU);
  }
}

std::uint16_t get_u16(const std::uint8_t* p) {
  return static_cast<std::uint16_t>(p[0] | (p[1] << 8));
}

std::uint32_t get_u32(const std::uint8_t* p) {
  return static_cast<std::uint32_t>(p[0]) | (static_cast<std::uint32_t>(p[1]) << 8) |
         (static_cast<std::uint32_t>(p[2]) << 16) | (static_cast<std::uint32_t>(p[3]) << 24);
}

CanFrame make_frame(std::uint32_t base, FrameKind kind) {
  CanFrame frame;
  frame.id = base + static_cast<std::uint32_t>(kind);
  frame.len = kFrameLength;
  return frame;
}

// The frame's payload when it is a well-formed frame of `kind`, else null.
const std::uint8_t* payload(std::uint32_t base, const CanFrame& frame, FrameKind kind) {
  FrameKind actual{};
  if (classify(base, frame, &actual) != Verdict::kOurs || actual != kind) {
    return nullptr;
  }
  return frame.data;
}

bool is_protocol_offset(std::uint32_t offset) {
  switch (static_cast<FrameKind>(offset)) {
    case FrameKind::kRange:
    case FrameKind::kCycleEnd:
    case FrameKind::kTableBegin:
    case FrameKind::kTableData:
    case FrameKind::kTableCommit:
    case FrameKind::kTableAbort:
    case FrameKind::kTableRead:
    case FrameKind::kTableAck:
    case FrameKind::kUploadBegin:
    case FrameKind::kUploadData:
      return true;
  }
  return false;
}

CanFrame encode_data_like(std::uint32_t base, FrameKind kind, const TableDataFrame& f) {
  CanFrame frame = make_frame(base, kind);
  put_u16(frame.data, f.sequence);
  std::memcpy(frame.data + 2, f.bytes, kDataBytesPerFrame);
  return frame;
}

std::optional<TableDataFrame> decode_data_like(std::uint32_t base, const CanFrame& frame,
                                               FrameKind kind) {
  const std::uint8_t* p = payload(base, frame, kind);
  if (p == nullptr) {
    return std::nullopt;
  }
  TableDataFrame f;
  f.sequence = get_u16(p);
  std::memcpy(f.bytes, p + 2, kDataBytesPerFrame);
  return f;
}

std::vector<CanFrame> data_frames(std::uint32_t base, FrameKind kind,
                                  const std::vector<std::uint8_t>& bytes) {
  std::vector<CanFrame> frames;
  const std::size_t count = (bytes.size() + kDataBytesPerFrame - 1) / kDataBytesPerFrame;
  frames.reserve(count);
  for (std::size_t i = 0; i < count; ++i) {
    TableDataFrame f;
    f.sequence = static_cast<std::uint16_t>(i & 0xFFFFU);
    const std::size_t offset = i * kDataBytesPerFrame;
    const std::size_t n = std::min(kDataBytesPerFrame, bytes.size() - offset);
    std::memcpy(f.bytes, bytes.data() + offset, n);
    frames.push_back(encode_data_like(base, kind, f));
  }
  return frames;
}

}  // namespace

const char* frame_kind_name(FrameKind kind) {
  switch (kind) {
    case FrameKind::kRange:
      return "RANGE";
    case FrameKind::kCycleEnd:
      return "CYCLE_END";
    case FrameKind::kTableBegin:
      return "TABLE_BEGIN";
    case FrameKind::kTableData:
      return "TABLE_DATA";
    case FrameKind::kTableCommit:
      return "TABLE_COMMIT";
    case FrameKind::kTableAbort:
      return "TABLE_ABORT";
    case FrameKind::kTableRead:
      return "TABLE_READ";
    case FrameKind::kTableAck:
      return "TABLE_ACK";
    case FrameKind::kUploadBegin:
      return "TABLE_UPLOAD_BEGIN";
    case FrameKind::kUploadData:
      return "TABLE_UPLOAD_DATA";
  }
  return "UNKNOWN";
}

std::string base_id_problem(std::uint32_t base) {
  if (base > kMaxBaseId) {
    char text[96];
    std::snprintf(text, sizeof text,
                  "base id 0x%X leaves no room for B+0x1F in 11 bits (at most 0x%X)", base,
                  kMaxBaseId);
    return text;
  }
  return "";
}

Verdict classify(std::uint32_t base, const CanFrame& frame, FrameKind* kind) {
  if (frame.error || frame.remote || frame.extended) {
    return Verdict::kIgnored;
  }
  if (frame.id < base || frame.id - base >= kIdSpan || !is_protocol_offset(frame.id - base)) {
    return Verdict::kIgnored;
  }
  if (frame.fd || frame.len != kFrameLength) {
    return Verdict::kMalformed;
  }
  if (kind != nullptr) {
    *kind = static_cast<FrameKind>(frame.id - base);
  }
  return Verdict::kOurs;
}

CanFrame encode_range(std::uint32_t base, const RangeFrame& f) {
  if (f.range.distance_mm > kNoDistance) {
    throw std::invalid_argument("distance " + std::to_string(f.range.distance_mm) +
                                " mm does not fit the 24-bit RANGE field");
  }
  CanFrame frame = make_frame(base, FrameKind::kRange);
  frame.data[0] = f.cycle_low;
  put_u16(frame.data + 1, f.range.transponder);
  frame.data[3] = static_cast<std::uint8_t>(f.range.distance_mm & 0xFFU);
  frame.data[4] = static_cast<std::uint8_t>((f.range.distance_mm >> 8) & 0xFFU);
  frame.data[5] = static_cast<std::uint8_t>((f.range.distance_mm >> 16) & 0xFFU);
  frame.data[6] = static_cast<std::uint8_t>(f.range.level_db);
  frame.data[7] = f.range.error;
  return frame;
}

CanFrame encode_cycle_end(std::uint32_t base, const CycleEndFrame& f) {
  CanFrame frame = make_frame(base, FrameKind::kCycleEnd);
  put_u32(frame.data, f.cycle);
  frame.data[4] = f.range_count;
  frame.data[5] = f.flags;
  put_u16(frame.data + 6, f.unit_time_ms);
  return frame;
}

CanFrame encode_table_begin(std::uint32_t base, const TableBeginFrame& f) {
  CanFrame frame = make_frame(base, FrameKind::kTableBegin);
  frame.data[0] = f.transfer;
  put_u16(frame.data + 1, f.count);
  put_u32(frame.data + 3, f.crc);
  frame.data[7] = f.version;
  return frame;
}

CanFrame encode_table_data(std::uint32_t base, const TableDataFrame& f) {
  return encode_data_like(base, FrameKind::kTableData, f);
}

CanFrame encode_table_commit(std::uint32_t base, const TableCommitFrame& f) {
  CanFrame frame = make_frame(base, FrameKind::kTableCommit);
  frame.data[0] = f.transfer;
  put_u32(frame.data + 1, f.crc);
  return frame;
}

CanFrame encode_table_abort(std::uint32_t base, const TableAbortFrame& f) {
  CanFrame frame = make_frame(base, FrameKind::kTableAbort);
  frame.data[0] = f.transfer;
  return frame;
}

CanFrame encode_table_read(std::uint32_t base, const TableReadFrame& f) {
  CanFrame frame = make_frame(base, FrameKind::kTableRead);
  frame.data[0] = f.request;
  return frame;
}

CanFrame encode_table_ack(std::uint32_t base, const TableAckFrame& f) {
  CanFrame frame = make_frame(base, FrameKind::kTableAck);
  frame.data[0] = f.transfer;
  frame.data[1] = f.status;
  put_u16(frame.data + 2, f.next_sequence);
  put_u32(frame.data + 4, f.active_crc);
  return frame;
}

CanFrame encode_upload_begin(std::uint32_t base, const UploadBeginFrame& f) {
  CanFrame frame = make_frame(base, FrameKind::kUploadBegin);
  frame.data[0] = f.request;
  put_u16(frame.data + 1, f.count);
  put_u32(frame.data + 3, f.crc);
  return frame;
}

CanFrame encode_upload_data(std::uint32_t base, const TableDataFrame& f) {
  return encode_data_like(base, FrameKind::kUploadData, f);
}

std::optional<RangeFrame> decode_range(std::uint32_t base, const CanFrame& frame) {
  const std::uint8_t* p = payload(base, frame, FrameKind::kRange);
  if (p == nullptr) {
    return std::nullopt;
  }
  RangeFrame f;
  f.cycle_low = p[0];
  f.range.transponder = get_u16(p + 1);
  f.range.distance_mm = static_cast<std::uint32_t>(p[3]) | (static_cast<std::uint32_t>(p[4]) << 8) |
                        (static_cast<std::uint32_t>(p[5]) << 16);
  f.range.level_db = static_cast<std::int8_t>(p[6]);
  f.range.error = p[7];
  return f;
}

std::optional<CycleEndFrame> decode_cycle_end(std::uint32_t base, const CanFrame& frame) {
  const std::uint8_t* p = payload(base, frame, FrameKind::kCycleEnd);
  if (p == nullptr) {
    return std::nullopt;
  }
  CycleEndFrame f;
  f.cycle = get_u32(p);
  f.range_count = p[4];
  f.flags = p[5];
  f.unit_time_ms = get_u16(p + 6);
  return f;
}

std::optional<TableBeginFrame> decode_table_begin(std::uint32_t base, const CanFrame& frame) {
  const std::uint8_t* p = payload(base, frame, FrameKind::kTableBegin);
  if (p == nullptr) {
    return std::nullopt;
  }
  TableBeginFrame f;
  f.transfer = p[0];
  f.count = get_u16(p + 1);
  f.crc = get_u32(p + 3);
  f.version = p[7];
  return f;
}

std::optional<TableDataFrame> decode_table_data(std::uint32_t base, const CanFrame& frame) {
  return decode_data_like(base, frame, FrameKind::kTableData);
}

std::optional<TableCommitFrame> decode_table_commit(std::uint32_t base, const CanFrame& frame) {
  const std::uint8_t* p = payload(base, frame, FrameKind::kTableCommit);
  if (p == nullptr) {
    return std::nullopt;
  }
  TableCommitFrame f;
  f.transfer = p[0];
  f.crc = get_u32(p + 1);
  return f;
}

std::optional<TableAbortFrame> decode_table_abort(std::uint32_t base, const CanFrame& frame) {
  const std::uint8_t* p = payload(base, frame, FrameKind::kTableAbort);
  if (p == nullptr) {
    return std::nullopt;
  }
  return TableAbortFrame{p[0]};
}

std::optional<TableReadFrame> decode_table_read(std::uint32_t base, const CanFrame& frame) {
  const std::uint8_t* p = payload(base, frame, FrameKind::kTableRead);
  if (p == nullptr) {
    return std::nullopt;
  }
  return TableReadFrame{p[0]};
}

std::optional<TableAckFrame> decode_table_ack(std::uint32_t base, const CanFrame& frame) {
  const std::uint8_t* p = payload(base, frame, FrameKind::kTableAck);
  if (p == nullptr) {
    return std::nullopt;
  }
  TableAckFrame f;
  f.transfer = p[0];
  f.status = p[1];
  f.next_sequence = get_u16(p + 2);
  f.active_crc = get_u32(p + 4);
  return f;
}

std::optional<UploadBeginFrame> decode_upload_begin(std::uint32_t base, const CanFrame& frame) {
  const std::uint8_t* p = payload(base, frame, FrameKind::kUploadBegin);
  if (p == nullptr) {
    return std::nullopt;
  }
  UploadBeginFrame f;
  f.request = p[0];
  f.count = get_u16(p + 1);
  f.crc = get_u32(p + 3);
  return f;
}

std::optional<TableDataFrame> decode_upload_data(std::uint32_t base, const CanFrame& frame) {
  return decode_data_like(base, frame, FrameKind::kUploadData);
}

std::vector<CanFrame> encode_cycle(std::uint32_t base, const CycleRecord& cycle, std::uint8_t flags,
                                   std::uint16_t unit_time_ms) {
  if (cycle.ranges.size() > kMaxRangesPerCycle) {
    throw std::invalid_argument("cycle " + std::to_string(cycle.cycle) + " has " +
                                std::to_string(cycle.ranges.size()) +
                                " ranges, a CAN cycle carries at most 64");
  }
  std::vector<CanFrame> frames;
  frames.reserve(cycle.ranges.size() + 1);
  const auto low = static_cast<std::uint8_t>(cycle.cycle & 0xFFU);
  for (const RangeRecord& range : cycle.ranges) {
    frames.push_back(encode_range(base, RangeFrame{low, range}));
  }
  CycleEndFrame end;
  end.cycle = cycle.cycle;
  end.range_count = static_cast<std::uint8_t>(cycle.ranges.size());
  end.flags = flags;
  end.unit_time_ms = unit_time_ms;
  frames.push_back(encode_cycle_end(base, end));
  return frames;
}

// ---------------------------------------------------------------------------

bool CycleAssembler::feed(const CanFrame& frame, double rx_realtime_s, double rx_monotonic_s,
                          CycleRecord& out) {
  FrameKind kind{};
  switch (classify(base_, frame, &kind)) {
    case Verdict::kIgnored:
      ++stats_.ignored;
      return false;
    case Verdict::kMalformed:
      ++stats_.malformed;
      return false;
    case Verdict::kOurs:
      break;
  }
  if (kind == FrameKind::kRange) {
    // A unit sends at most 64 per cycle; more without a CYCLE_END means the
    // CYCLE_ENDs are being lost, and the oldest can never match any more.
    if (pending_.size() >= 4 * kMaxRangesPerCycle) {
      pending_.erase(pending_.begin());
      ++stats_.stray_frames;
    }
    pending_.push_back(*decode_range(base_, frame));
    return false;
  }
  if (kind != FrameKind::kCycleEnd) {
    // Table traffic on the same bus is the table socket's business.
    ++stats_.ignored;
    return false;
  }
  const CycleEndFrame end = *decode_cycle_end(base_, frame);
  const auto low = static_cast<std::uint8_t>(end.cycle & 0xFFU);

  out = CycleRecord{};
  out.cycle = end.cycle;
  out.rx_realtime_s = rx_realtime_s;
  out.rx_monotonic_s = rx_monotonic_s;
  for (const RangeFrame& r : pending_) {
    if (r.cycle_low == low && out.ranges.size() < end.range_count) {
      out.ranges.push_back(r.range);
    } else {
      ++stats_.stray_frames;
    }
  }
  pending_.clear();
  const std::size_t received = out.ranges.size();
  if (received < end.range_count) {
    out.complete = false;
    out.lost_ranges = static_cast<std::uint32_t>(end.range_count - received);
    ++stats_.incomplete_cycles;
    stats_.lost_ranges += out.lost_ranges;
  }

  if (last_cycle_.has_value()) {
    // Modular difference: 0xFFFFFFFF -> 0 is a step of one, not a gap. A
    // step of half the counter range or more is a counter that went back.
    const std::uint32_t step = end.cycle - *last_cycle_;
    if (step == 0 || step >= 0x80000000U) {
      ++stats_.unit_restarts;
    } else {
      stats_.missed_cycles += step - 1;
    }
  }
  last_cycle_ = end.cycle;
  ++stats_.cycles;
  stats_.ranges += received;
  return true;
}

void CycleAssembler::drop_pending() {
  stats_.stray_frames += pending_.size();
  pending_.clear();
}

// ---------------------------------------------------------------------------

std::size_t table_frame_count(std::size_t count) {
  return (14 * count + kDataBytesPerFrame - 1) / kDataBytesPerFrame;
}

std::vector<CanFrame> table_data_frames(std::uint32_t base, const TransponderTable& table,
                                        bool upload) {
  return data_frames(base, upload ? FrameKind::kUploadData : FrameKind::kTableData,
                     serialize_table(table));
}

bool block_ends_after(std::size_t index, std::size_t total) {
  return (index + 1) % kBlockFrames == 0 || index + 1 == total;
}

TransferPlan plan_table_transfer(std::uint32_t base, std::uint8_t transfer,
                                 const TransponderTable& table) {
  if (table.size() > 0xFFFF) {
    throw std::invalid_argument("table has " + std::to_string(table.size()) +
                                " entries, TABLE_BEGIN counts at most 65535");
  }
  TransferPlan plan;
  plan.transfer = transfer;
  plan.count = static_cast<std::uint16_t>(table.size());
  plan.crc = table_crc(table);
  plan.begin = encode_table_begin(base, TableBeginFrame{transfer, plan.count, plan.crc});
  plan.data = table_data_frames(base, table);
  plan.commit = encode_table_commit(base, TableCommitFrame{transfer, plan.crc});
  plan.abort = encode_table_abort(base, TableAbortFrame{transfer});
  return plan;
}

// ---------------------------------------------------------------------------

TableTransferReceiver::TableTransferReceiver(std::uint32_t base, CommitFn commit,
                                             ActiveCrcFn active_crc)
    : base_(base), commit_(std::move(commit)), active_crc_(std::move(active_crc)) {}

CanFrame TableTransferReceiver::ack(std::uint8_t transfer, TableStatus status, std::uint16_t next) {
  last_status_ = status;
  return encode_table_ack(
      base_, TableAckFrame{transfer, static_cast<std::uint8_t>(status), next, active_crc_()});
}

TableTransferReceiver::Reply TableTransferReceiver::handle(const CanFrame& frame) {
  Reply reply;
  FrameKind kind{};
  const Verdict verdict = classify(base_, frame, &kind);
  if (verdict == Verdict::kMalformed) {
    ++malformed_;
    return reply;
  }
  if (verdict != Verdict::kOurs) {
    return reply;
  }
  switch (kind) {
    case FrameKind::kTableBegin: {
      const TableBeginFrame begin = *decode_table_begin(base_, frame);
      staged_.reset();
      quiet_until_begin_ = false;
      last_transfer_ = begin.transfer;
      if (begin.version != kProtocolVersion) {
        quiet_until_begin_ = true;
        reply.ack = ack(begin.transfer, TableStatus::kBadTable, 0);
        break;
      }
      if (begin.count > kMaxUnitEntries) {
        quiet_until_begin_ = true;
        reply.ack = ack(begin.transfer, TableStatus::kTooLarge, 0);
        break;
      }
      Staged s;
      s.transfer = begin.transfer;
      s.count = begin.count;
      s.crc = begin.crc;
      s.frames = table_frame_count(begin.count);
      s.bytes.reserve(14 * static_cast<std::size_t>(begin.count));
      staged_ = std::move(s);
      reply.ack = ack(begin.transfer, TableStatus::kReady, 0);
      break;
    }
    case FrameKind::kTableData: {
      if (quiet_until_begin_) {
        break;
      }
      if (!staged_.has_value()) {
        quiet_until_begin_ = true;
        reply.ack = ack(last_transfer_, TableStatus::kNoTransfer, 0);
        break;
      }
      const TableDataFrame data = *decode_table_data(base_, frame);
      Staged& s = *staged_;
      const auto expected = static_cast<std::uint16_t>(s.received & 0xFFFFU);
      if (data.sequence != expected || s.received >= s.frames) {
        const std::uint8_t transfer = s.transfer;
        staged_.reset();
        quiet_until_begin_ = true;
        reply.ack = ack(transfer, TableStatus::kSequenceError, expected);
        break;
      }
      const std::size_t wanted = 14 * static_cast<std::size_t>(s.count);
      const std::size_t n = std::min(kDataBytesPerFrame, wanted - s.bytes.size());
      s.bytes.insert(s.bytes.end(), data.bytes, data.bytes + n);
      ++s.received;
      if (block_ends_after(s.received - 1, s.frames)) {
        reply.ack = ack(s.transfer, TableStatus::kBlockOk,
                        static_cast<std::uint16_t>(s.received & 0xFFFFU));
      }
      break;
    }
    case FrameKind::kTableCommit: {
      const TableCommitFrame commit = *decode_table_commit(base_, frame);
      if (!staged_.has_value() || staged_->transfer != commit.transfer) {
        reply.ack = ack(commit.transfer, TableStatus::kNoTransfer, 0);
        break;
      }
      Staged s = std::move(*staged_);
      staged_.reset();
      const auto next = static_cast<std::uint16_t>(s.received & 0xFFFFU);
      if (s.received < s.frames) {
        reply.ack = ack(s.transfer, TableStatus::kIncomplete, next);
        break;
      }
      if (commit.crc != s.crc) {
        reply.ack = ack(s.transfer, TableStatus::kBadCrc, next);
        break;
      }
      const TableStatus status = commit_(deserialize_table(s.bytes), s.count, s.crc);
      reply.ack = ack(s.transfer, status, next);
      break;
    }
    case FrameKind::kTableAbort: {
      const TableAbortFrame abort = *decode_table_abort(base_, frame);
      if (staged_.has_value() && staged_->transfer == abort.transfer) {
        staged_.reset();
      }
      reply.ack = ack(abort.transfer, TableStatus::kAborted, 0);
      break;
    }
    case FrameKind::kTableRead:
      reply.read_request = decode_table_read(base_, frame)->request;
      break;
    default:
      break;
  }
  return reply;
}

std::vector<CanFrame> upload_frames(std::uint32_t base, std::uint8_t request,
                                    const TransponderTable& active) {
  std::vector<CanFrame> frames;
  UploadBeginFrame begin;
  begin.request = request;
  begin.count = static_cast<std::uint16_t>(std::min<std::size_t>(active.size(), 0xFFFF));
  begin.crc = table_crc(active);
  frames.push_back(encode_upload_begin(base, begin));
  std::vector<CanFrame> data = table_data_frames(base, active, true);
  frames.insert(frames.end(), data.begin(), data.end());
  return frames;
}

TableUploadReceiver::State TableUploadReceiver::handle(const CanFrame& frame) {
  if (state_ == State::kDone || state_ == State::kFailed) {
    return state_;
  }
  FrameKind kind{};
  if (classify(base_, frame, &kind) != Verdict::kOurs) {
    return state_;
  }
  if (kind == FrameKind::kUploadBegin) {
    const UploadBeginFrame begin = *decode_upload_begin(base_, frame);
    if (begin.request != request_) {
      return state_;
    }
    count_ = begin.count;
    crc_ = begin.crc;
    frames_ = table_frame_count(begin.count);
    received_ = 0;
    bytes_.clear();
    bytes_.reserve(14 * static_cast<std::size_t>(count_));
    state_ = State::kReceiving;
  } else if (kind == FrameKind::kUploadData && state_ == State::kReceiving) {
    const TableDataFrame data = *decode_upload_data(base_, frame);
    const auto expected = static_cast<std::uint16_t>(received_ & 0xFFFFU);
    if (data.sequence != expected) {
      state_ = State::kFailed;
      problem_ = "upload frame " + std::to_string(data.sequence) + " where " +
                 std::to_string(expected) + " was next (a frame was lost)";
      return state_;
    }
    const std::size_t n =
        std::min(kDataBytesPerFrame, 14 * static_cast<std::size_t>(count_) - bytes_.size());
    bytes_.insert(bytes_.end(), data.bytes, data.bytes + n);
    ++received_;
  } else {
    return state_;
  }
  if (state_ == State::kReceiving && received_ == frames_) {
    table_ = deserialize_table(bytes_);
    const std::uint32_t crc = table_crc(table_);
    if (crc != crc_) {
      char text[120];
      std::snprintf(text, sizeof text,
                    "upload of %u entries has CRC 0x%08X, the unit announced 0x%08X",
                    static_cast<unsigned>(count_), crc, crc_);
      problem_ = text;
      table_.clear();
      state_ = State::kFailed;
    } else {
      state_ = State::kDone;
    }
  }
  return state_;
}

}  // namespace lprcal::can
