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
// kTerminal: its largest, the port's road grid scaled up (10^6 cycles, about 2000 transponders).
enum class SiteKind { kHall, kLoop, kSeed, kStraight, kPort, kTerminal };
const char* to_string(SiteKind kind);
bool parse_site_kind(const std::string& text, SiteKind* kind);

struct SimulationOptions {
  SiteKind kind = SiteKind::kLoop;
  std::uint64_t seed = 1;
  // 0: the seed's own. Otherwise the ranges' noise, multipath bursts and
  // outliers are drawn from this seed on the seed's site and drive: another
  // draw of the same survey, to measure an estimator over many.
  std::uint64_t noise_seed = 0;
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
  // Constant range errors of the unit: measured = range_scale * true + range_offset_m (+ noise
  // and multipath). A site with either gets the matching [calibration] entry.
  double range_offset_m = 0.0;
  double range_scale = 1.0;
  // Share of the cycle period over which the transponders answering in a cycle are polled one
  // after another, in id order (0: all at the cycle's instant). Each range then has its own
  // time_s and is measured from where the antenna is at that instant; the cycle keeps its number.
  double poll_share = 0.0;
  // Known coordinates of the site. false: transponder A fully, B by x, C by y, which fixes the
  // frame including its mirror image. true: the paper's example, A fully and B, C by y only;
  // the mirror image about the vertical through A stays open (the solver rejects such a site).
  bool paper_known_coordinates = false;
  // A fully asynchronous log (docs/simulator.md): every range at its own
  // instant, polled one after another across the cycle, no cycle column.
  bool asynchronous = false;
  // 0: the site kind's own drive. Otherwise the same route in this many cycles (driven faster):
  // the benchmark's smaller port-like cases, to see how the solve grows with the drive.
  int cycles = 0;
};

// Named sets of real-world effects (docs/simulator.md): "default" (the options' defaults),
// "clean" (noise only), "real" (offset 0.2 m, scale 1.002, polling over 80 % of the cycle,
// multipath in 10 % of the ranges, 0.5 % gross outliers). Sets the error fields of `options`,
// leaving kind, seed and sigma; false for an unknown name.
bool apply_effects(const std::string& name, SimulationOptions* options);

struct Simulation {
  Site site;
  Drive drive;
  std::vector<TruePosition> truth;             // transponder id, x, y
  std::vector<TruePosition> truth_trajectory;  // cycle, time, x, y
};

Simulation simulate(const SimulationOptions& options);

}  // namespace lprcal
