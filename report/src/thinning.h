#pragma once
// Thinning for drawing: which of many points to draw so that the picture
// looks the same. Deterministic (the same input draws the same report) and
// bounded, whatever the drive's length. Only drawings are thinned; every
// number the report states comes from all the data.

#include <cstddef>
#include <vector>

namespace lprcal::report_internal {

// Indices, ascending, of at most `buckets` * 2 of the points: the x range
// [x_lo, x_hi] is cut into `buckets` equal columns and in each the point of
// lowest and the point of highest y are kept, so the envelope of a noisy
// scatter, every spike included, survives at any size. All points are kept
// when they are no more than 2 * buckets. Points outside the x range go to
// the first or last column.
std::vector<std::size_t> min_max_per_column(const std::vector<double>& x,
                                            const std::vector<double>& y, double x_lo, double x_hi,
                                            std::size_t buckets);

// Indices, ascending, of at most `max_points` of the points, by
// min_max_per_column with the most columns, a power of two, that stay
// within max_points: a transponder seen in a few stretches of a long drive
// fills few columns, and these get finer. At least half the budget is used
// when the points allow. All points when they are no more than max_points.
std::vector<std::size_t> min_max_within(const std::vector<double>& x, const std::vector<double>& y,
                                        double x_lo, double x_hi, std::size_t max_points);

// Indices, ascending, of the points of a polyline that Douglas-Peucker keeps
// at `tolerance`: no dropped point lies farther than that from the line
// drawn through the kept ones. The polyline is made of pieces (`piece[i]`
// numbers the piece of point i, non-decreasing), each simplified on its own
// with both its ends kept.
std::vector<std::size_t> douglas_peucker(const std::vector<double>& x, const std::vector<double>& y,
                                         const std::vector<int>& piece, double tolerance);

// Indices, ascending, of the first point to fall into each square cell of
// side `cell` that any point falls into: what a long drive covered, and when
// it first got there.
std::vector<std::size_t> first_per_cell(const std::vector<double>& x, const std::vector<double>& y,
                                        double cell);

}  // namespace lprcal::report_internal
