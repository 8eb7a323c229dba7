#pragma once
// Drive simulator: a site, a drive over it and the truth, with the error
// sources a real LPR drive shows.

#include <cstdint>
#include <string>
#include <vector>

#include "lprcal/drive.h"
#include "lprcal/io.h"
#include "lprcal/site.h"

namespace lprcal {

// kPort: the speed benchmark's large site (200 000 cycles, about 600 transponders).
enum class SiteKind { kHall, kLoop, kSeed, kStraight, kPort };
const char* to_string(SiteKind kind);
bool parse_site_kind(const std::string& text, SiteKind* kind);

struct SimulationOptions {
  SiteKind kind = SiteKind::kLoop;
  std::uint64_t seed = 1;
  double range_sigma_m = 0.03;
  double max_range_m = 100.0;
  int min_visible = 5;  // transponders answering per cycle
  int max_visible = 8;
  double dropout_probability = 0.05;
  double multipath_fraction = 0.05;  // fraction of ranges inside a multipath burst
  double multipath_min_m = 0.3;
  double multipath_max_m = 4.0;
  double gross_outlier_probability = 0.001;
  double unit_error_probability = 0.002;  // ranges the unit flags with error_code != 0
  // Known coordinates of the site. false: transponder A fully, B by x, C by y, which fixes the
  // frame including its mirror image. true: the paper's example, A fully and B, C by y only;
  // the mirror image about the vertical through A stays open (the solver rejects such a site).
  bool paper_known_coordinates = false;
  // A fully asynchronous log (docs/simulator.md): every range at its own
  // instant, polled one after another across the cycle, no cycle column.
  bool asynchronous = false;
};

struct Simulation {
  Site site;
  Drive drive;
  std::vector<TruePosition> truth;             // transponder id, x, y
  std::vector<TruePosition> truth_trajectory;  // cycle, time, x, y
};

Simulation simulate(const SimulationOptions& options);

}  // namespace lprcal
