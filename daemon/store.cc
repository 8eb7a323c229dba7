#include "store.h"

#include <fcntl.h>
#include <sqlite3.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <initializer_list>
#include <iterator>
#include <set>
#include <stdexcept>
#include <utility>

#include "lprcal/drive_cycles.h"

namespace lprcal {
namespace {

// The schema, one script per version: entry i takes a database from
// user_version i to i + 1. A new version appends one entry and bumps
// Store::kSchemaVersion; an entry, once released, is never edited, because
// databases in the field have already run it.
//
// Columns holding doubles that must come back bit for bit (receive times,
// imported ranges, times and levels) have no declared type: REAL affinity
// stores an integral double as an integer and so turns -0.0 into 0.0. A
// NaN is stored as NULL by SQLite whatever the column type; for the
// optional time and level that is "not given", elsewhere NOT NULL refuses it.
//
// cycles and ranges are WITHOUT ROWID: they are only ever read by their
// primary key, which then is the table itself instead of an index beside it.
// Ids of drives, calibrations and writes are AUTOINCREMENT so an id once
// reported (logs, control protocol) never names a different row later.
constexpr const char* kMigrations[] = {
    // version 1: the initial schema
    R"sql(
CREATE TABLE drives (
  id INTEGER PRIMARY KEY AUTOINCREMENT,
  name TEXT NOT NULL,
  origin TEXT NOT NULL CHECK (origin IN ('recorded', 'imported')),
  state TEXT NOT NULL CHECK (state IN ('recording', 'complete', 'interrupted')),
  source TEXT NOT NULL,
  started_at REAL NOT NULL,
  ended_at REAL NOT NULL DEFAULT 0,
  cycles INTEGER NOT NULL DEFAULT 0,
  ranges INTEGER NOT NULL DEFAULT 0,
  missed_cycles INTEGER NOT NULL DEFAULT 0,
  lost_ranges INTEGER NOT NULL DEFAULT 0,
  -- imported drives: the optional columns the drive file had
  has_time INTEGER NOT NULL DEFAULT 0,
  has_level INTEGER NOT NULL DEFAULT 0,
  has_error_code INTEGER NOT NULL DEFAULT 0
);

-- recorded drives: the cycles as they arrived
CREATE TABLE cycles (
  drive_id INTEGER NOT NULL REFERENCES drives (id) ON DELETE CASCADE,
  seq INTEGER NOT NULL,  -- arrival order within the drive: 1, 2, 3, ...
  unit_cycle INTEGER NOT NULL,
  rx_realtime NOT NULL,
  rx_monotonic NOT NULL,
  complete INTEGER NOT NULL,
  lost_ranges INTEGER NOT NULL,
  PRIMARY KEY (drive_id, seq)
) WITHOUT ROWID;

CREATE TABLE ranges (
  drive_id INTEGER NOT NULL,
  seq INTEGER NOT NULL,
  idx INTEGER NOT NULL,  -- position within the cycle as received
  transponder INTEGER NOT NULL,
  distance_mm INTEGER NOT NULL,
  level_db INTEGER NOT NULL,
  error INTEGER NOT NULL,
  PRIMARY KEY (drive_id, seq, idx),
  FOREIGN KEY (drive_id, seq) REFERENCES cycles (drive_id, seq) ON DELETE CASCADE
) WITHOUT ROWID;

-- imported drives: the drive file's rows, unchanged
CREATE TABLE imported_ranges (
  drive_id INTEGER NOT NULL REFERENCES drives (id) ON DELETE CASCADE,
  idx INTEGER NOT NULL,  -- row order in the drive
  transponder INTEGER NOT NULL,
  range_m NOT NULL,
  cycle INTEGER NOT NULL,
  time_s,    -- NULL: not given
  level_db,  -- NULL: not given
  error_code INTEGER NOT NULL,
  source_line INTEGER NOT NULL,
  PRIMARY KEY (drive_id, idx)
) WITHOUT ROWID;

CREATE TABLE calibrations (
  id INTEGER PRIMARY KEY AUTOINCREMENT,
  drive_id INTEGER NOT NULL REFERENCES drives (id),
  state TEXT NOT NULL
    CHECK (state IN ('running', 'done', 'failed', 'cancelled', 'interrupted')),
  started_at REAL NOT NULL,
  finished_at REAL NOT NULL DEFAULT 0,
  program_version TEXT NOT NULL,
  site_source TEXT NOT NULL,
  site_text TEXT NOT NULL,
  options_json TEXT NOT NULL,
  summary_line TEXT NOT NULL DEFAULT '',
  survey_json TEXT NOT NULL DEFAULT '',
  usable INTEGER NOT NULL DEFAULT 0,
  all_ok INTEGER NOT NULL DEFAULT 0
);

CREATE TABLE table_writes (
  id INTEGER PRIMARY KEY AUTOINCREMENT,
  calibration_id INTEGER REFERENCES calibrations (id),  -- NULL for a rollback
  kind TEXT NOT NULL CHECK (kind IN ('write', 'rollback')),
  state TEXT NOT NULL CHECK (state IN ('writing', 'verified', 'failed', 'interrupted')),
  started_at REAL NOT NULL,
  finished_at REAL NOT NULL DEFAULT 0,
  -- serialize_table (lprcal/frames.h): 14 bytes per entry, little-endian
  previous_table BLOB NOT NULL,
  written_table BLOB NOT NULL,
  previous_crc INTEGER NOT NULL,
  written_crc INTEGER NOT NULL,
  message TEXT NOT NULL DEFAULT '',
  CHECK (kind = 'rollback' OR calibration_id IS NOT NULL)
);

CREATE TABLE daemon_state (
  id INTEGER PRIMARY KEY CHECK (id = 1),
  state TEXT NOT NULL,
  detail TEXT NOT NULL,
  drive_id INTEGER NOT NULL,
  calibration_id INTEGER NOT NULL,
  updated_at REAL NOT NULL
);
INSERT INTO daemon_state VALUES (1, 'idle', '', 0, 0, 0);
)sql",
};
static_assert(std::size(kMigrations) == Store::kSchemaVersion, "one migration per schema version");

// "PATH: OPERATION: message", with errno's text where SQLite's own message
// hides the cause ("disk I/O error" says nothing about a full disk).
[[noreturn]] void throw_sqlite(sqlite3* db, const std::string& path, const std::string& operation) {
  std::string message = path + ": " + operation + ": " + sqlite3_errmsg(db);
  const int primary = sqlite3_extended_errcode(db) & 0xFF;
  if (primary == SQLITE_IOERR || primary == SQLITE_FULL || primary == SQLITE_CANTOPEN ||
      primary == SQLITE_READONLY) {
    int error_number = sqlite3_system_errno(db);
    // The unix VFS reports ENOSPC as SQLITE_FULL with errno cleared; the
    // other source of SQLITE_FULL, max_page_count, is never set here.
    if (error_number == 0 && primary == SQLITE_FULL) {
      error_number = ENOSPC;
    }
    if (error_number != 0) {
      message += " (" + std::string(std::strerror(error_number)) + ")";
    }
  }
  throw StoreError(message);
}

[[noreturn]] void throw_problem(const std::string& path, const std::string& operation,
                                const std::string& problem) {
  throw StoreError(path + ": " + operation + ": " + problem);
}

void exec_sql(sqlite3* db, const std::string& path, const char* sql, const std::string& operation) {
  if (sqlite3_exec(db, sql, nullptr, nullptr, nullptr) != SQLITE_OK) {
    throw_sqlite(db, path, operation);
  }
}

class Statement {
 public:
  Statement(sqlite3* db, const std::string& path, const char* sql, const std::string& operation,
            bool persistent = false)
      : db_(db), path_(&path) {
    if (sqlite3_prepare_v3(db, sql, -1, persistent ? SQLITE_PREPARE_PERSISTENT : 0, &stmt_,
                           nullptr) != SQLITE_OK) {
      throw_sqlite(db, path, operation);
    }
  }
  ~Statement() { sqlite3_finalize(stmt_); }
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;

