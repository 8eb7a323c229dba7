#pragma once
// Start values from the ranges alone. The drive is grown from a small block
// of transponders seen together from well-spread positions (closed-form TOA
// factorisation, then refined), alternately locating positions from located
// transponders (consecutive cycles are close: the previous position is the
// start) and transponders from located positions, with periodic joint
// refinement and mirror tests. The result is then moved into the site frame
// by the rigid motion (and mirror) that best fits the known coordinates.

#include <memory>
#include <string>
#include <vector>

#include "problem.h"

namespace lprcal::internal {

struct StartOptions {
  double range_sigma_m = 0.03;
  int threads = 1;
  // Which seed block to grow from: 0 the best spread one, 1 the best one that
  // shares no transponder with it, and so on. A retry after an inconsistent
  // result starts elsewhere in the drive.
  int attempt = 0;
  // Long drives are started on a thinned drive: one cycle in `stride`, the
  // one with the most ranges of its stretch, so that the start sees about
  // max(max_start_cycles, kStartCyclesPerTransponder x transponders) cycles;
  // every other cycle is then placed from the transponders it ranges. The
  // start's growth costs about the located drive times its rounds, the
  // placement one fit per cycle. 0: never thin.
  int max_start_cycles = 20000;
  // The site estimates a range scale: the start, grown on ranges that carry
  // it, is aligned to the known coordinates by a similarity where they
  // overdetermine one (five values or more), not by a rigid motion.
  bool fit_scale = false;
};

// Cycles per transponder a thinned start keeps at least. On the container
// terminal's 10^6 cycles, 25 (stride 19) cost 0.19 mm RMS against the
// unthinned start (2.72 against 2.53 mm), 33 (stride 14) nothing (2.530 mm);
// the port's stride stays 10 (docs/performance.md).
constexpr int kStartCyclesPerTransponder = 33;

// 1 where the drive is short enough to start on whole, else the stride.
int start_cycle_stride(int cycles, int transponders, int max_start_cycles);

// Solved blocks, kept between attempts on the same problem.
struct BlockCache;
struct BlockCacheDeleter {
  void operator()(BlockCache* cache) const;
};
using BlockCachePtr = std::unique_ptr<BlockCache, BlockCacheDeleter>;

// Transponders that lost more than `share` of their ranges in the residual
// test sit in a wrong local minimum more often than in a burst of multipath:
// each is located afresh from all located positions that see it (mirror
// image included) and moved there if that fits its ranges better. Returns the
// number moved.
int relocate_mostly_rejected(const Problem& problem, const std::vector<char>& allowed, double share,
                             double loss_scale_m, State* state);

// The same for positions: a cycle that lost more than `share` of its ranges is
// located afresh from all of them and moved where more of them agree; the
// ranges of a moved cycle are allowed again (the caller re-tests them). The
// cycles are split over `threads` (SolveOptions::threads' meaning).
int relocate_mostly_rejected_positions(const Problem& problem, std::vector<char>* allowed,
                                       double share, double loss_scale_m, State* state,
                                       int threads = 1);

// Rigid motion (or similarity, with `fit_scale` and five known values or
// more), optionally mirrored, that best maps `state` onto the known
// coordinates; applied to the state. Reports the rms misfit of the known
// values, and that of the best motion with the other handedness: if both fit,
// the known coordinates do not decide the mirror image.
struct Alignment {
  double rms_m = 0.0;
  double other_mirror_rms_m = 0.0;
  // Whether a similarity aligned it (StartOptions::fit_scale), and its scale.
  bool scaled = false;
  double scale = 1.0;
};

// How far from 1 the similarity of a start with a range scale may scale it:
// ten times what an antenna delay line or a clock's drift gives (a few
// 1e-4), and far below what a misplaced cluster needs to look right.
constexpr double kMaxStartRangeScaleError = 0.01;

struct StartResult {
  bool ok = false;
  std::string message;
  int transponders_located = 0;
  int cycles_located = 0;
  Alignment alignment;           // misfit of the known coordinates after alignment
  int good_blocks = 0;           // blocks solved and accepted
  int joined_transponders = 0;   // placed by joining blocks, before the growth
  bool no_further_seed = false;  // the attempt asked for has no seed block left
  // Refinements between growth rounds: over a window of the drive (what the
  // round changed), or over the whole located drive.
  int windowed_growth_refinements = 0;
  int whole_growth_refinements = 0;
  // 1, or the stride of the thinned drive the start ran on; then the
  // transponders and cycles the placement after it added.
  int start_stride = 1;
  int placed_cycles = 0;
  int placed_transponders = 0;
  // Transponders with a known coordinate whose side the growth left
  // undecided, with the other side's fit (in the start's own frame): the
  // known coordinates choose between the two.
  std::vector<std::pair<int, Vec2>> known_side_alternatives;
};

StartResult compute_start_values(const Problem& problem, const std::vector<char>& obs_allowed,
                                 const StartOptions& options, State* state,
                                 BlockCachePtr* cache = nullptr);

// Places every cycle not yet located from the located transponders it
// ranges, from where its neighbours' line puts it or by multilateration
// alone, whichever more of its ranges agree with (three at least). With
// `prediction_first`, a cycle whose every range, or every range but one
// (four at least), agrees with the neighbours' line is placed there without
// the multilateration: the cycles between a thinned start's, whose
// neighbours are a cycle away. Returns the number
// placed. On `threads` (0: every core), in stretches of the drive; the
// placements do not depend on the thread count.
int locate_missing_positions(const Problem& problem, const std::vector<char>& allowed, double sigma,
                             State* state, bool prediction_first = false, int threads = 1);

// Locates each transponder not yet located from every located position that
// sees it, by the growth's own test (six positions or more, spread along
// their line, a cross-range sigma under 0.5 m): after a thinned start, those
// its cycles saw too rarely. Returns the number located.
int locate_transponders_from_positions(const Problem& problem, const std::vector<char>& allowed,
                                       double sigma, State* state);

// Mirror test: each free transponder is re-fitted (positions held) from its
// mirror image about the line of the positions that see it; kept where that
// lowers the robust cost. Returns the number of transponders flipped, which
// does not depend on `threads` (0: every core).
int flip_mirrored_transponders(const Problem& problem, const std::vector<char>& obs_allowed,
                               double loss_scale_m, State* state, int threads = 1);

Alignment align_to_known_coordinates(const Problem& problem, State* state, bool fit_scale = false);

}  // namespace lprcal::internal
