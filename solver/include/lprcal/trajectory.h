#pragma once
// Continuous-time survey: asynchronous ranges (every range its own instant),
// optional wheel or drive odometry, and the free frame. The antenna path is a
// chain of poses at knots; a range is predicted from the path interpolated
// at its own time (docs/solver.md, "Asynchronous ranges and odometry").

#include <string>
#include <vector>

#include "lprcal/drive.h"
#include "lprcal/site.h"
#include "lprcal/survey.h"

namespace lprcal {

// One row of an odometry log: the motion since the previous row.
struct OdometryStep {
  double time_s = 0.0;              // end of the step
  double distance_m = 0.0;          // travelled, >= 0 (forwards or backwards alike)
  double heading_change_rad = 0.0;  // counter-clockwise positive
  int source_line = 0;
};

struct Odometry {
  std::string source;
  std::vector<OdometryStep> steps;  // sorted by time_s
};

// odometry.csv: time_s,distance_m,heading_change_rad (docs/formats.md). Rows
// out of time order are sorted; a time that appears twice, a negative
// distance or a heading change beyond pi is an InputError naming file, line
// and field.
Odometry parse_odometry_csv(const std::string& text, const std::string& source_name);
Odometry read_odometry_csv(const std::string& path);

// Settings of the continuous-time model; the defaults suit a vehicle at
// walking to driving speed with encoders of a few per cent.
struct TrajectoryOptions {
  // Time between knots of the path; 0 chooses it from the data rate and the
  // speed (docs/solver.md).
  double knot_spacing_s = 0.0;
  // Odometry noise per knot interval: sigma of the travelled distance is
  // distance_sigma_m + distance_sigma_fraction * distance; the heading change
  // has heading_sigma_rad + heading_sigma_per_m * distance.
  double odometry_distance_sigma_m = 0.05;
  double odometry_distance_sigma_fraction = 0.10;
  double odometry_heading_sigma_rad = 0.002;
  double odometry_heading_sigma_per_m = 0.01;
  // false: the odometry only gives the start values (dead reckoning) and does
  // not enter the solve (a validation of the ranges alone).
  bool odometry_residuals = true;
  // Motion prior where no odometry is given: white-noise acceleration of this
  // spectral density, m/s^2 per sqrt(Hz).
  double acceleration_sigma = 0.5;

  std::string validate() const;  // empty if valid, else "field: what is wrong"
};

// A surveyed point to fit the free frame to (align.csv: transponder,x_m,y_m).
struct AlignmentPoint {
  int id = 0;
  double x_m = 0.0;
  double y_m = 0.0;
  int source_line = 0;
};
std::vector<AlignmentPoint> parse_alignment_csv(const std::string& text,
                                                const std::string& source_name);
std::vector<AlignmentPoint> read_alignment_csv(const std::string& path);

enum class AlignmentModel {
  kRigid,    // rotation and translation
  kHelmert,  // rotation, translation and one scale factor
};

struct AlignmentResidual {
  int id = 0;
  double dx_m = 0.0;  // aligned minus surveyed
  double dy_m = 0.0;
};

struct AlignmentResult {
  AlignmentModel model = AlignmentModel::kRigid;
  double rotation_rad = 0.0;
  double scale = 1.0;
  double tx_m = 0.0;
  double ty_m = 0.0;
  bool mirrored = false;  // the survey's handedness was the opposite of the points'
  std::vector<AlignmentResidual> residuals;
  double rms_m = 0.0;
};

// Fits the located transponders of `survey` to `points` (least squares, at
// least two common transponders for rigid, three for Helmert, the mirror image
// allowed only where the survey's handedness is free) and moves the survey's
// transponders, covariances and trajectory into the points' frame. Throws
// InputError naming `source` when too few points match.
AlignmentResult align_survey(const std::vector<AlignmentPoint>& points, AlignmentModel model,
                             bool handedness_free, const std::string& source, Survey* survey);

}  // namespace lprcal
