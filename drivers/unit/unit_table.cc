// The virtual unit's active table and its store. The store is rewritten with
// write_file_atomic (tmp, fsync, rename), so a unit killed at any moment
// restarts with exactly the old or exactly the new table.

#include "unit_table.h"

#include <sys/stat.h>

#include <cerrno>
#include <charconv>
#include <cstdio>
#include <cstring>
#include <limits>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "lprcal/error.h"
#include "lprcal/io.h"

namespace lprcal {
namespace {

constexpr const char* kHeader = "transponder,x_mm,y_mm,height_mm";
constexpr std::size_t kColumns = 4;

std::string_view trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t' || s.front() == '\r')) {
    s.remove_prefix(1);
  }
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t' || s.back() == '\r')) {
    s.remove_suffix(1);
  }
  return s;
}

std::vector<std::string_view> split(std::string_view line) {
  std::vector<std::string_view> fields;
  std::size_t start = 0;
  for (;;) {
    const std::size_t comma = line.find(',', start);
    fields.push_back(trim(line.substr(start, comma - start)));
    if (comma == std::string_view::npos) {
      break;
    }
    start = comma + 1;
  }
  return fields;
}

template <typename Int>
Int parse_int(std::string_view text, const std::string& source, int line, const char* field) {
  long long value = 0;
  const char* end = text.data() + text.size();
  const auto result = std::from_chars(text.data(), end, value);
  if (text.empty() || result.ec != std::errc() || result.ptr != end) {
    throw InputError(source, line, field,
                     "expected an integer, got '" + std::string(text.substr(0, 40)) + "'");
  }
  if (value < std::numeric_limits<Int>::min() || value > std::numeric_limits<Int>::max()) {
    throw InputError(source, line, field,
                     "must be between " + std::to_string(std::numeric_limits<Int>::min()) +
                         " and " + std::to_string(std::numeric_limits<Int>::max()) + ", got '" +
                         std::string(text) + "'");
  }
  return static_cast<Int>(value);
}

std::string hex32(std::uint32_t value) {
  char buffer[16];
  std::snprintf(buffer, sizeof(buffer), "0x%08X", value);
  return buffer;
}

}  // namespace

std::string format_table_store(const TransponderTable& table) {
  std::string out = "# lpr-unit active table: " + std::to_string(table.size()) + " entries, CRC " +
                    hex32(table_crc(table)) + "\n";
  out += kHeader;
  out += '\n';
  for (const TableEntry& e : table) {
    out += std::to_string(e.transponder) + "," + std::to_string(e.x_mm) + "," +
           std::to_string(e.y_mm) + "," + std::to_string(e.height_mm) + "\n";
  }
  return out;
}

TransponderTable parse_table_store(const std::string& text, const std::string& source) {
  TransponderTable table;
  std::vector<int> lines;  // source line of every entry, for table_problem's message
  bool have_header = false;
  int line_number = 0;
  std::size_t pos = 0;
  while (pos < text.size()) {
    const std::size_t newline = text.find('\n', pos);
    const std::size_t end = newline == std::string::npos ? text.size() : newline;
    const std::string_view line = trim(std::string_view(text).substr(pos, end - pos));
    pos = end + 1;
    ++line_number;
    if (line.empty() || line.front() == '#') {
      continue;
    }
    if (!have_header) {
      if (line != kHeader) {
        throw InputError(source, line_number, "",
                         std::string("not a table store: the header must be '") + kHeader + "'");
      }
      have_header = true;
      continue;
    }
    const std::vector<std::string_view> fields = split(line);
    if (fields.size() != kColumns) {
      throw InputError(source, line_number, "",
                       "expected 4 fields as in the header, got " + std::to_string(fields.size()));
    }
    TableEntry e;
    e.transponder = parse_int<std::uint16_t>(fields[0], source, line_number, "transponder");
    e.x_mm = parse_int<std::int32_t>(fields[1], source, line_number, "x_mm");
    e.y_mm = parse_int<std::int32_t>(fields[2], source, line_number, "y_mm");
    e.height_mm = parse_int<std::int32_t>(fields[3], source, line_number, "height_mm");
    table.push_back(e);
    lines.push_back(line_number);
  }
  if (!have_header && !text.empty()) {
    throw InputError(source, 0, "", std::string("not a table store: no '") + kHeader + "' header");
  }
  const std::string problem = table_problem(table);
  if (!problem.empty()) {
    // table_problem names the entry by index; the first bad one decides the line.
    int line = 0;
    for (std::size_t i = 0; i < table.size() && line == 0; ++i) {
      TransponderTable prefix(table.begin(), table.begin() + static_cast<std::ptrdiff_t>(i) + 1);
      if (!table_problem(prefix).empty()) {
        line = lines[i];
      }
    }
    throw InputError(source, line, "transponder", problem);
  }
  return table;
}

UnitTable::UnitTable(std::string store_path) : store_path_(std::move(store_path)) {
  struct stat st {};
  if (::stat(store_path_.c_str(), &st) != 0 && errno == ENOENT) {
    return;  // a unit that never had a table
  }
  active_ = parse_table_store(read_file(store_path_), store_path_);
  active_crc_ = table_crc(active_);
}

TransponderTable UnitTable::active() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return active_;
}

std::uint32_t UnitTable::active_crc() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return active_crc_;
}

TableStatus UnitTable::commit(const TransponderTable& staged, std::size_t claimed_count,
                              std::uint32_t claimed_crc) {
  if (claimed_count > kMaxTableEntries) {
    return TableStatus::kTooLarge;
  }
  if (staged.size() != claimed_count) {
    return TableStatus::kIncomplete;
  }
  if (table_crc(staged) != claimed_crc) {
    return TableStatus::kBadCrc;
  }
  if (!table_problem(staged).empty()) {
    return TableStatus::kBadTable;
  }
  std::lock_guard<std::mutex> lock(mutex_);
  try {
    write_file_atomic(store_path_, format_table_store(staged));
  } catch (const std::exception& e) {
    // The store still holds the old table, and so does memory. The status
    // has no room for the reason, so the unit's log gets it.
    std::fprintf(stderr, "lpr-unit: cannot persist the table: %s\n", e.what());
    return TableStatus::kStorageError;
  }
  active_ = staged;
  active_crc_ = claimed_crc;
  return TableStatus::kApplied;
}

}  // namespace lprcal
