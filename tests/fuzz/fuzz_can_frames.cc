// The CAN protocol (docs/protocol.md, drivers/src/can_codec.h): arbitrary
// frames through the frame decoders, the cycle assembler (lprcal's receiving
// side), the unit's table-transfer receiver and the PC's read-back receiver.
//
// Input: two bytes of base id (taken modulo the largest valid base), then
// frames of 14 bytes each: flags (bit 0 CAN FD, 1 error, 2 remote, 3 29-bit
// id), id (u32 little-endian, masked to 11 or 29 bits), length (modulo 65),
// 8 data bytes (the rest of an FD frame's payload is zero).

#include <cstring>
#include <optional>

#include "can_codec.h"
#include "fuzz_target.h"
#include "lprcal/frames.h"

namespace {

namespace can = lprcal::can;
using lprcal::fuzz::fuzz_check;

constexpr std::size_t kRecordBytes = 14;

can::CanFrame frame_from(const std::uint8_t* p) {
  can::CanFrame frame;
  frame.fd = (p[0] & 0x01U) != 0;
  frame.error = (p[0] & 0x02U) != 0;
  frame.remote = (p[0] & 0x04U) != 0;
  frame.extended = (p[0] & 0x08U) != 0;
  std::uint32_t id = 0;
  std::memcpy(&id, p + 1, sizeof id);
  frame.id = id & (frame.extended ? 0x1FFFFFFFU : 0x7FFU);
  frame.len = static_cast<std::uint8_t>(p[5] % 65);
  std::memcpy(frame.data, p + 6, 8);
  return frame;
}

// Whatever a decoder accepts, its encoder writes back bit for bit.
void check_round_trips(std::uint32_t base, const can::CanFrame& frame) {
  can::FrameKind kind{};
  const can::Verdict verdict = can::classify(base, frame, &kind);
  const bool ours = verdict == can::Verdict::kOurs;
  // Compares the bytes the frame's layout defines (UPLOAD_BEGIN leaves byte 7
  // reserved: written as 0, ignored when read).
  const auto same = [&](const can::CanFrame& encoded, std::size_t defined = 8) {
    return encoded.id == frame.id && encoded.len == frame.len &&
           std::memcmp(encoded.data, frame.data, defined) == 0;
  };
  if (const auto f = can::decode_range(base, frame)) {
    fuzz_check(ours && kind == can::FrameKind::kRange, "RANGE decodes only RANGE frames");
    if (f->range.distance_mm <= lprcal::kNoDistance) {
      fuzz_check(same(can::encode_range(base, *f)), "RANGE round trip");
    }
  }
  if (const auto f = can::decode_cycle_end(base, frame)) {
    fuzz_check(ours && kind == can::FrameKind::kCycleEnd, "CYCLE_END decodes only its frames");
    fuzz_check(same(can::encode_cycle_end(base, *f)), "CYCLE_END round trip");
  }
  if (const auto f = can::decode_table_begin(base, frame)) {
    fuzz_check(same(can::encode_table_begin(base, *f)), "TABLE_BEGIN round trip");
  }
  if (const auto f = can::decode_table_data(base, frame)) {
    fuzz_check(same(can::encode_table_data(base, *f)), "TABLE_DATA round trip");
  }
  if (const auto f = can::decode_table_ack(base, frame)) {
    fuzz_check(same(can::encode_table_ack(base, *f)), "TABLE_ACK round trip");
  }
  if (const auto f = can::decode_upload_begin(base, frame)) {
    fuzz_check(same(can::encode_upload_begin(base, *f), 7), "TABLE_UPLOAD_BEGIN round trip");
  }
  if (const auto f = can::decode_upload_data(base, frame)) {
    fuzz_check(same(can::encode_upload_data(base, *f)), "TABLE_UPLOAD_DATA round trip");
  }
  // Decoded for the sanitizers; their fields have no constraint to check.
  [[maybe_unused]] const auto commit = can::decode_table_commit(base, frame);
  [[maybe_unused]] const auto abort = can::decode_table_abort(base, frame);
  [[maybe_unused]] const auto read = can::decode_table_read(base, frame);
}

}  // namespace

LPRCAL_FUZZ_TARGET(can_frames) {
  if (size < 2) {
    return 0;
  }
  const std::uint32_t base =
      static_cast<std::uint32_t>(data[0] | (data[1] << 8)) % (can::kMaxBaseId + 1);
  data += 2;
  size -= 2;

  can::CycleAssembler assembler(base);
  // The unit's commit rule, as lpr-unit applies it: what is staged must be
  // what BEGIN announced, and a table the unit accepts.
  lprcal::TransponderTable active;
  can::TableTransferReceiver transfer(
      base,
      [&active](const lprcal::TransponderTable& staged, std::size_t count, std::uint32_t crc) {
        fuzz_check(staged.size() == count, "the staged table has the announced count");
        if (lprcal::table_crc(staged) != crc) {
          return lprcal::TableStatus::kBadCrc;
        }
        if (!lprcal::table_problem(staged).empty()) {
          return lprcal::TableStatus::kBadTable;
        }
        active = staged;
        return lprcal::TableStatus::kApplied;
      },
      [&active] { return lprcal::table_crc(active); });
  can::TableUploadReceiver upload(base, 7);

  std::uint64_t delivered = 0;
  for (std::size_t offset = 0; offset + kRecordBytes <= size; offset += kRecordBytes) {
    const can::CanFrame frame = frame_from(data + offset);
    check_round_trips(base, frame);

    lprcal::CycleRecord cycle;
    if (assembler.feed(frame, 1.0, 2.0, cycle)) {
      ++delivered;
      fuzz_check(cycle.ranges.size() <= 255, "a cycle holds at most the announced count");
      fuzz_check(cycle.complete == (cycle.lost_ranges == 0), "incomplete iff ranges were lost");
    }

    const can::TableTransferReceiver::Reply reply = transfer.handle(frame);
    if (reply.ack) {
      const std::optional<can::TableAckFrame> ack = can::decode_table_ack(base, *reply.ack);
      fuzz_check(ack.has_value(), "the unit's ACK is a well-formed TABLE_ACK");
    }
    if (reply.read_request) {
      // Answer as the unit does and read it back as the PC does.
      can::TableUploadReceiver reader(base, *reply.read_request);
      for (const can::CanFrame& f : can::upload_frames(base, *reply.read_request, active)) {
        reader.handle(f);
      }
      fuzz_check(
          reader.state() == can::TableUploadReceiver::State::kDone && reader.table() == active,
          "an upload of the active table reads back to it");
    }

    const can::TableUploadReceiver::State state = upload.handle(frame);
    if (state == can::TableUploadReceiver::State::kDone) {
      fuzz_check(lprcal::table_crc(upload.table()) == upload.announced_crc(),
                 "a finished read-back matches the announced CRC");
    } else if (state == can::TableUploadReceiver::State::kFailed) {
      fuzz_check(!upload.problem().empty(), "a failed read-back says why");
    }
  }
  const can::AssemblerStats& stats = assembler.stats();
  fuzz_check(stats.cycles == delivered, "every CYCLE_END delivers one cycle");
  return 0;
}