  // Makes a reused statement ready for new bindings. The return value of
  // sqlite3_reset repeats the last step's error, which was reported then.
  Statement& reset() {
    sqlite3_reset(stmt_);
    sqlite3_clear_bindings(stmt_);
    return *this;
  }

  Statement& bind_int(int index, std::int64_t value) {
    check(sqlite3_bind_int64(stmt_, index, value));
    return *this;
  }
  Statement& bind_real(int index, double value) {
    check(sqlite3_bind_double(stmt_, index, value));
    return *this;
  }
  Statement& bind_text(int index, const std::string& value) {
    check(sqlite3_bind_text64(stmt_, index, value.data(), value.size(), SQLITE_TRANSIENT,
                              SQLITE_UTF8));
    return *this;
  }
  Statement& bind_blob(int index, const std::vector<std::uint8_t>& value) {
    // A null pointer would bind NULL, not an empty blob.
    check(value.empty()
              ? sqlite3_bind_zeroblob(stmt_, index, 0)
              : sqlite3_bind_blob64(stmt_, index, value.data(), value.size(), SQLITE_TRANSIENT));
    return *this;
  }
  Statement& bind_null(int index) {
    check(sqlite3_bind_null(stmt_, index));
    return *this;
  }

  // true: a row is ready; false: done.
  bool step(const std::string& operation) {
    const int rc = sqlite3_step(stmt_);
    if (rc == SQLITE_ROW) {
      return true;
    }
    if (rc == SQLITE_DONE) {
      return false;
    }
    throw_sqlite(db_, *path_, operation);
  }
  // Runs a statement that returns no rows, then resets it so a reused
  // statement holds no lock and no bindings until its next use.
  void run(const std::string& operation) {
    if (step(operation)) {
      throw_problem(*path_, operation, "statement returned a row");
    }
    reset();
  }

  bool is_null(int column) const { return sqlite3_column_type(stmt_, column) == SQLITE_NULL; }
  std::int64_t integer(int column) const { return sqlite3_column_int64(stmt_, column); }
  double real(int column) const { return sqlite3_column_double(stmt_, column); }
  double real_or_nan(int column) const { return is_null(column) ? kNotGiven : real(column); }
  std::string text(int column) const {
    const auto* data = reinterpret_cast<const char*>(sqlite3_column_text(stmt_, column));
    const int size = sqlite3_column_bytes(stmt_, column);
    return data == nullptr ? std::string() : std::string(data, static_cast<std::size_t>(size));
  }
  std::vector<std::uint8_t> blob(int column) const {
    const auto* data = static_cast<const std::uint8_t*>(sqlite3_column_blob(stmt_, column));
    const int size = sqlite3_column_bytes(stmt_, column);
    return data == nullptr ? std::vector<std::uint8_t>()
                           : std::vector<std::uint8_t>(data, data + size);
  }

