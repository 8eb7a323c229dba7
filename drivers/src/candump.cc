#include "candump.h"

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <sstream>
#include <stdexcept>

#include "lprcal/error.h"

namespace lprcal::can {
namespace {

constexpr std::uint32_t kErrFlag = 0x20000000U;
constexpr std::uint32_t kEffMask = 0x1FFFFFFFU;
constexpr std::size_t kQuoteLimit = 40;
constexpr std::size_t kMaxInterfaceName = 15;  // IFNAMSIZ - 1

std::string quote(std::string_view text) {
  std::string out(1, '\'');
  out.append(text.substr(0, kQuoteLimit));
  out.append(text.size() > kQuoteLimit ? "...'" : "'");
  return out;
}

bool is_space(char c) {
  return c == ' ' || c == '\t';
}

int hex_value(char c) {
  if (c >= '0' && c <= '9') {
    return c - '0';
  }
  if (c >= 'a' && c <= 'f') {
    return c - 'a' + 10;
  }
  if (c >= 'A' && c <= 'F') {
    return c - 'A' + 10;
  }
  return -1;
}

bool valid_fd_length(std::size_t n) {
  return n <= 8 || n == 12 || n == 16 || n == 20 || n == 24 || n == 32 || n == 48 || n == 64;
}

struct LineContext {
  const std::string& source;
  int line;
  [[noreturn]] void fail(const char* field, const std::string& problem) const {
    throw InputError(source, line, field, problem);
  }
};

double parse_timestamp(std::string_view token, const LineContext& ctx) {
  // "(SECONDS.FRACTION)": candump -l always writes absolute time this way.
  if (token.size() < 4 || token.front() != '(' || token.back() != ')') {
    ctx.fail("timestamp", "expected '(seconds.microseconds)', got " + quote(token));
  }
  const std::string_view inner = token.substr(1, token.size() - 2);
  const std::size_t dot = inner.find('.');
  if (dot == std::string_view::npos || dot == 0 || dot + 1 == inner.size() ||
      inner.size() - dot - 1 > 9 || dot > 12) {
    ctx.fail("timestamp", "expected '(seconds.microseconds)', got " + quote(token));
  }
  double seconds = 0.0;
  for (std::size_t i = 0; i < dot; ++i) {
    const char c = inner[i];
    if (c < '0' || c > '9') {
      ctx.fail("timestamp", "expected '(seconds.microseconds)', got " + quote(token));
    }
    seconds = seconds * 10.0 + (c - '0');
  }
  double fraction = 0.0;
  double scale = 0.1;
  for (std::size_t i = dot + 1; i < inner.size(); ++i) {
    const char c = inner[i];
    if (c < '0' || c > '9') {
      ctx.fail("timestamp", "expected '(seconds.microseconds)', got " + quote(token));
    }
    fraction += (c - '0') * scale;
    scale *= 0.1;
  }
  return seconds + fraction;
}

// Parses hex byte pairs, optionally '.'-separated, into `frame`; returns the
// count or -1 when the text is not byte pairs or exceeds `max`.
int parse_bytes(std::string_view text, std::size_t max, CanFrame& frame) {
  std::size_t n = 0;
  std::size_t i = 0;
  while (i < text.size()) {
    if (text[i] == '.' && n > 0 && i + 1 < text.size()) {
      ++i;
      continue;
    }
    if (i + 1 >= text.size()) {
      return -1;
    }
    const int hi = hex_value(text[i]);
    const int lo = hex_value(text[i + 1]);
    if (hi < 0 || lo < 0 || n >= max) {
      return -1;
    }
    frame.data[n++] = static_cast<std::uint8_t>(hi * 16 + lo);
    i += 2;
  }
  return static_cast<int>(n);
}

void parse_frame(std::string_view token, const LineContext& ctx, CanFrame& frame) {
  const std::size_t hash = token.find('#');
  if (hash == std::string_view::npos) {
    ctx.fail("frame", "expected ID#DATA, got " + quote(token));
  }
  const std::string_view id_text = token.substr(0, hash);
  if (id_text.size() != 3 && id_text.size() != 8) {
    ctx.fail("frame", "expected a CAN id of 3 or 8 hex digits before '#', got " + quote(token));
  }
  std::uint32_t id = 0;
  for (char c : id_text) {
    const int v = hex_value(c);
    if (v < 0) {
      ctx.fail("frame", "expected a hex CAN id before '#', got " + quote(token));
    }
    id = id * 16 + static_cast<std::uint32_t>(v);
  }
  if (id_text.size() == 3) {
    if (id > 0x7FF) {
      ctx.fail("frame", "standard CAN id above 7FF in " + quote(token));
    }
    frame.id = id;
  } else if ((id & ~(kEffMask | kErrFlag)) != 0) {
    ctx.fail("frame", "CAN id with the EFF or RTR flag bit in " + quote(token));
  } else if ((id & kErrFlag) != 0) {
    frame.error = true;
    frame.id = id & kEffMask;
  } else {
    frame.extended = true;
    frame.id = id;
  }

  std::string_view rest = token.substr(hash + 1);
  if (!rest.empty() && rest.front() == '#') {
    // CAN FD: "##" + one flags nibble + up to 64 bytes.
    if (frame.error) {
      ctx.fail("frame", "an error frame cannot be CAN FD: " + quote(token));
    }
    if (rest.size() < 2 || hex_value(rest[1]) < 0) {
      ctx.fail("frame", "expected a flags digit after '##', got " + quote(token));
    }
    frame.fd = true;
    const int n = parse_bytes(rest.substr(2), 64, frame);
    if (n < 0 || !valid_fd_length(static_cast<std::size_t>(n))) {
      ctx.fail("frame", "expected up to 64 hex bytes of a CAN FD length, got " + quote(token));
    }
    frame.len = static_cast<std::uint8_t>(n);
    return;
  }
  if (!rest.empty() && (rest.front() == 'R' || rest.front() == 'r')) {
    // Remote frame: "R", optional length digit, optional "_" + DLC 9..F.
    frame.remote = true;
    std::size_t i = 1;
    if (i < rest.size() && rest[i] >= '0' && rest[i] <= '8') {
      frame.len = static_cast<std::uint8_t>(rest[i] - '0');
      ++i;
    }
    if (i < rest.size() && rest[i] == '_' && i + 2 == rest.size() && hex_value(rest[i + 1]) > 8) {
      i += 2;
    }
    if (i != rest.size()) {
      ctx.fail("frame", "expected R, R0 .. R8 for a remote frame, got " + quote(token));
    }
    return;
  }
  // A classic frame may end in "_X", the raw DLC 9..F of an 8-byte frame.
  std::string_view bytes = rest;
  bool raw_dlc = false;
  if (bytes.size() >= 2 && bytes[bytes.size() - 2] == '_') {
    if (hex_value(bytes.back()) <= 8) {
      ctx.fail("frame", "expected a raw DLC 9 .. F after '_', got " + quote(token));
    }
    bytes = bytes.substr(0, bytes.size() - 2);
    raw_dlc = true;
  }
  const int n = parse_bytes(bytes, 8, frame);
  if (n < 0 || (raw_dlc && n != 8)) {
    ctx.fail("frame", "expected up to 8 hex bytes after '#', got " + quote(token));
  }
  frame.len = static_cast<std::uint8_t>(n);
}

void append_hex(std::string& out, std::uint32_t value, int digits) {
  static const char* const kDigits = "0123456789ABCDEF";
  for (int i = digits - 1; i >= 0; --i) {
    out.push_back(kDigits[(value >> (4 * i)) & 0xFU]);
  }
}

}  // namespace

std::optional<CandumpRecord> parse_candump_line(std::string_view text, const std::string& source,
                                                int line) {
  if (!text.empty() && text.back() == '\r') {
    text.remove_suffix(1);
  }
  std::vector<std::string_view> tokens;
  std::size_t i = 0;
  while (i < text.size()) {
    while (i < text.size() && is_space(text[i])) {
      ++i;
    }
    const std::size_t start = i;
    while (i < text.size() && !is_space(text[i])) {
      ++i;
    }
    if (i > start) {
      tokens.push_back(text.substr(start, i - start));
    }
  }
  if (tokens.empty()) {
    return std::nullopt;
  }
  const LineContext ctx{source, line};
  // candump -x appends the direction, T (sent by this host) or R.
  if (tokens.size() == 4 && (tokens[3] == "T" || tokens[3] == "R")) {
    tokens.pop_back();
  }
  if (tokens.size() != 3) {
    ctx.fail("", "expected '(timestamp) interface ID#DATA', got " + std::to_string(tokens.size()) +
                     " fields");
  }
  CandumpRecord record;
  record.line = line;
  record.time_s = parse_timestamp(tokens[0], ctx);
  if (tokens[1].size() > kMaxInterfaceName || tokens[1].find('#') != std::string_view::npos) {
    ctx.fail("interface", "not an interface name: " + quote(tokens[1]));
  }
  record.interface = std::string(tokens[1]);
  parse_frame(tokens[2], ctx, record.frame);
  return record;
}

CandumpReader::CandumpReader(const std::string& path) : path_(path), in_(path) {
  if (!in_) {
    throw InputError(path, 0, "", std::strerror(errno));
  }
}

bool CandumpReader::next(CandumpRecord& out) {
  std::string text;
  while (std::getline(in_, text)) {
    ++line_;
    std::optional<CandumpRecord> record = parse_candump_line(text, path_, line_);
    if (record.has_value()) {
      out = std::move(*record);
      return true;
    }
  }
  if (in_.bad()) {
    throw InputError(path_, line_ + 1, "", std::strerror(errno));
  }
  return false;
}

bool CandumpDecoder::feed(const CandumpRecord& record, CycleRecord& out) {
  ++stats_.lines;
  if (record.frame.error) {
    ++stats_.error_frames;
    return false;
  }
  if (record.frame.fd) {
    ++stats_.fd_frames;
    return false;
  }
  if (record.frame.remote) {
    ++stats_.remote_frames;
    return false;
  }
  return assembler_.feed(record.frame, record.time_s, record.time_s, out);
}

CandumpStats CandumpDecoder::stats() const {
  CandumpStats s = stats_;
  s.assembler = assembler_.stats();
  return s;
}

std::vector<CycleRecord> cycles_from_candump(const std::string& path, std::uint32_t base,
                                             CandumpStats* stats) {
  CandumpReader reader(path);
  CandumpDecoder decoder(base);
  std::vector<CycleRecord> cycles;
  CandumpRecord record;
  CycleRecord cycle;
  while (reader.next(record)) {
    if (decoder.feed(record, cycle)) {
      cycles.push_back(std::move(cycle));
    }
  }
  if (stats != nullptr) {
    *stats = decoder.stats();
  }
  return cycles;
}

std::vector<CycleRecord> cycles_from_candump_text(const std::string& text,
                                                  const std::string& source, std::uint32_t base,
                                                  CandumpStats* stats) {
  CandumpDecoder decoder(base);
  std::vector<CycleRecord> cycles;
  CycleRecord cycle;
  std::istringstream in(text);
  std::string line_text;
  int line = 0;
  while (std::getline(in, line_text)) {
    ++line;
    std::optional<CandumpRecord> record = parse_candump_line(line_text, source, line);
    if (record.has_value() && decoder.feed(*record, cycle)) {
      cycles.push_back(std::move(cycle));
    }
  }
  if (stats != nullptr) {
    *stats = decoder.stats();
  }
  return cycles;
}

std::string format_candump_line(double time_s, const std::string& interface,
                                const CanFrame& frame) {
  if (!(time_s >= 0.0)) {
    throw std::invalid_argument("candump timestamp must be >= 0 s");
  }
  auto seconds = static_cast<unsigned long long>(std::floor(time_s));
  auto micros =
      static_cast<unsigned long long>(std::llround((time_s - static_cast<double>(seconds)) * 1e6));
  if (micros >= 1000000ULL) {
    seconds += 1;
    micros -= 1000000ULL;
  }
  char stamp[40];
  std::snprintf(stamp, sizeof stamp, "(%010llu.%06llu) ", seconds, micros);
  std::string out = stamp;
  out += interface;
  out.push_back(' ');
  if (frame.error) {
    append_hex(out, (frame.id & kEffMask) | kErrFlag, 8);
  } else if (frame.extended) {
    append_hex(out, frame.id & kEffMask, 8);
  } else {
    append_hex(out, frame.id & 0x7FFU, 3);
  }
  out.push_back('#');
  if (frame.remote) {
    out.push_back('R');
    if (frame.len > 0 && frame.len <= 8) {
      out.push_back(static_cast<char>('0' + frame.len));
    }
    return out;
  }
  const std::size_t max = frame.fd ? 64 : 8;
  if (frame.fd) {
    out += "#0";
  }
  for (std::size_t i = 0; i < frame.len && i < max; ++i) {
    append_hex(out, frame.data[i], 2);
  }
  return out;
}

std::string format_candump(const std::vector<CycleRecord>& cycles, std::uint32_t base,
                           const std::string& interface, double time_offset_s) {
  std::string out;
  for (const CycleRecord& cycle : cycles) {
    for (const CanFrame& frame : encode_cycle(base, cycle)) {
      out += format_candump_line(cycle.rx_realtime_s + time_offset_s, interface, frame);
      out.push_back('\n');
    }
  }
  return out;
}

}  // namespace lprcal::can
