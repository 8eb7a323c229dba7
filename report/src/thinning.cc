#include "thinning.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <unordered_map>
#include <utility>

namespace lprcal::report_internal {

std::vector<std::size_t> min_max_per_column(const std::vector<double>& x,
                                            const std::vector<double>& y, double x_lo, double x_hi,
                                            std::size_t buckets) {
  const std::size_t n = std::min(x.size(), y.size());
  std::vector<std::size_t> kept;
  if (n <= 2 * buckets || buckets == 0) {
    kept.resize(buckets == 0 ? 0 : n);
    for (std::size_t i = 0; i < kept.size(); ++i) {
      kept[i] = i;
    }
    return kept;
  }
  constexpr std::size_t kNone = std::numeric_limits<std::size_t>::max();
  std::vector<std::size_t> lowest(buckets, kNone);
  std::vector<std::size_t> highest(buckets, kNone);
  const double width = x_hi > x_lo ? x_hi - x_lo : 1.0;
  for (std::size_t i = 0; i < n; ++i) {
    if (!std::isfinite(x[i]) || !std::isfinite(y[i])) {
      continue;
    }
    const double f = (x[i] - x_lo) / width * static_cast<double>(buckets);
    const std::size_t b =
        f <= 0.0 ? 0 : std::min(buckets - 1, static_cast<std::size_t>(std::floor(f)));
    // Ties keep the earlier point, so the choice does not depend on anything
    // but the order of the input.
    if (lowest[b] == kNone || y[i] < y[lowest[b]]) {
      lowest[b] = i;
    }
    if (highest[b] == kNone || y[i] > y[highest[b]]) {
      highest[b] = i;
    }
  }
  for (std::size_t b = 0; b < buckets; ++b) {
    if (lowest[b] != kNone) {
      kept.push_back(lowest[b]);
    }
    if (highest[b] != kNone && highest[b] != lowest[b]) {
      kept.push_back(highest[b]);
    }
  }
  std::sort(kept.begin(), kept.end());
  return kept;
}

std::vector<std::size_t> min_max_within(const std::vector<double>& x, const std::vector<double>& y,
                                        double x_lo, double x_hi, std::size_t max_points) {
  const std::size_t n = std::min(x.size(), y.size());
  if (n <= max_points) {
    return min_max_per_column(x, y, x_lo, x_hi, n);
  }
  if (max_points < 2) {
    return {};
  }
  // One pass at the finest column count (a power of two, far finer than any
  // screen), then halving: two neighbouring columns' extremes are the
  // extremes of the merged column. The finest count that keeps at most
  // max_points is taken; every level costs the columns, not the points.
  constexpr std::size_t kNone = std::numeric_limits<std::size_t>::max();
  std::size_t columns = 1;
  while (columns < 64 * max_points && columns < n) {
    columns *= 2;
  }
  std::vector<std::size_t> lowest(columns, kNone);
  std::vector<std::size_t> highest(columns, kNone);
  const double width = x_hi > x_lo ? x_hi - x_lo : 1.0;
  for (std::size_t i = 0; i < n; ++i) {
    if (!std::isfinite(x[i]) || !std::isfinite(y[i])) {
      continue;
    }
    const double f = (x[i] - x_lo) / width * static_cast<double>(columns);
    const std::size_t c =
        f <= 0.0 ? 0 : std::min(columns - 1, static_cast<std::size_t>(std::floor(f)));
    if (lowest[c] == kNone || y[i] < y[lowest[c]]) {
      lowest[c] = i;
    }
    if (highest[c] == kNone || y[i] > y[highest[c]]) {
      highest[c] = i;
    }
  }
  // Ties go to the earlier point, as in min_max_per_column.
  const auto lower = [&](std::size_t a, std::size_t b) {
    if (a == kNone || b == kNone) {
      return a == kNone ? b : a;
    }
    return y[b] < y[a] || (y[b] == y[a] && b < a) ? b : a;
  };
  const auto higher = [&](std::size_t a, std::size_t b) {
    if (a == kNone || b == kNone) {
      return a == kNone ? b : a;
    }
    return y[b] > y[a] || (y[b] == y[a] && b < a) ? b : a;
  };
  for (;;) {
    std::size_t count = 0;
    for (std::size_t c = 0; c < columns; ++c) {
      count +=
          (lowest[c] != kNone ? 1 : 0) + (highest[c] != kNone && highest[c] != lowest[c] ? 1 : 0);
    }
    if (count <= max_points || columns == 1) {
      break;
    }
    columns /= 2;
    for (std::size_t c = 0; c < columns; ++c) {
      lowest[c] = lower(lowest[2 * c], lowest[2 * c + 1]);
      highest[c] = higher(highest[2 * c], highest[2 * c + 1]);
    }
  }
  std::vector<std::size_t> kept;
  for (std::size_t c = 0; c < columns; ++c) {
    if (lowest[c] != kNone) {
      kept.push_back(lowest[c]);
    }
    if (highest[c] != kNone && highest[c] != lowest[c]) {
      kept.push_back(highest[c]);
    }
  }
  std::sort(kept.begin(), kept.end());
  return kept;
}

std::vector<std::size_t> douglas_peucker(const std::vector<double>& x, const std::vector<double>& y,
                                         const std::vector<int>& piece, double tolerance) {
  const std::size_t n = std::min({x.size(), y.size(), piece.size()});
  std::vector<char> keep(n, 0);
  // An explicit stack of spans: a drive of a million points would overflow
  // the call stack of a recursive version.
  std::vector<std::pair<std::size_t, std::size_t>> spans;
  for (std::size_t begin = 0; begin < n;) {
    std::size_t end = begin;
    while (end + 1 < n && piece[end + 1] == piece[begin]) {
      ++end;
    }
    keep[begin] = keep[end] = 1;
    spans.emplace_back(begin, end);
    while (!spans.empty()) {
      const auto [a, b] = spans.back();
      spans.pop_back();
      if (b <= a + 1) {
        continue;
      }
      const double dx = x[b] - x[a];
      const double dy = y[b] - y[a];
      const double length = std::hypot(dx, dy);
      double farthest = -1.0;
      std::size_t at = a;
      for (std::size_t i = a + 1; i < b; ++i) {
        // Distance to the chord, or to its start when the chord is a point
        // (a closed loop ends where it began).
        const double d = length > 0.0 ? std::abs(dx * (y[i] - y[a]) - dy * (x[i] - x[a])) / length
                                      : std::hypot(x[i] - x[a], y[i] - y[a]);
        if (d > farthest) {
          farthest = d;
          at = i;
        }
      }
      if (farthest > tolerance) {
        keep[at] = 1;
        spans.emplace_back(a, at);
        spans.emplace_back(at, b);
      }
    }
    begin = end + 1;
  }
  std::vector<std::size_t> kept;
  for (std::size_t i = 0; i < n; ++i) {
    if (keep[i] != 0) {
      kept.push_back(i);
    }
  }
  return kept;
}

std::vector<std::size_t> first_per_cell(const std::vector<double>& x, const std::vector<double>& y,
                                        double cell) {
  const std::size_t n = std::min(x.size(), y.size());
  std::unordered_map<std::uint64_t, std::size_t> first;
  for (std::size_t i = 0; i < n; ++i) {
    if (!std::isfinite(x[i]) || !std::isfinite(y[i])) {
      continue;
    }
    const auto cx = static_cast<std::int64_t>(std::floor(x[i] / cell));
    const auto cy = static_cast<std::int64_t>(std::floor(y[i] / cell));
    const std::uint64_t key =
        (static_cast<std::uint64_t>(cx) << 32) ^ (static_cast<std::uint64_t>(cy) & 0xFFFFFFFFULL);
    first.emplace(key, i);  // keeps the first point of the cell
  }
  std::vector<std::size_t> kept;
  kept.reserve(first.size());
  for (const auto& [key, index] : first) {
    kept.push_back(index);
  }
  std::sort(kept.begin(), kept.end());  // the map's order is not the input's
  return kept;
}

}  // namespace lprcal::report_internal