 private:
  void check(int rc) {
    if (rc != SQLITE_OK) {
      throw_sqlite(db_, *path_, "bind");
    }
  }

  sqlite3* db_;
  const std::string* path_;
  sqlite3_stmt* stmt_ = nullptr;
};

// One transaction; rolled back unless committed, so an exception anywhere
// inside leaves the database as it was. Writers take the write lock at
// BEGIN (IMMEDIATE): a deferred transaction that upgrades from read to write
// can fail with SQLITE_BUSY without the busy timeout ever being applied.
class Transaction {
 public:
  enum Kind { kRead, kWrite };
  Transaction(sqlite3* db, const std::string& path, const std::string& operation, Kind kind)
      : db_(db), path_(path), operation_(operation) {
    exec_sql(db_, path_, kind == kWrite ? "BEGIN IMMEDIATE" : "BEGIN", operation_);
  }
  ~Transaction() {
    // SQLite may already have rolled back by itself (SQLITE_FULL, IOERR);
    // a ROLLBACK then would only fail.
    if (!done_ && sqlite3_get_autocommit(db_) == 0) {
      sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
    }
  }
  Transaction(const Transaction&) = delete;
  Transaction& operator=(const Transaction&) = delete;

  void commit() {
    exec_sql(db_, path_, "COMMIT", operation_);
    done_ = true;
  }

 private:
  sqlite3* db_;
  const std::string& path_;
  const std::string& operation_;
  bool done_ = false;
};

std::string id_text(const char* noun, std::int64_t id) {
  return std::string(noun) + " " + std::to_string(id);
}

void require_one_of(const std::string& value, std::initializer_list<const char*> allowed,
                    const char* what) {
  std::string list;
  for (const char* name : allowed) {
    if (value == name) {
      return;
    }
    list += list.empty() ? "" : ", ";
    list += name;
  }
  throw std::invalid_argument(std::string(what) + " must be one of " + list + ", got '" + value +
                              "'");
}

// Selects the state of row `id` of `table` and checks it is `expected`.
void require_row_state(sqlite3* db, const std::string& path, const std::string& operation,
                       const char* table, const char* noun, std::int64_t id, const char* expected) {
  const std::string sql = std::string("SELECT state FROM ") + table + " WHERE id = ?";
  Statement select(db, path, sql.c_str(), operation);
  select.bind_int(1, id);
  if (!select.step(operation)) {
    throw_problem(path, operation, "no such " + id_text(noun, id));
  }
  const std::string state = select.text(0);
  if (state != expected) {
    throw_problem(path, operation,
                  id_text(noun, id) + " is " + state + ", not " + std::string(expected));
  }
}

constexpr const char* kDriveColumns =
    "id, name, origin, state, source, started_at, ended_at, cycles, ranges, missed_cycles, "
    "lost_ranges";

DriveInfo drive_info_from_row(const Statement& row) {
  DriveInfo info;
  info.id = row.integer(0);
  info.name = row.text(1);
  info.origin = row.text(2);
  info.state = row.text(3);
  info.source = row.text(4);
  info.started_at = row.real(5);
  info.ended_at = row.real(6);
  info.cycles = row.integer(7);
  info.ranges = row.integer(8);
  info.missed_cycles = row.integer(9);
  info.lost_ranges = row.integer(10);
  return info;
}

constexpr const char* kCalibrationColumns =
    "id, drive_id, state, started_at, finished_at, program_version, site_source, %SITE_TEXT%, "
    "options_json, summary_line, %SURVEY_JSON%, usable, all_ok";

std::string calibration_select(bool everything) {
  std::string columns = kCalibrationColumns;
  auto substitute = [&columns](const std::string& marker, const std::string& with) {
    columns.replace(columns.find(marker), marker.size(), with);
  };
  substitute("%SITE_TEXT%", everything ? "site_text" : "''");
  substitute("%SURVEY_JSON%", everything ? "survey_json" : "''");
  return "SELECT " + columns + " FROM calibrations";
}

CalibrationRecord calibration_from_row(const Statement& row) {
  CalibrationRecord record;
  record.id = row.integer(0);
  record.drive_id = row.integer(1);
  record.state = row.text(2);
  record.started_at = row.real(3);
  record.finished_at = row.real(4);
  record.program_version = row.text(5);
  record.site_source = row.text(6);
  record.site_text = row.text(7);
  record.options_json = row.text(8);
  record.summary_line = row.text(9);
  record.survey_json = row.text(10);
  record.usable = row.integer(11) != 0;
  record.all_ok = row.integer(12) != 0;
  return record;
}

constexpr const char* kTableWriteSelect =
    "SELECT id, calibration_id, kind, state, started_at, finished_at, previous_table, "
    "written_table, previous_crc, written_crc, message FROM table_writes";

TableWriteRecord table_write_from_row(const Statement& row, const std::string& path) {
  TableWriteRecord record;
  record.id = row.integer(0);
  record.calibration_id = row.is_null(1) ? 0 : row.integer(1);
  record.kind = row.text(2);
  record.state = row.text(3);
  record.started_at = row.real(4);
  record.finished_at = row.real(5);
  try {
    record.previous = deserialize_table(row.blob(6));
    record.written = deserialize_table(row.blob(7));
  } catch (const std::invalid_argument& error) {
    throw_problem(path, "read " + id_text("table write", record.id), error.what());
  }
  record.previous_crc = static_cast<std::uint32_t>(row.integer(8));
  record.written_crc = static_cast<std::uint32_t>(row.integer(9));
  record.message = row.text(10);
  return record;
}

// SQLite, denied writing, falls back to reading, and where a WAL database
// cannot create its -shm file it then reports the last failed attempt
// ("unable to open database file (No such file or directory)"), which hides
// the cause. This asks the file system first, as the daemon's user: the file
// must be writable, and so must its directory, where the -wal and -shm
// files are created.
void check_writable(const std::string& path) {
  if (::faccessat(AT_FDCWD, path.c_str(), F_OK, AT_EACCESS) == 0) {
    if (::faccessat(AT_FDCWD, path.c_str(), R_OK | W_OK, AT_EACCESS) != 0) {
      const int error_number = errno;
      throw_problem(
          path, "open",
          "database file is not writable (" + std::string(std::strerror(error_number)) + ")");
    }
  }
  std::string directory = std::filesystem::path(path).parent_path().string();
  if (directory.empty()) {
    directory = ".";
  }
  // A directory that does not exist is SQLite's to report.
  if (::faccessat(AT_FDCWD, directory.c_str(), W_OK, AT_EACCESS) != 0 && errno != ENOENT &&
      errno != ENOTDIR) {
    const int error_number = errno;
    throw_problem(path, "open",
                  "directory '" + directory + "' is not writable (" +
                      std::string(std::strerror(error_number)) +
                      "); the journal files are created beside the database");
  }
}

}  // namespace

