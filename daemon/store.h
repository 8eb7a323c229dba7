#pragma once
// The daemon's durable state: one SQLite database (WAL, synchronous=FULL),
// schema versioned by PRAGMA user_version with forward migrations. Every
// mutation is one transaction, so a kill at any moment leaves the last
// committed state and nothing half-written. Not thread-safe: one Store per
// thread (SQLite allows a reader thread beside the writer in WAL mode).
//
// Errors: anything the database or the disk refuses, and a request that
// does not fit the stored state (no such drive, a drive no longer
// recording), is a StoreError; a state or kind name outside the ones listed
// below is a programming error, std::invalid_argument.

#include <cstdint>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "lprcal/drive.h"
#include "lprcal/frames.h"

struct sqlite3;

namespace lprcal {

// One line: "PATH: OPERATION: PROBLEM", the problem being SQLite's message
// (with errno's text for I/O errors, e.g. "database or disk is full (No
// space left on device)") or the store's own ("no such drive 7").
class StoreError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct DriveInfo {
  std::int64_t id = 0;
  std::string name;
  std::string origin;       // "recorded" | "imported"
  std::string state;        // "recording" | "complete" | "interrupted"
  std::string source;       // transport kind and address, or the imported file's name
  double started_at = 0.0;  // unix time
  double ended_at = 0.0;    // 0 while recording
  std::int64_t cycles = 0;
  std::int64_t ranges = 0;
  std::int64_t missed_cycles = 0;
  std::int64_t lost_ranges = 0;
};

struct CalibrationRecord {
  std::int64_t id = 0;
  std::int64_t drive_id = 0;
  std::string state;  // "running" | "done" | "failed" | "cancelled" | "interrupted"
  double started_at = 0.0;
  double finished_at = 0.0;
  std::string program_version;
  std::string site_source;   // site file path as configured
  std::string site_text;     // the site file's content at calibration time
  std::string options_json;  // solver options used
  std::string summary_line;  // Summary::one_line() or the error
  std::string survey_json;   // the whole Survey (survey_json.h), "" unless done
  bool usable = false;       // summary.usable()
  bool all_ok = false;       // every transponder ok or known
};

struct TableWriteRecord {
  std::int64_t id = 0;
  std::int64_t calibration_id = 0;  // 0 for a rollback
  std::string kind;                 // "write" | "rollback"
  std::string state;                // "writing" | "verified" | "failed" | "interrupted"
  double started_at = 0.0;
  double finished_at = 0.0;
  TransponderTable previous;  // what the unit held before (read from it)
  TransponderTable written;   // what was sent
  std::uint32_t previous_crc = 0;
  std::uint32_t written_crc = 0;
  std::string message;  // outcome, one line
};

struct DaemonState {
  std::string state = "idle";       // idle|recording|calibrating|calibrated|writing|written|failed
  std::string detail;               // one line: why failed, what is recorded, ...
  std::int64_t drive_id = 0;        // drive being recorded / last recorded
  std::int64_t calibration_id = 0;  // last calibration
  double updated_at = 0.0;
};

class Store {
 public:
  // Opens or creates the database; applies migrations up to kSchemaVersion in
  // one transaction each; refuses a database newer than this program, and one
  // it could only read (file or directory not writable, read-only file system).
  explicit Store(const std::string& path);
  ~Store();
  Store(const Store&) = delete;
  Store& operator=(const Store&) = delete;

  static constexpr int kSchemaVersion = 1;
  int schema_version() const;
  const std::string& path() const { return path_; }
  // PRAGMA integrity_check == "ok".
  bool integrity_ok() const;

  // --- drives
  std::int64_t begin_drive(const std::string& name, const std::string& source);
  // Appends cycles in arrival order, one transaction (the recorder calls this
  // at most every second). Updates the drive's counters. Only a recorded
  // drive that is still recording takes cycles.
  void append_cycles(std::int64_t drive_id, const std::vector<CycleRecord>& cycles,
                     std::uint64_t missed_cycles_since_last);
  // complete|interrupted; the drive must be recording.
  void finish_drive(std::int64_t drive_id, const std::string& state);
  // Stores the rows as they are (state complete, source = drive.source).
  std::int64_t import_drive(const std::string& name, const Drive& drive);
  std::vector<DriveInfo> drives() const;
  std::optional<DriveInfo> drive(std::int64_t id) const;
  // The unit's cycle counter of the last stored cycle (to resume without
  // duplicates after a restart), if any.
  std::optional<std::uint32_t> last_unit_cycle(std::int64_t drive_id) const;
  // The drive as the solver sees it: for recorded drives drive_from_cycles
  // with the source "store:PATH#drive=ID"; for imported ones the rows
  // unchanged, bit for bit, with the imported file's name as source.
  Drive load_drive(std::int64_t drive_id) const;
  // A recorded drive's cycles in arrival order, bit for bit as appended.
  std::vector<CycleRecord> load_cycles(std::int64_t drive_id) const;

  // --- calibrations
  std::int64_t begin_calibration(std::int64_t drive_id, const std::string& site_source,
                                 const std::string& site_text, const std::string& options_json,
                                 const std::string& program_version);
  // done|failed|cancelled|interrupted; the calibration must be running.
  void finish_calibration(std::int64_t id, const std::string& state,
                          const std::string& summary_line, const std::string& survey_json,
                          bool usable, bool all_ok);
  std::vector<CalibrationRecord> calibrations() const;  // without survey_json / site_text
  std::optional<CalibrationRecord> calibration(std::int64_t id) const;  // everything

  // --- table writes
  // kind write|rollback; a write names its calibration, a rollback may give 0.
  // The CRCs are table_crc of the two tables.
  std::int64_t begin_table_write(std::int64_t calibration_id, const std::string& kind,
                                 const TransponderTable& previous, const TransponderTable& written);
  // verified|failed|interrupted; the write must be writing.
  void finish_table_write(std::int64_t id, const std::string& state, const std::string& message);
  std::vector<TableWriteRecord> table_writes() const;
  std::optional<TableWriteRecord> table_write(std::int64_t id) const;

  // --- the daemon's state machine, persisted across restarts
  DaemonState load_state() const;
  // Stores `state` as given; an updated_at of 0 is stamped with the current time.
  void save_state(const DaemonState& state);

  // Marks what a killed daemon left running (drives recording, calibrations
  // running, writes writing) as interrupted, in one transaction; returns a
  // one-line account ("recovered: drive 3 interrupted, calibration 2
  // interrupted"), "" if nothing was left. keep_recording_drive: the drive
  // of load_state().drive_id stays recording, to be resumed. An interrupted
  // drive's ended_at is its last cycle's receive time. The DaemonState is
  // not touched: what the daemon's state becomes is the daemon's decision.
  std::string recover_after_restart(bool keep_recording_drive);

 private:
  struct Statements;  // prepared once, reused by append_cycles (store.cc)

  [[noreturn]] void fail(const std::string& operation) const;
  void exec(const char* sql, const std::string& operation) const;
  void migrate();

  std::string path_;
  sqlite3* db_ = nullptr;
  std::unique_ptr<Statements> statements_;
};

}  // namespace lprcal
