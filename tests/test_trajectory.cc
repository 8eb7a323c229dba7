// The trajectory reports only positions on a continuous track.

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "uncertainty.h"

namespace lprcal::internal {
namespace {

std::vector<PositionResult> straight_track(int cycles, double step) {
  std::vector<PositionResult> track;
  for (int k = 0; k < cycles; ++k) {
    PositionResult p;
    p.cycle = k + 1;
    p.x_m = step * k;
    p.y_m = 0.0;
    p.located = true;
    track.push_back(p);
  }
  return track;
}

TEST(TrajectoryTest, AShortPieceOffTheTrackIsDropped) {
  std::vector<PositionResult> track = straight_track(100, 0.5);
  // Five cycles in a mirror solution 8 m off the track.
  for (int k = 40; k < 45; ++k) {
    track[k].y_m = 8.0;
  }
  drop_short_track_pieces(&track);
  for (int k = 0; k < 100; ++k) {
    const bool ghost = k >= 40 && k < 45;
    EXPECT_EQ(track[k].located, !ghost) << "cycle " << k;
    if (ghost) {
      EXPECT_TRUE(std::isnan(track[k].x_m));
    }
  }
}

TEST(TrajectoryTest, GapsAndLongPiecesAreKept) {
  std::vector<PositionResult> track = straight_track(100, 0.5);
  // A gap of unlocated cycles: the vehicle moved on meanwhile, no jump.
  for (int k = 20; k < 30; ++k) {
    track[k].located = false;
  }
  // A long piece after a real jump (say the drive resumed elsewhere) stays.
  for (int k = 60; k < 100; ++k) {
    track[k].y_m = 50.0;
  }
  drop_short_track_pieces(&track);
  int located = 0;
  for (const PositionResult& p : track) {
    located += p.located ? 1 : 0;
  }
  EXPECT_EQ(located, 90);
}

}  // namespace
}  // namespace lprcal::internal