// The statements of the recorder's path, prepared once: append_cycles runs
// every second for hours, and preparing is a good part of a small insert.
struct Store::Statements {
  Statements(sqlite3* db, const std::string& path)
      : drive(db, path, "SELECT origin, state FROM drives WHERE id = ?", "prepare", true),
        next_seq(db, path, "SELECT COALESCE(MAX(seq), 0) + 1 FROM cycles WHERE drive_id = ?",
                 "prepare", true),
        insert_cycle(db, path,
                     "INSERT INTO cycles (drive_id, seq, unit_cycle, rx_realtime, rx_monotonic, "
                     "complete, lost_ranges) VALUES (?, ?, ?, ?, ?, ?, ?)",
                     "prepare", true),
        insert_range(db, path,
                     "INSERT INTO ranges (drive_id, seq, idx, transponder, distance_mm, "
                     "level_db, error) VALUES (?, ?, ?, ?, ?, ?, ?)",
                     "prepare", true),
        update_counters(db, path,
                        "UPDATE drives SET cycles = cycles + ?, ranges = ranges + ?, "
                        "missed_cycles = missed_cycles + ?, lost_ranges = lost_ranges + ? "
                        "WHERE id = ?",
                        "prepare", true) {}

  Statement drive;
  Statement next_seq;
  Statement insert_cycle;
  Statement insert_range;
  Statement update_counters;
};

Store::Store(const std::string& path) : path_(path) {
  check_writable(path);
  const int rc =
      sqlite3_open_v2(path.c_str(), &db_, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE, nullptr);
  try {
    if (db_ == nullptr) {
      throw StoreError(path + ": open: out of memory");
    }
    if (rc != SQLITE_OK) {
      fail("open");
    }
    sqlite3_extended_result_codes(db_, 1);
    sqlite3_busy_timeout(db_, 5000);
    exec("PRAGMA foreign_keys = ON", "enable foreign keys");
    // The first statement that touches the file: a bad file fails here.
    {
      Statement mode(db_, path_, "PRAGMA journal_mode = WAL", "open");
      if (!mode.step("open") || mode.text(0) != "wal") {
        throw_problem(path_, "open", "journal mode is '" + mode.text(0) + "', not 'wal'");
      }
    }
    // SQLite falls back to read-only when the file cannot be opened for
    // writing; the daemon would then fail at its first drive, long after
    // start-up, where the cause is easy to miss.
    if (sqlite3_db_readonly(db_, "main") == 1) {
      const int error_number = sqlite3_system_errno(db_);
      throw_problem(path_, "open",
                    std::string("database is read-only") +
                        (error_number != 0 ? " (" + std::string(std::strerror(error_number)) + ")"
                                           : std::string()));
    }
    // FULL: a commit is on disk before append_cycles returns, in WAL mode
    // too (NORMAL would lose the last commits on power loss).
    exec("PRAGMA synchronous = FULL", "set synchronous mode");
    migrate();
    statements_ = std::make_unique<Statements>(db_, path_);
  } catch (...) {
    sqlite3_close_v2(db_);
    db_ = nullptr;
    throw;
  }
}

Store::~Store() {
  statements_.reset();  // finalized before the connection closes
  sqlite3_close_v2(db_);
}

void Store::fail(const std::string& operation) const {
  throw_sqlite(db_, path_, operation);
}

void Store::exec(const char* sql, const std::string& operation) const {
  exec_sql(db_, path_, sql, operation);
}

void Store::migrate() {
  const int found = schema_version();
  if (found > kSchemaVersion) {
    throw StoreError(path_ + ": database schema version " + std::to_string(found) +
                     " is newer than this program's " + std::to_string(kSchemaVersion) +
                     "; use a newer lprcal");
  }
  for (int version = found + 1; version <= kSchemaVersion; ++version) {
    const std::string operation = "migrate to schema version " + std::to_string(version);
    Transaction transaction(db_, path_, operation, Transaction::kWrite);
    // Another process may have migrated between the check and the lock.
    if (schema_version() >= version) {
      continue;
    }
    exec(kMigrations[version - 1], operation);
    const std::string set_version = "PRAGMA user_version = " + std::to_string(version);
    exec(set_version.c_str(), operation);
    transaction.commit();
  }
}

