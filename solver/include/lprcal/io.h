#pragma once
// The file formats of docs/formats.md. Readers throw InputError naming file,
// line and field. Writers are atomic: tmp file, fsync, rename; on failure the
// destination is left as it was and std::system_error names the path.

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "lprcal/drive.h"
#include "lprcal/site.h"
#include "lprcal/survey.h"

namespace lprcal {

Drive read_drive_csv(const std::string& path);
Drive parse_drive_csv(const std::string& text, const std::string& source_name);

// Several drives of one site (different days or vehicles) as one drive for
// one solve: the cycles of each are kept apart, renumbered to follow those of
// the drive before, and the times moved to start a minute after the drive
// before ended, so nothing that works along a drive (the range series, the
// growth of the start values, the motion correction) joins two drives.
// `cycle_shift` (if given) receives, per drive, the merged number of the
// drive's first cycle minus its own (add it to a cycle of the drive to find
// it in the merged one). The merged drive's `parts` name each drive and its
// cycles. Throws InputError naming an asynchronous drive (no
// cycle column) among several: those are solved alone.
Drive merge_drives(const std::vector<Drive>& drives,
                   std::vector<std::int64_t>* cycle_shift = nullptr);

Site read_site_toml(const std::string& path);
Site parse_site_toml(const std::string& text, const std::string& source_name);

std::string format_table_csv(const Survey& survey);
// A transponder table as format_table_csv writes it (an earlier calibration,
// to compare with). Required columns: transponder, x_m, y_m; the others are
// read when present. An empty x_m or y_m is a transponder without position.
std::vector<TransponderResult> parse_table_csv(const std::string& text,
                                               const std::string& source_name);
std::vector<TransponderResult> read_table_csv(const std::string& path);
// The priors of `lprcal solve --prior` from such a table: rows ok, poor or
// known with both sigmas >= 0 (0: the coordinate was held exactly there and
// is held exactly again; missing or negative: an InputError naming line and field);
// ambiguous and unobservable rows are skipped with a line in `notes`.
std::vector<TransponderPrior> parse_prior_csv(const std::string& text,
                                              const std::string& source_name,
                                              std::vector<std::string>* notes);
std::vector<TransponderPrior> read_prior_csv(const std::string& path,
                                             std::vector<std::string>* notes);
std::string format_trajectory_csv(const Survey& survey);
// calibration.json: Survey::range_calibration (docs/formats.md), one object per estimate.
std::string format_calibration_json(const Survey& survey);
std::string format_drive_csv(const Drive& drive);
std::string format_site_toml(const Site& site);

struct TruePosition {
  long long key = 0;  // transponder id or cycle
  double time_s = kNotGiven;
  double x_m = 0.0;
  double y_m = 0.0;
};
// truth.csv: transponder,x_m,y_m ; truth_trajectory.csv: cycle,time_s,x_m,y_m
std::vector<TruePosition> read_truth_csv(const std::string& path);
std::string format_truth_csv(const std::vector<TruePosition>& truth);
std::string format_truth_trajectory_csv(const std::vector<TruePosition>& trajectory);

// Writes `content` to `path` atomically (tmp in the same directory, fsync, rename, fsync dir).
void write_file_atomic(const std::string& path, const std::string& content);
// Several outputs of one run, all or none: every tmp file is written and
// synced before the first rename. (Only a failing rename itself, after the
// others succeeded, can leave a mix; that needs a failing file system.)
void write_files_atomic(const std::vector<std::pair<std::string, std::string>>& files);
std::string read_file(const std::string& path);  // throws InputError(path, 0, "", strerror)

}  // namespace lprcal
