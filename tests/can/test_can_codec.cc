// The CAN protocol of docs/protocol.md as pure functions: frame layouts,
// cycle assembly and the table transfer, with no bus involved.

#include <gtest/gtest.h>

#include <cstring>
#include <deque>

#include "can_codec.h"

namespace lprcal::can {
namespace {

constexpr std::uint32_t kBase = 0x300;

CycleRecord make_cycle(std::uint32_t counter, int ranges) {
  CycleRecord cycle;
  cycle.cycle = counter;
  for (int i = 0; i < ranges; ++i) {
    RangeRecord r;
    r.transponder = static_cast<std::uint16_t>(10 + i);
    r.distance_mm = 12345U + static_cast<std::uint32_t>(i) * 1000U;
    r.level_db = static_cast<std::int8_t>(-50 - i);
    r.error = 0;
    cycle.ranges.push_back(r);
  }
  return cycle;
}

TransponderTable make_table(std::size_t n) {
  TransponderTable table;
  for (std::size_t i = 0; i < n; ++i) {
    TableEntry e;
    e.transponder = static_cast<std::uint16_t>(i + 1);
    e.x_mm = static_cast<std::int32_t>(i * 1000) - 50000;
    e.y_mm = -static_cast<std::int32_t>(i * 37);
    e.height_mm = 11000 + static_cast<std::int32_t>(i);
    table.push_back(e);
  }
  return table;
}

// Feeds frames and collects the cycles that come out.
std::vector<CycleRecord> assemble(CycleAssembler& assembler, const std::vector<CanFrame>& frames) {
  std::vector<CycleRecord> out;
  CycleRecord cycle;
  for (const CanFrame& frame : frames) {
    if (assembler.feed(frame, 1.0, 2.0, cycle)) {
      out.push_back(cycle);
    }
  }
  return out;
}

std::vector<CanFrame> frames_of(const std::vector<CycleRecord>& cycles) {
  std::vector<CanFrame> frames;
  for (const CycleRecord& c : cycles) {
    std::vector<CanFrame> f = encode_cycle(kBase, c);
    frames.insert(frames.end(), f.begin(), f.end());
  }
  return frames;
}

TEST(CanFrames, RangeLayoutIsLittleEndianAsDocumented) {
  RangeFrame f;
  f.cycle_low = 0x05;
  f.range.transponder = 0x0A01;
  f.range.distance_mm = 0x00C48C;
  f.range.level_db = -61;
  f.range.error = 0x02;
  const CanFrame frame = encode_range(kBase, f);
  EXPECT_EQ(frame.id, 0x300U);
  EXPECT_EQ(frame.len, 8);
  const std::uint8_t expected[8] = {0x05, 0x01, 0x0A, 0x8C, 0xC4, 0x00, 0xC3, 0x02};
  EXPECT_EQ(std::memcmp(frame.data, expected, 8), 0);
  EXPECT_EQ(decode_range(kBase, frame), f);
}

TEST(CanFrames, RangeExtremes) {
  RangeFrame f;
  f.cycle_low = 0xFF;
  f.range.transponder = 65534;
  f.range.distance_mm = kNoDistance;
  f.range.level_db = kLevelNotReported;
  f.range.error = 0x05;
  EXPECT_EQ(decode_range(kBase, encode_range(kBase, f)), f);
  f.range.distance_mm = kNoDistance + 1;
  EXPECT_THROW(encode_range(kBase, f), std::invalid_argument);
}

TEST(CanFrames, EveryFrameRoundTrips) {
  const CycleEndFrame end{0xDEADBEEF, 17, 0x01, 0xBEEF};
  EXPECT_EQ(encode_cycle_end(kBase, end).id, 0x301U);
  EXPECT_EQ(decode_cycle_end(kBase, encode_cycle_end(kBase, end)), end);

  const TableBeginFrame begin{0x42, 4096, 0x12345678, 1};
  const CanFrame begin_frame = encode_table_begin(kBase, begin);
  EXPECT_EQ(begin_frame.id, 0x310U);
  const std::uint8_t begin_bytes[8] = {0x42, 0x00, 0x10, 0x78, 0x56, 0x34, 0x12, 0x01};
  EXPECT_EQ(std::memcmp(begin_frame.data, begin_bytes, 8), 0);
  EXPECT_EQ(decode_table_begin(kBase, begin_frame), begin);

  TableDataFrame data;
  data.sequence = 0xABCD;
  for (std::uint8_t i = 0; i < 6; ++i) {
    data.bytes[i] = static_cast<std::uint8_t>(0xF0 + i);
  }
  EXPECT_EQ(encode_table_data(kBase, data).id, 0x311U);
  EXPECT_EQ(decode_table_data(kBase, encode_table_data(kBase, data)), data);
  EXPECT_EQ(encode_upload_data(kBase, data).id, 0x31AU);
  EXPECT_EQ(decode_upload_data(kBase, encode_upload_data(kBase, data)), data);
  // The two data kinds are not interchangeable.
  EXPECT_FALSE(decode_upload_data(kBase, encode_table_data(kBase, data)).has_value());

  const TableCommitFrame commit{7, 0xCAFEBABE};
  EXPECT_EQ(encode_table_commit(kBase, commit).id, 0x312U);
  EXPECT_EQ(decode_table_commit(kBase, encode_table_commit(kBase, commit)), commit);

  const TableAbortFrame abort{9};
  EXPECT_EQ(encode_table_abort(kBase, abort).id, 0x313U);
  EXPECT_EQ(decode_table_abort(kBase, encode_table_abort(kBase, abort)), abort);

  const TableReadFrame read{11};
  EXPECT_EQ(encode_table_read(kBase, read).id, 0x314U);
  EXPECT_EQ(decode_table_read(kBase, encode_table_read(kBase, read)), read);

  const TableAckFrame ack{3, 16, 0x0102, 0x0A0B0C0D};
  const CanFrame ack_frame = encode_table_ack(kBase, ack);
  EXPECT_EQ(ack_frame.id, 0x318U);
  const std::uint8_t ack_bytes[8] = {0x03, 0x10, 0x02, 0x01, 0x0D, 0x0C, 0x0B, 0x0A};
  EXPECT_EQ(std::memcmp(ack_frame.data, ack_bytes, 8), 0);
  EXPECT_EQ(decode_table_ack(kBase, ack_frame), ack);

  const UploadBeginFrame upload{5, 30, 0x11223344};
  EXPECT_EQ(encode_upload_begin(kBase, upload).id, 0x319U);
  EXPECT_EQ(decode_upload_begin(kBase, encode_upload_begin(kBase, upload)), upload);
}

TEST(CanFrames, OtherBaseIdsShiftEveryIdentifier) {
  const std::uint32_t base = kMaxBaseId;
  EXPECT_EQ(base_id_problem(base), "");
  EXPECT_NE(base_id_problem(base + 1), "");
  const CanFrame frame = encode_table_ack(base, TableAckFrame{});
  EXPECT_EQ(frame.id, 0x7F8U);
  EXPECT_TRUE(decode_table_ack(base, frame).has_value());
  EXPECT_FALSE(decode_table_ack(kBase, frame).has_value());
}

TEST(CanFrames, ClassifyIgnoresForeignAndRejectsBadLength) {
  CanFrame frame = encode_cycle_end(kBase, CycleEndFrame{});
  FrameKind kind{};
  EXPECT_EQ(classify(kBase, frame, &kind), Verdict::kOurs);
  EXPECT_EQ(kind, FrameKind::kCycleEnd);

  CanFrame other = frame;
  other.id = 0x123;
  EXPECT_EQ(classify(kBase, other, nullptr), Verdict::kIgnored);
  other.id = kBase + 0x05;  // inside the span but no protocol frame
  EXPECT_EQ(classify(kBase, other, nullptr), Verdict::kIgnored);

  CanFrame remote = frame;
  remote.remote = true;
  EXPECT_EQ(classify(kBase, remote, nullptr), Verdict::kIgnored);
  CanFrame error = frame;
  error.error = true;
  EXPECT_EQ(classify(kBase, error, nullptr), Verdict::kIgnored);
  CanFrame extended = frame;
  extended.extended = true;
  EXPECT_EQ(classify(kBase, extended, nullptr), Verdict::kIgnored);

  CanFrame short_frame = frame;
  short_frame.len = 7;
  EXPECT_EQ(classify(kBase, short_frame, nullptr), Verdict::kMalformed);
  EXPECT_FALSE(decode_cycle_end(kBase, short_frame).has_value());
  CanFrame fd = frame;
  fd.fd = true;
  EXPECT_EQ(classify(kBase, fd, nullptr), Verdict::kMalformed);
}

TEST(CanFrames, EncodeCycleSendsRangesThenCycleEnd) {
  const CycleRecord cycle = make_cycle(0x1234, 3);
  const std::vector<CanFrame> frames = encode_cycle(kBase, cycle, 1, 777);
  ASSERT_EQ(frames.size(), 4U);
  for (int i = 0; i < 3; ++i) {
    const std::optional<RangeFrame> r = decode_range(kBase, frames[i]);
    ASSERT_TRUE(r.has_value());
    EXPECT_EQ(r->cycle_low, 0x34);
    EXPECT_EQ(r->range, cycle.ranges[i]);
  }
  EXPECT_EQ(decode_cycle_end(kBase, frames[3]), (CycleEndFrame{0x1234, 3, 1, 777}));
  EXPECT_THROW(encode_cycle(kBase, make_cycle(1, 65)), std::invalid_argument);
  EXPECT_EQ(encode_cycle(kBase, make_cycle(1, 64)).size(), 65U);
}

// ---------------------------------------------------------------------------

TEST(CycleAssembler, CompleteCyclesComeOutIdentical) {
  std::vector<CycleRecord> sent;
  for (std::uint32_t c = 1; c <= 300; ++c) {
    sent.push_back(make_cycle(c, static_cast<int>(c % 9)));
  }
  CycleAssembler assembler(kBase);
  const std::vector<CycleRecord> got = assemble(assembler, frames_of(sent));
  ASSERT_EQ(got.size(), sent.size());
  for (std::size_t i = 0; i < got.size(); ++i) {
    EXPECT_EQ(got[i].cycle, sent[i].cycle);
    EXPECT_EQ(got[i].ranges, sent[i].ranges);
    EXPECT_TRUE(got[i].complete);
    EXPECT_EQ(got[i].lost_ranges, 0U);
    EXPECT_EQ(got[i].rx_realtime_s, 1.0);
    EXPECT_EQ(got[i].rx_monotonic_s, 2.0);
  }
  const AssemblerStats& s = assembler.stats();
  EXPECT_EQ(s.cycles, 300U);
  EXPECT_EQ(s.missed_cycles, 0U);
  EXPECT_EQ(s.incomplete_cycles, 0U);
  EXPECT_EQ(s.stray_frames, 0U);
  EXPECT_EQ(s.unit_restarts, 0U);
}

TEST(CycleAssembler, LostRangeFramesMakeAnIncompleteCycle) {
  std::vector<CanFrame> frames = encode_cycle(kBase, make_cycle(7, 5));
  frames.erase(frames.begin() + 1);
  frames.erase(frames.begin() + 2);
  CycleAssembler assembler(kBase);
  const std::vector<CycleRecord> got = assemble(assembler, frames);
  ASSERT_EQ(got.size(), 1U);
  EXPECT_FALSE(got[0].complete);
  EXPECT_EQ(got[0].lost_ranges, 2U);
  ASSERT_EQ(got[0].ranges.size(), 3U);
  EXPECT_EQ(got[0].ranges[0].transponder, 10);
  EXPECT_EQ(got[0].ranges[1].transponder, 12);
  EXPECT_EQ(got[0].ranges[2].transponder, 14);
  EXPECT_EQ(assembler.stats().incomplete_cycles, 1U);
  EXPECT_EQ(assembler.stats().lost_ranges, 2U);
  EXPECT_EQ(assembler.stats().ranges, 3U);
}

TEST(CycleAssembler, CounterGapsCountMissedCycles) {
  CycleAssembler assembler(kBase);
  const std::vector<CycleRecord> got =
      assemble(assembler, frames_of({make_cycle(10, 2), make_cycle(11, 2), make_cycle(15, 2),
                                     make_cycle(16, 2), make_cycle(100, 1)}));
  EXPECT_EQ(got.size(), 5U);
  EXPECT_EQ(assembler.stats().missed_cycles, 3U + 83U);
  EXPECT_EQ(assembler.stats().unit_restarts, 0U);
}

TEST(CycleAssembler, LostCycleEndMakesItsRangesStrayAndTheCycleMissed) {
  std::vector<CanFrame> frames = frames_of({make_cycle(1, 3), make_cycle(2, 4), make_cycle(3, 2)});
  // Cycle 2's CYCLE_END is frame 4 + 4 = index 8.
  frames.erase(frames.begin() + 8);
  CycleAssembler assembler(kBase);
  const std::vector<CycleRecord> got = assemble(assembler, frames);
  ASSERT_EQ(got.size(), 2U);
  EXPECT_EQ(got[1].cycle, 3U);
  EXPECT_TRUE(got[1].complete);
  EXPECT_EQ(got[1].ranges.size(), 2U);
  EXPECT_EQ(assembler.stats().stray_frames, 4U);
  EXPECT_EQ(assembler.stats().missed_cycles, 1U);
}

TEST(CycleAssembler, CounterWrapIsNotAGap) {
  CycleAssembler assembler(kBase);
  const std::vector<CycleRecord> got =
      assemble(assembler, frames_of({make_cycle(0xFFFFFFFE, 1), make_cycle(0xFFFFFFFF, 2),
                                     make_cycle(0, 3), make_cycle(1, 1)}));
  ASSERT_EQ(got.size(), 4U);
  EXPECT_EQ(got[2].cycle, 0U);
  EXPECT_TRUE(got[2].complete);
  EXPECT_EQ(assembler.stats().missed_cycles, 0U);
  EXPECT_EQ(assembler.stats().unit_restarts, 0U);
  // A gap across the wrap is still a gap.
  CycleAssembler gap(kBase);
  assemble(gap, frames_of({make_cycle(0xFFFFFFFE, 1), make_cycle(2, 1)}));
  EXPECT_EQ(gap.stats().missed_cycles, 3U);
}

TEST(CycleAssembler, CounterGoingBackIsARestartNotMissed) {
  CycleAssembler assembler(kBase);
  const std::vector<CycleRecord> got =
      assemble(assembler, frames_of({make_cycle(500, 2), make_cycle(501, 2), make_cycle(0, 2),
                                     make_cycle(1, 2), make_cycle(1, 2), make_cycle(3, 2)}));
  EXPECT_EQ(got.size(), 6U);
  EXPECT_EQ(assembler.stats().unit_restarts, 2U);  // 501 -> 0 and 1 -> 1
  EXPECT_EQ(assembler.stats().missed_cycles, 1U);  // 1 -> 3 after resynchronising
}

TEST(CycleAssembler, StrayAndForeignFramesAreCountedAndDropped) {
  std::vector<CanFrame> frames;
  // A RANGE of another cycle (cycle byte 0x09) before cycle 5's frames.
  frames.push_back(encode_range(kBase, RangeFrame{0x09, RangeRecord{1, 1000, -40, 0}}));
  CanFrame foreign = encode_range(0x100, RangeFrame{0x05, RangeRecord{2, 2000, -40, 0}});
  frames.push_back(foreign);
  CanFrame bad_length = encode_range(kBase, RangeFrame{0x05, RangeRecord{3, 3000, -40, 0}});
  bad_length.len = 6;
  frames.push_back(bad_length);
  CanFrame remote = encode_range(kBase, RangeFrame{0x05, RangeRecord{4, 4000, -40, 0}});
  remote.remote = true;
  frames.push_back(remote);
  const std::vector<CanFrame> good = encode_cycle(kBase, make_cycle(5, 2));
  frames.insert(frames.end(), good.begin(), good.end());

  CycleAssembler assembler(kBase);
  const std::vector<CycleRecord> got = assemble(assembler, frames);
  ASSERT_EQ(got.size(), 1U);
  EXPECT_TRUE(got[0].complete);
  EXPECT_EQ(got[0].ranges, make_cycle(5, 2).ranges);
  EXPECT_EQ(assembler.stats().stray_frames, 1U);
  EXPECT_EQ(assembler.stats().malformed, 1U);
  EXPECT_EQ(assembler.stats().ignored, 2U);
}

TEST(CycleAssembler, MoreFramesThanAnnouncedAreStray) {
  std::vector<CanFrame> frames = encode_cycle(kBase, make_cycle(8, 3));
  frames.insert(frames.begin(), frames[0]);  // a duplicated RANGE frame
  CycleAssembler assembler(kBase);
  const std::vector<CycleRecord> got = assemble(assembler, frames);
  ASSERT_EQ(got.size(), 1U);
  EXPECT_TRUE(got[0].complete);
  EXPECT_EQ(got[0].ranges.size(), 3U);
  EXPECT_EQ(assembler.stats().stray_frames, 1U);
}

TEST(CycleAssembler, DropPendingKeepsTheCounter) {
  CycleAssembler assembler(kBase);
  assemble(assembler, frames_of({make_cycle(1, 2)}));
  std::vector<CanFrame> partial = encode_cycle(kBase, make_cycle(2, 3));
  partial.pop_back();
  assemble(assembler, partial);
  assembler.drop_pending();  // the link went down here
  const std::vector<CycleRecord> got = assemble(assembler, frames_of({make_cycle(6, 1)}));
  ASSERT_EQ(got.size(), 1U);
  EXPECT_TRUE(got[0].complete);
  EXPECT_EQ(assembler.stats().stray_frames, 3U);
  EXPECT_EQ(assembler.stats().missed_cycles, 4U);
}

// ---------------------------------------------------------------------------

// The unit's commit rule as UnitTable::commit applies it (count, CRC, ids).
struct FakeUnit {
  TransponderTable active;
  int commits = 0;
  TableTransferReceiver receiver{
      kBase,
      [this](const TransponderTable& staged, std::size_t count, std::uint32_t crc) {
        ++commits;
        if (staged.size() != count || table_crc(staged) != crc) {
          return TableStatus::kBadCrc;
        }
        if (!table_problem(staged).empty()) {
          return TableStatus::kBadTable;
        }
        active = staged;
        return TableStatus::kApplied;
      },
      [this] { return table_crc(active); }};