int Store::schema_version() const {
  Statement select(db_, path_, "PRAGMA user_version", "read schema version");
  if (!select.step("read schema version")) {
    throw_problem(path_, "read schema version", "no result");
  }
  return static_cast<int>(select.integer(0));
}

bool Store::integrity_ok() const {
  Statement check(db_, path_, "PRAGMA integrity_check", "check integrity");
  std::vector<std::string> rows;
  while (check.step("check integrity")) {
    rows.push_back(check.text(0));
  }
  return rows.size() == 1 && rows[0] == "ok";
}

// --- drives

std::int64_t Store::begin_drive(const std::string& name, const std::string& source) {
  const std::string operation = "begin drive";
  Statement insert(db_, path_,
                   "INSERT INTO drives (name, origin, state, source, started_at) "
                   "VALUES (?, 'recorded', 'recording', ?, ?)",
                   operation);
  insert.bind_text(1, name).bind_text(2, source).bind_real(3, realtime_now_s());
  insert.run(operation);
  return sqlite3_last_insert_rowid(db_);
}

void Store::append_cycles(std::int64_t drive_id, const std::vector<CycleRecord>& cycles,
                          std::uint64_t missed_cycles_since_last) {
  const std::string operation = "append cycles to " + id_text("drive", drive_id);
  Statements& s = *statements_;
  // Reused statements may hold the error of a failed earlier call.
  s.drive.reset();
  s.next_seq.reset();
  s.insert_cycle.reset();
  s.insert_range.reset();
  s.update_counters.reset();

  Transaction transaction(db_, path_, operation, Transaction::kWrite);
  s.drive.bind_int(1, drive_id);
  if (!s.drive.step(operation)) {
    throw_problem(path_, operation, "no such " + id_text("drive", drive_id));
  }
  if (s.drive.text(0) != "recorded" || s.drive.text(1) != "recording") {
    throw_problem(path_, operation,
                  id_text("drive", drive_id) + " is " + s.drive.text(0) + " and " +
                      s.drive.text(1) + ", not recording");
  }
  s.drive.reset();
  s.next_seq.bind_int(1, drive_id);
  s.next_seq.step(operation);
  std::int64_t seq = s.next_seq.integer(0);
  s.next_seq.reset();

  std::int64_t ranges = 0;
  std::int64_t lost_ranges = 0;
  for (const CycleRecord& cycle : cycles) {
    s.insert_cycle.bind_int(1, drive_id)
        .bind_int(2, seq)
        .bind_int(3, cycle.cycle)
        .bind_real(4, cycle.rx_realtime_s)
        .bind_real(5, cycle.rx_monotonic_s)
        .bind_int(6, cycle.complete ? 1 : 0)
        .bind_int(7, cycle.lost_ranges);
    s.insert_cycle.run(operation);
    std::int64_t idx = 0;
    for (const RangeRecord& range : cycle.ranges) {
      s.insert_range.bind_int(1, drive_id)
          .bind_int(2, seq)
          .bind_int(3, idx)
          .bind_int(4, range.transponder)
          .bind_int(5, range.distance_mm)
          .bind_int(6, range.level_db)
          .bind_int(7, range.error);
      s.insert_range.run(operation);
      ++idx;
    }
    ranges += idx;
    lost_ranges += cycle.lost_ranges;
    ++seq;
  }
  s.update_counters.bind_int(1, static_cast<std::int64_t>(cycles.size()))
      .bind_int(2, ranges)
      .bind_int(3, static_cast<std::int64_t>(missed_cycles_since_last))
      .bind_int(4, lost_ranges)
      .bind_int(5, drive_id);
  s.update_counters.run(operation);
  transaction.commit();
}

void Store::finish_drive(std::int64_t drive_id, const std::string& state) {
  require_one_of(state, {"complete", "interrupted"}, "finish_drive: state");
  const std::string operation = "finish " + id_text("drive", drive_id);
  Transaction transaction(db_, path_, operation, Transaction::kWrite);
  require_row_state(db_, path_, operation, "drives", "drive", drive_id, "recording");
  Statement update(db_, path_, "UPDATE drives SET state = ?, ended_at = ? WHERE id = ?", operation);
  update.bind_text(1, state).bind_real(2, realtime_now_s()).bind_int(3, drive_id);
  update.run(operation);
  transaction.commit();
}

std::int64_t Store::import_drive(const std::string& name, const Drive& drive) {
  const std::string operation = "import drive";
  std::set<std::int64_t> cycles;
  for (const RangeMeasurement& range : drive.ranges) {
    cycles.insert(range.cycle);
  }
  const double now = realtime_now_s();

  Transaction transaction(db_, path_, operation, Transaction::kWrite);
  Statement insert_drive(db_, path_,
                         "INSERT INTO drives (name, origin, state, source, started_at, ended_at, "
                         "cycles, ranges, has_time, has_level, has_error_code) "
                         "VALUES (?, 'imported', 'complete', ?, ?, ?, ?, ?, ?, ?, ?)",
                         operation);
  insert_drive.bind_text(1, name)
      .bind_text(2, drive.source)
      .bind_real(3, now)
      .bind_real(4, now)
      .bind_int(5, static_cast<std::int64_t>(cycles.size()))
      .bind_int(6, static_cast<std::int64_t>(drive.ranges.size()))
      .bind_int(7, drive.has_time ? 1 : 0)
      .bind_int(8, drive.has_level ? 1 : 0)
      .bind_int(9, drive.has_error_code ? 1 : 0);
  insert_drive.run(operation);
  const std::int64_t drive_id = sqlite3_last_insert_rowid(db_);

  Statement insert_range(db_, path_,
                         "INSERT INTO imported_ranges (drive_id, idx, transponder, range_m, "
                         "cycle, time_s, level_db, error_code, source_line) "
                         "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                         operation);
  std::int64_t idx = 0;
  for (const RangeMeasurement& range : drive.ranges) {
    insert_range.bind_int(1, drive_id)
        .bind_int(2, idx)
        .bind_int(3, range.transponder)
        .bind_real(4, range.range_m)
        .bind_int(5, range.cycle)
        .bind_real(6, range.time_s)  // NaN binds NULL
        .bind_real(7, range.level_db)
        .bind_int(8, range.error_code)
        .bind_int(9, range.source_line);
    insert_range.run(operation);
    ++idx;
  }
  transaction.commit();
  return drive_id;
}

std::vector<DriveInfo> Store::drives() const {
  const std::string operation = "list drives";
  Statement select(db_, path_,
                   (std::string("SELECT ") + kDriveColumns + " FROM drives ORDER BY id").c_str(),
                   operation);
  std::vector<DriveInfo> result;
  while (select.step(operation)) {
    result.push_back(drive_info_from_row(select));
  }
  return result;
}

std::optional<DriveInfo> Store::drive(std::int64_t id) const {
  const std::string operation = "read " + id_text("drive", id);
  Statement select(db_, path_,
                   (std::string("SELECT ") + kDriveColumns + " FROM drives WHERE id = ?").c_str(),
                   operation);
  select.bind_int(1, id);
  if (!select.step(operation)) {
    return std::nullopt;
  }
  return drive_info_from_row(select);
}

std::optional<std::uint32_t> Store::last_unit_cycle(std::int64_t drive_id) const {
  const std::string operation = "read the last cycle of " + id_text("drive", drive_id);
  Statement select(db_, path_,
                   "SELECT unit_cycle FROM cycles WHERE drive_id = ? ORDER BY seq DESC LIMIT 1",
                   operation);
  select.bind_int(1, drive_id);
  if (!select.step(operation)) {
    return std::nullopt;
  }
  return static_cast<std::uint32_t>(select.integer(0));
}

Drive Store::load_drive(std::int64_t drive_id) const {
  const std::string operation = "load " + id_text("drive", drive_id);
  Drive drive;
  bool imported = false;
  {
    Statement select(db_, path_,
                     "SELECT origin, source, has_time, has_level, has_error_code FROM drives "
                     "WHERE id = ?",
                     operation);
    select.bind_int(1, drive_id);
    if (!select.step(operation)) {
      throw_problem(path_, operation, "no such " + id_text("drive", drive_id));
    }
    imported = select.text(0) == "imported";
    drive.source = select.text(1);
    drive.has_time = select.integer(2) != 0;
    drive.has_level = select.integer(3) != 0;
    drive.has_error_code = select.integer(4) != 0;
  }
  if (!imported) {
    return drive_from_cycles(load_cycles(drive_id),
                             "store:" + path_ + "#drive=" + std::to_string(drive_id));
  }
  Statement select(db_, path_,
                   "SELECT transponder, range_m, cycle, time_s, level_db, error_code, "
                   "source_line FROM imported_ranges WHERE drive_id = ? ORDER BY idx",
                   operation);
  select.bind_int(1, drive_id);
  while (select.step(operation)) {
    RangeMeasurement range;
    range.transponder = static_cast<int>(select.integer(0));
    range.range_m = select.real(1);
    range.cycle = select.integer(2);
    range.time_s = select.real_or_nan(3);
    range.level_db = select.real_or_nan(4);
    range.error_code = static_cast<int>(select.integer(5));
    range.source_line = static_cast<int>(select.integer(6));
    drive.ranges.push_back(range);
  }
  return drive;
}

std::vector<CycleRecord> Store::load_cycles(std::int64_t drive_id) const {
  const std::string operation = "load cycles of " + id_text("drive", drive_id);
  // One snapshot for the three queries: a writer in another thread or
  // process cannot add cycles between them.
  Transaction transaction(db_, path_, operation, Transaction::kRead);
  std::vector<CycleRecord> result;
  {
    Statement select(db_, path_, "SELECT cycles FROM drives WHERE id = ?", operation);
    select.bind_int(1, drive_id);
    if (!select.step(operation)) {
      throw_problem(path_, operation, "no such " + id_text("drive", drive_id));
    }
    result.reserve(static_cast<std::size_t>(select.integer(0)));
  }
  Statement cycles(db_, path_,
                   "SELECT seq, unit_cycle, rx_realtime, rx_monotonic, complete, lost_ranges "
                   "FROM cycles WHERE drive_id = ? ORDER BY seq",
                   operation);
  Statement ranges(db_, path_,
                   "SELECT seq, transponder, distance_mm, level_db, error FROM ranges "
                   "WHERE drive_id = ? ORDER BY seq, idx",
                   operation);
  cycles.bind_int(1, drive_id);
  ranges.bind_int(1, drive_id);
  // Both are in seq order: walk them side by side.
  bool range_ready = ranges.step(operation);
  while (cycles.step(operation)) {
    const std::int64_t seq = cycles.integer(0);
    CycleRecord cycle;
    cycle.cycle = static_cast<std::uint32_t>(cycles.integer(1));
    cycle.rx_realtime_s = cycles.real(2);
    cycle.rx_monotonic_s = cycles.real(3);
    cycle.complete = cycles.integer(4) != 0;
    cycle.lost_ranges = static_cast<std::uint32_t>(cycles.integer(5));
    while (range_ready && ranges.integer(0) == seq) {
      RangeRecord range;
      range.transponder = static_cast<std::uint16_t>(ranges.integer(1));
      range.distance_mm = static_cast<std::uint32_t>(ranges.integer(2));
      range.level_db = static_cast<std::int8_t>(ranges.integer(3));
      range.error = static_cast<std::uint8_t>(ranges.integer(4));
      cycle.ranges.push_back(range);
      range_ready = ranges.step(operation);
    }
    result.push_back(std::move(cycle));
  }
  transaction.commit();
  return result;
}

// --- calibrations

std::int64_t Store::begin_calibration(std::int64_t drive_id, const std::string& site_source,
                                      const std::string& site_text, const std::string& options_json,
                                      const std::string& program_version) {
  const std::string operation = "begin calibration of " + id_text("drive", drive_id);
  Transaction transaction(db_, path_, operation, Transaction::kWrite);
  if (!drive(drive_id)) {
    throw_problem(path_, operation, "no such " + id_text("drive", drive_id));
  }
  Statement insert(db_, path_,
                   "INSERT INTO calibrations (drive_id, state, started_at, program_version, "
                   "site_source, site_text, options_json) VALUES (?, 'running', ?, ?, ?, ?, ?)",
                   operation);
  insert.bind_int(1, drive_id)
      .bind_real(2, realtime_now_s())
      .bind_text(3, program_version)
      .bind_text(4, site_source)
      .bind_text(5, site_text)
      .bind_text(6, options_json);
  insert.run(operation);
  const std::int64_t id = sqlite3_last_insert_rowid(db_);
  transaction.commit();
  return id;
}

void Store::finish_calibration(std::int64_t id, const std::string& state,
                               const std::string& summary_line, const std::string& survey_json,
                               bool usable, bool all_ok) {
  require_one_of(state, {"done", "failed", "cancelled", "interrupted"},
                 "finish_calibration: state");
  const std::string operation = "finish " + id_text("calibration", id);
  Transaction transaction(db_, path_, operation, Transaction::kWrite);
  require_row_state(db_, path_, operation, "calibrations", "calibration", id, "running");
  Statement update(db_, path_,
                   "UPDATE calibrations SET state = ?, finished_at = ?, summary_line = ?, "
                   "survey_json = ?, usable = ?, all_ok = ? WHERE id = ?",
                   operation);
  update.bind_text(1, state)
      .bind_real(2, realtime_now_s())
      .bind_text(3, summary_line)
      .bind_text(4, survey_json)
      .bind_int(5, usable ? 1 : 0)
      .bind_int(6, all_ok ? 1 : 0)
      .bind_int(7, id);
  update.run(operation);
  transaction.commit();
}

std::vector<CalibrationRecord> Store::calibrations() const {
  const std::string operation = "list calibrations";
  Statement select(db_, path_, (calibration_select(false) + " ORDER BY id").c_str(), operation);
  std::vector<CalibrationRecord> result;
  while (select.step(operation)) {
    result.push_back(calibration_from_row(select));
  }
  return result;
}

std::optional<CalibrationRecord> Store::calibration(std::int64_t id) const {
  const std::string operation = "read " + id_text("calibration", id);
  Statement select(db_, path_, (calibration_select(true) + " WHERE id = ?").c_str(), operation);
  select.bind_int(1, id);
  if (!select.step(operation)) {
    return std::nullopt;
  }
  return calibration_from_row(select);
}

// --- table writes

std::int64_t Store::begin_table_write(std::int64_t calibration_id, const std::string& kind,
                                      const TransponderTable& previous,
                                      const TransponderTable& written) {
  require_one_of(kind, {"write", "rollback"}, "begin_table_write: kind");
  if (kind == "write" && calibration_id == 0) {
    throw std::invalid_argument("begin_table_write: a write needs its calibration");
  }
  const std::string operation = "begin table " + kind;
  Transaction transaction(db_, path_, operation, Transaction::kWrite);
  if (calibration_id != 0 && !calibration(calibration_id)) {
    throw_problem(path_, operation, "no such " + id_text("calibration", calibration_id));
  }
  Statement insert(db_, path_,
                   "INSERT INTO table_writes (calibration_id, kind, state, started_at, "
                   "previous_table, written_table, previous_crc, written_crc) "
                   "VALUES (?, ?, 'writing', ?, ?, ?, ?, ?)",
                   operation);
  if (calibration_id == 0) {
    insert.bind_null(1);
  } else {
    insert.bind_int(1, calibration_id);
  }
  insert.bind_text(2, kind)
      .bind_real(3, realtime_now_s())
      .bind_blob(4, serialize_table(previous))
      .bind_blob(5, serialize_table(written))
      .bind_int(6, table_crc(previous))
      .bind_int(7, table_crc(written));
  insert.run(operation);
  const std::int64_t id = sqlite3_last_insert_rowid(db_);
  transaction.commit();
  return id;
}

void Store::finish_table_write(std::int64_t id, const std::string& state,
                               const std::string& message) {
  require_one_of(state, {"verified", "failed", "interrupted"}, "finish_table_write: state");
  const std::string operation = "finish " + id_text("table write", id);
  Transaction transaction(db_, path_, operation, Transaction::kWrite);
  require_row_state(db_, path_, operation, "table_writes", "table write", id, "writing");
  Statement update(db_, path_,
                   "UPDATE table_writes SET state = ?, finished_at = ?, message = ? WHERE id = ?",
                   operation);
  update.bind_text(1, state).bind_real(2, realtime_now_s()).bind_text(3, message).bind_int(4, id);
  update.run(operation);
  transaction.commit();
}

std::vector<TableWriteRecord> Store::table_writes() const {
  const std::string operation = "list table writes";
  Statement select(db_, path_, (std::string(kTableWriteSelect) + " ORDER BY id").c_str(),
                   operation);
  std::vector<TableWriteRecord> result;
  while (select.step(operation)) {
    result.push_back(table_write_from_row(select, path_));
  }
  return result;
}

std::optional<TableWriteRecord> Store::table_write(std::int64_t id) const {
  const std::string operation = "read " + id_text("table write", id);
  Statement select(db_, path_, (std::string(kTableWriteSelect) + " WHERE id = ?").c_str(),
                   operation);
  select.bind_int(1, id);
  if (!select.step(operation)) {
    return std::nullopt;
  }
  return table_write_from_row(select, path_);
}

// --- daemon state

DaemonState Store::load_state() const {
  const std::string operation = "read daemon state";
  Statement select(db_, path_,
                   "SELECT state, detail, drive_id, calibration_id, updated_at FROM daemon_state "
                   "WHERE id = 1",
                   operation);
  if (!select.step(operation)) {
    throw_problem(path_, operation, "the daemon_state row is missing");
  }
  DaemonState state;
  state.state = select.text(0);
  state.detail = select.text(1);
  state.drive_id = select.integer(2);
  state.calibration_id = select.integer(3);
  state.updated_at = select.real(4);
  return state;
}

void Store::save_state(const DaemonState& state) {
  const std::string operation = "save daemon state";
  Statement update(db_, path_,
                   "UPDATE daemon_state SET state = ?, detail = ?, drive_id = ?, "
                   "calibration_id = ?, updated_at = ? WHERE id = 1",
                   operation);
  update.bind_text(1, state.state)
      .bind_text(2, state.detail)
      .bind_int(3, state.drive_id)
      .bind_int(4, state.calibration_id)
      .bind_real(5, state.updated_at != 0.0 ? state.updated_at : realtime_now_s());
  update.run(operation);
}

std::string Store::recover_after_restart(bool keep_recording_drive) {
  const std::string operation = "recover after restart";
  const double now = realtime_now_s();
  Transaction transaction(db_, path_, operation, Transaction::kWrite);
  const DaemonState state = load_state();
  std::vector<std::string> account;

  std::vector<std::int64_t> ids;
  {
    Statement select(db_, path_, "SELECT id FROM drives WHERE state = 'recording' ORDER BY id",
                     operation);
    while (select.step(operation)) {
      ids.push_back(select.integer(0));
    }
  }
  // A drive ends where its last cycle arrived, not when the daemon came back.
  Statement interrupt_drive(db_, path_,
                            "UPDATE drives SET state = 'interrupted', ended_at = COALESCE("
                            "(SELECT rx_realtime FROM cycles WHERE drive_id = drives.id "
                            "ORDER BY seq DESC LIMIT 1), started_at) WHERE id = ?",
                            operation);
  for (const std::int64_t id : ids) {
    if (keep_recording_drive && id == state.drive_id) {
      continue;
    }
    interrupt_drive.bind_int(1, id);
    interrupt_drive.run(operation);
    account.push_back(id_text("drive", id) + " interrupted");
  }

  ids.clear();
  {
    Statement select(db_, path_, "SELECT id FROM calibrations WHERE state = 'running' ORDER BY id",
                     operation);
    while (select.step(operation)) {
      ids.push_back(select.integer(0));
    }
  }
  Statement interrupt_calibration(
      db_, path_,
      "UPDATE calibrations SET state = 'interrupted', finished_at = ?, summary_line = "
      "'interrupted: the daemon stopped before the calibration finished' WHERE id = ?",
      operation);
  for (const std::int64_t id : ids) {
    interrupt_calibration.bind_real(1, now).bind_int(2, id);
    interrupt_calibration.run(operation);
    account.push_back(id_text("calibration", id) + " interrupted");
  }

  ids.clear();
  {
    Statement select(db_, path_, "SELECT id FROM table_writes WHERE state = 'writing' ORDER BY id",
                     operation);
    while (select.step(operation)) {
      ids.push_back(select.integer(0));
    }
  }
  Statement interrupt_write(db_, path_,
                            "UPDATE table_writes SET state = 'interrupted', finished_at = ?, "
                            "message = 'interrupted: the daemon stopped during the write; the "
                            "unit''s table is unknown until read back' WHERE id = ?",
                            operation);
  for (const std::int64_t id : ids) {
    interrupt_write.bind_real(1, now).bind_int(2, id);
    interrupt_write.run(operation);
    account.push_back(id_text("table write", id) + " interrupted");
  }
  transaction.commit();

  if (account.empty()) {
    return "";
  }
  std::string line = "recovered: ";
  for (std::size_t i = 0; i < account.size(); ++i) {
    line += (i == 0 ? "" : ", ") + account[i];
  }
  return line;
}

}  // namespace lprcal