  // Every ACK the unit sent in answer to `frames`.
  std::vector<TableAckFrame> send(const std::vector<CanFrame>& frames) {
    std::vector<TableAckFrame> acks;
    for (const CanFrame& frame : frames) {
      const TableTransferReceiver::Reply reply = receiver.handle(frame);
      if (reply.ack.has_value()) {
        acks.push_back(*decode_table_ack(kBase, *reply.ack));
      }
    }
    return acks;
  }
};

std::vector<CanFrame> whole_transfer(const TransferPlan& plan) {
  std::vector<CanFrame> frames{plan.begin};
  frames.insert(frames.end(), plan.data.begin(), plan.data.end());
  frames.push_back(plan.commit);
  return frames;
}

TEST(TableTransfer, FrameCountsAndBlocks) {
  EXPECT_EQ(table_frame_count(0), 0U);
  EXPECT_EQ(table_frame_count(1), 3U);  // 14 bytes -> 6 + 6 + 2
  EXPECT_EQ(table_frame_count(3), 7U);  // 42 bytes
  EXPECT_EQ(table_frame_count(4096), 9558U);
  EXPECT_FALSE(block_ends_after(0, 100));
  EXPECT_TRUE(block_ends_after(31, 100));
  EXPECT_TRUE(block_ends_after(63, 100));
  EXPECT_TRUE(block_ends_after(99, 100));
  EXPECT_TRUE(block_ends_after(2, 3));
}

TEST(TableTransfer, DataFramesCarryTheCanonicalSerialisation) {
  const TransponderTable table = make_table(4);
  const std::vector<CanFrame> frames = table_data_frames(kBase, table);
  ASSERT_EQ(frames.size(), table_frame_count(4));
  std::vector<std::uint8_t> bytes;
  for (std::size_t i = 0; i < frames.size(); ++i) {
    const std::optional<TableDataFrame> d = decode_table_data(kBase, frames[i]);
    ASSERT_TRUE(d.has_value());
    EXPECT_EQ(d->sequence, i);
    bytes.insert(bytes.end(), d->bytes, d->bytes + 6);
  }
  const std::vector<std::uint8_t> canonical = serialize_table(table);
  ASSERT_GE(bytes.size(), canonical.size());
  // The last frame is zero-padded.
  for (std::size_t i = canonical.size(); i < bytes.size(); ++i) {
    EXPECT_EQ(bytes[i], 0);
  }
  bytes.resize(canonical.size());
  EXPECT_EQ(bytes, canonical);
}

TEST(TableTransfer, SenderToReceiverRoundTrip) {
  for (std::size_t n : {0U, 1U, 3U, 13U, 14U, 100U, 4096U}) {
    FakeUnit unit;
    const TransponderTable table = make_table(n);
    const TransferPlan plan = plan_table_transfer(kBase, 21, table);
    EXPECT_EQ(plan.count, n);
    EXPECT_EQ(plan.crc, table_crc(table));
    const std::vector<TableAckFrame> acks = unit.send(whole_transfer(plan));
    // READY, one BLOCK_OK per block, APPLIED.
    const std::size_t frames = table_frame_count(n);
    const std::size_t blocks = (frames + kBlockFrames - 1) / kBlockFrames;
    ASSERT_EQ(acks.size(), 2 + blocks) << n;
    EXPECT_EQ(acks.front().status, static_cast<std::uint8_t>(TableStatus::kReady));
    for (std::size_t b = 0; b < blocks; ++b) {
      EXPECT_EQ(acks[1 + b].status, static_cast<std::uint8_t>(TableStatus::kBlockOk));
      EXPECT_EQ(acks[1 + b].next_sequence,
                static_cast<std::uint16_t>(std::min(frames, (b + 1) * kBlockFrames)));
      EXPECT_EQ(acks[1 + b].transfer, 21);
    }
    EXPECT_EQ(acks.back().status, static_cast<std::uint8_t>(TableStatus::kApplied)) << n;
    EXPECT_EQ(acks.back().active_crc, table_crc(table));
    EXPECT_EQ(unit.active, table);
    EXPECT_FALSE(unit.receiver.staged());
  }
}

TEST(TableTransfer, SequenceErrorDropsTheTransfer) {
  FakeUnit unit;
  unit.active = make_table(2);
  const TransponderTable old = unit.active;
  const TransferPlan plan = plan_table_transfer(kBase, 1, make_table(30));
  std::vector<CanFrame> frames = whole_transfer(plan);
  frames.erase(frames.begin() + 6);  // data frame 5 lost
  const std::vector<TableAckFrame> acks = unit.send(frames);
  ASSERT_EQ(acks.size(), 3U);
  EXPECT_EQ(acks[0].status, static_cast<std::uint8_t>(TableStatus::kReady));
  EXPECT_EQ(acks[1].status, static_cast<std::uint8_t>(TableStatus::kSequenceError));
  EXPECT_EQ(acks[1].next_sequence, 5);
  // The rest of the data is ignored; the commit finds no transfer.
  EXPECT_EQ(acks[2].status, static_cast<std::uint8_t>(TableStatus::kNoTransfer));
  EXPECT_EQ(acks[2].active_crc, table_crc(old));
  EXPECT_EQ(unit.active, old);
  EXPECT_EQ(unit.commits, 0);

  // A repeated frame is a sequence error too.
  FakeUnit again;
  std::vector<CanFrame> repeated = whole_transfer(plan);
  repeated.insert(repeated.begin() + 3, repeated[2]);
  const std::vector<TableAckFrame> acks2 = again.send(repeated);
  EXPECT_EQ(acks2[1].status, static_cast<std::uint8_t>(TableStatus::kSequenceError));
  EXPECT_EQ(acks2[1].next_sequence, 2);
}

TEST(TableTransfer, ExtraDataFrameIsASequenceError) {
  FakeUnit unit;
  const TransferPlan plan = plan_table_transfer(kBase, 1, make_table(3));
  std::vector<CanFrame> frames{plan.begin};
  frames.insert(frames.end(), plan.data.begin(), plan.data.end());
  TableDataFrame extra;
  extra.sequence = static_cast<std::uint16_t>(plan.data.size());
  frames.push_back(encode_table_data(kBase, extra));
  const std::vector<TableAckFrame> acks = unit.send(frames);
  ASSERT_EQ(acks.size(), 3U);
  EXPECT_EQ(acks[1].status, static_cast<std::uint8_t>(TableStatus::kBlockOk));
  EXPECT_EQ(acks[2].status, static_cast<std::uint8_t>(TableStatus::kSequenceError));
}

TEST(TableTransfer, CorruptedDataIsRefusedWithBadCrc) {
  FakeUnit unit;
  unit.active = make_table(2);
  const TransponderTable old = unit.active;
  const TransferPlan plan = plan_table_transfer(kBase, 4, make_table(10));
  std::vector<CanFrame> frames = whole_transfer(plan);
  frames[1].data[4] ^= 0x01;  // a bit of the first entry's x
  const std::vector<TableAckFrame> acks = unit.send(frames);
  EXPECT_EQ(acks.back().status, static_cast<std::uint8_t>(TableStatus::kBadCrc));
  EXPECT_EQ(acks.back().active_crc, table_crc(old));
  EXPECT_EQ(unit.active, old);

  // A commit whose CRC differs from the BEGIN's is refused the same way.
  FakeUnit other;
  std::vector<CanFrame> mismatched = whole_transfer(plan);
  mismatched.back() = encode_table_commit(kBase, TableCommitFrame{4, plan.crc ^ 1U});
  EXPECT_EQ(other.send(mismatched).back().status, static_cast<std::uint8_t>(TableStatus::kBadCrc));
  EXPECT_EQ(other.commits, 0);
}

TEST(TableTransfer, CommitBeforeAllDataIsIncomplete) {
  FakeUnit unit;
  const TransferPlan plan = plan_table_transfer(kBase, 2, make_table(20));
  std::vector<CanFrame> frames{plan.begin};
  frames.insert(frames.end(), plan.data.begin(), plan.data.begin() + 10);
  frames.push_back(plan.commit);
  const std::vector<TableAckFrame> acks = unit.send(frames);
  ASSERT_EQ(acks.size(), 2U);
  EXPECT_EQ(acks[1].status, static_cast<std::uint8_t>(TableStatus::kIncomplete));
  EXPECT_EQ(acks[1].next_sequence, 10);
  EXPECT_FALSE(unit.receiver.staged());
  EXPECT_TRUE(unit.active.empty());
}

TEST(TableTransfer, AbortDropsTheStagedTransfer) {
  FakeUnit unit;
  const TransferPlan plan = plan_table_transfer(kBase, 6, make_table(5));
  std::vector<CanFrame> frames{plan.begin, plan.data[0], plan.data[1], plan.abort, plan.commit};
  const std::vector<TableAckFrame> acks = unit.send(frames);
  ASSERT_EQ(acks.size(), 3U);
  EXPECT_EQ(acks[1].status, static_cast<std::uint8_t>(TableStatus::kAborted));
  EXPECT_EQ(acks[1].transfer, 6);
  EXPECT_EQ(acks[2].status, static_cast<std::uint8_t>(TableStatus::kNoTransfer));
  EXPECT_TRUE(unit.active.empty());
}

TEST(TableTransfer, TooLargeIsRefusedAtBegin) {
  FakeUnit unit;
  const std::vector<TableAckFrame> acks =
      unit.send({encode_table_begin(kBase, TableBeginFrame{8, 4097, 0, 1}),
                 encode_table_data(kBase, TableDataFrame{})});
  ASSERT_EQ(acks.size(), 1U);  // the data after it is ignored
  EXPECT_EQ(acks[0].status, static_cast<std::uint8_t>(TableStatus::kTooLarge));
  EXPECT_FALSE(unit.receiver.staged());
  EXPECT_THROW(plan_table_transfer(kBase, 1, make_table(65536)), std::invalid_argument);
}

TEST(TableTransfer, BadTableAndUnknownVersion) {
  FakeUnit unit;
  TransponderTable unsorted = make_table(3);
  std::swap(unsorted[0], unsorted[2]);
  EXPECT_EQ(unit.send(whole_transfer(plan_table_transfer(kBase, 1, unsorted))).back().status,
            static_cast<std::uint8_t>(TableStatus::kBadTable));
  EXPECT_TRUE(unit.active.empty());

  const std::vector<TableAckFrame> acks =
      unit.send({encode_table_begin(kBase, TableBeginFrame{2, 1, 0, 2})});
  ASSERT_EQ(acks.size(), 1U);
  EXPECT_EQ(acks[0].status, static_cast<std::uint8_t>(TableStatus::kBadTable));
}

TEST(TableTransfer, DataOrCommitForNoTransfer) {
  FakeUnit unit;
  std::vector<TableAckFrame> acks = unit.send(
      {encode_table_data(kBase, TableDataFrame{}), encode_table_data(kBase, TableDataFrame{})});
  ASSERT_EQ(acks.size(), 1U);  // one answer, not one per frame
  EXPECT_EQ(acks[0].status, static_cast<std::uint8_t>(TableStatus::kNoTransfer));

  const TransferPlan plan = plan_table_transfer(kBase, 3, make_table(1));
  std::vector<CanFrame> frames = whole_transfer(plan);
  frames.back() = encode_table_commit(kBase, TableCommitFrame{99, plan.crc});
  acks = unit.send(frames);
  EXPECT_EQ(acks.back().status, static_cast<std::uint8_t>(TableStatus::kNoTransfer));
  EXPECT_EQ(acks.back().transfer, 99);
}

TEST(TableTransfer, NewBeginRestartsTheTransfer) {
  FakeUnit unit;
  const TransferPlan first = plan_table_transfer(kBase, 1, make_table(10));
  const TransferPlan second = plan_table_transfer(kBase, 2, make_table(4));
  std::vector<CanFrame> frames{first.begin, first.data[0], first.data[1]};
  const std::vector<CanFrame> rest = whole_transfer(second);
  frames.insert(frames.end(), rest.begin(), rest.end());
  EXPECT_EQ(unit.send(frames).back().status, static_cast<std::uint8_t>(TableStatus::kApplied));
  EXPECT_EQ(unit.active, make_table(4));
}

TEST(TableTransfer, MalformedFramesAreCountedNotAnswered) {
  FakeUnit unit;
  CanFrame begin = encode_table_begin(kBase, TableBeginFrame{1, 1, 0, 1});
  begin.len = 4;
  EXPECT_TRUE(unit.send({begin}).empty());
  EXPECT_EQ(unit.receiver.malformed(), 1U);
}

TEST(TableTransfer, ReadRequestIsPassedToTheUnit) {
  FakeUnit unit;
  const TableTransferReceiver::Reply reply =
      unit.receiver.handle(encode_table_read(kBase, TableReadFrame{77}));
  EXPECT_FALSE(reply.ack.has_value());
  ASSERT_TRUE(reply.read_request.has_value());
  EXPECT_EQ(*reply.read_request, 77);
}

TEST(TableUpload, RoundTrip) {
  for (std::size_t n : {0U, 1U, 7U, 4096U}) {
    const TransponderTable table = make_table(n);
    const std::vector<CanFrame> frames = upload_frames(kBase, 12, table);
    ASSERT_EQ(frames.size(), 1 + table_frame_count(n));
    TableUploadReceiver receiver(kBase, 12);
    // Frames of another request and foreign frames are ignored.
    receiver.handle(encode_upload_begin(kBase, UploadBeginFrame{13, 5, 0}));
    receiver.handle(encode_range(kBase, RangeFrame{}));
    EXPECT_EQ(receiver.state(), TableUploadReceiver::State::kWaitingBegin);
    for (const CanFrame& frame : frames) {
      receiver.handle(frame);
    }
    ASSERT_EQ(receiver.state(), TableUploadReceiver::State::kDone) << receiver.problem();
    EXPECT_EQ(receiver.table(), table);
    EXPECT_EQ(receiver.announced_crc(), table_crc(table));
  }
}

TEST(TableUpload, GapAndCrcMismatchFail) {
  const TransponderTable table = make_table(10);
  std::vector<CanFrame> frames = upload_frames(kBase, 1, table);
  frames.erase(frames.begin() + 3);
  TableUploadReceiver gap(kBase, 1);
  for (const CanFrame& frame : frames) {
    gap.handle(frame);
  }
  EXPECT_EQ(gap.state(), TableUploadReceiver::State::kFailed);
  EXPECT_NE(gap.problem().find("lost"), std::string::npos) << gap.problem();

  frames = upload_frames(kBase, 1, table);
  frames[2].data[3] ^= 0x80;
  TableUploadReceiver corrupt(kBase, 1);
  for (const CanFrame& frame : frames) {
    corrupt.handle(frame);
  }
  EXPECT_EQ(corrupt.state(), TableUploadReceiver::State::kFailed);
  EXPECT_NE(corrupt.problem().find("CRC"), std::string::npos) << corrupt.problem();
}

TEST(TableStatusNames, AllCodesNamed) {
  EXPECT_STREQ(table_status_name(TableStatus::kBadCrc), "BAD_CRC");
  EXPECT_STREQ(table_status_name(TableStatus::kSequenceError), "SEQUENCE_ERROR");
  EXPECT_STREQ(table_status_name(std::uint8_t{2}), "APPLIED");
  EXPECT_STREQ(table_status_name(std::uint8_t{0x42}), "UNKNOWN(0x42)");
}

}  // namespace
}  // namespace lprcal::can
