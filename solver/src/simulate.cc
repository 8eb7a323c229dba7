// Drive simulator: builds one of the synthetic sites of docs/simulator.md, drives the antenna
// over it and produces the ranges an LPR unit would report, with its error sources.
//
// Everything is reproducible bit for bit from the options: the random numbers come from
// std::mt19937_64 (whose output the standard fixes) turned into doubles and normals by our own
// code, because the standard distributions are implementation-defined. Separate random streams
// feed the site layout, the visibility and the noise, so changing a noise option leaves the
// geometry of a seed unchanged.

#include "lprcal/simulate.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <map>
#include <numeric>
#include <random>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace lprcal {
namespace {

constexpr double kPi = 3.14159265358979323846;

// ---------------------------------------------------------------------------------------------
// Random numbers

std::uint64_t splitmix64(std::uint64_t value) {
  value += 0x9E3779B97F4A7C15ULL;
  value = (value ^ (value >> 30)) * 0xBF58476D1CE4E5B9ULL;
  value = (value ^ (value >> 27)) * 0x94D049BB133111EBULL;
  return value ^ (value >> 31);
}

// Streams: independent sequences for the parts of the simulation.
enum class Stream : std::uint64_t { kLayout = 1, kVisibility = 2, kNoise = 3, kBursts = 4 };

class Random {
 public:
  Random(std::uint64_t seed, SiteKind kind, Stream stream)
      : engine_(splitmix64(splitmix64(splitmix64(seed) ^ static_cast<std::uint64_t>(kind)) ^
                           static_cast<std::uint64_t>(stream))) {}

  // [0, 1) from the top 53 bits: every value is an exact double.
  double uniform() { return static_cast<double>(engine_() >> 11) * 0x1.0p-53; }
  double uniform(double low, double high) { return low + (high - low) * uniform(); }
  // Integer in [low, high].
  int uniform_int(int low, int high) {
    const auto span = static_cast<std::uint64_t>(high - low) + 1;
    return low + static_cast<int>(engine_() % span);
  }
  bool chance(double probability) { return uniform() < probability; }
  // Marsaglia's polar method: needs only log and sqrt, no trigonometry.
  double normal() {
    if (has_spare_) {
      has_spare_ = false;
      return spare_;
    }
    double u = 0.0;
    double v = 0.0;
    double s = 0.0;
    do {
      u = uniform(-1.0, 1.0);
      v = uniform(-1.0, 1.0);
      s = u * u + v * v;
    } while (s >= 1.0 || s == 0.0);
    const double factor = std::sqrt(-2.0 * std::log(s) / s);
    spare_ = v * factor;
    has_spare_ = true;
    return u * factor;
  }

 private:
  std::mt19937_64 engine_;
  double spare_ = 0.0;
  bool has_spare_ = false;
};

template <typename T>
void shuffle(std::vector<T>& items, Random& random) {
  for (int i = static_cast<int>(items.size()) - 1; i > 0; --i) {
    std::swap(items[static_cast<std::size_t>(i)],
              items[static_cast<std::size_t>(random.uniform_int(0, i))]);
  }
}

// ---------------------------------------------------------------------------------------------
// Geometry

struct Vec2 {
  double x = 0.0;
  double y = 0.0;
};
Vec2 operator+(Vec2 a, Vec2 b) {
  return {a.x + b.x, a.y + b.y};
}
Vec2 operator-(Vec2 a, Vec2 b) {
  return {a.x - b.x, a.y - b.y};
}
Vec2 operator*(double k, Vec2 a) {
  return {k * a.x, k * a.y};
}
double dot(Vec2 a, Vec2 b) {
  return a.x * b.x + a.y * b.y;
}
double cross(Vec2 a, Vec2 b) {
  return a.x * b.y - a.y * b.x;
}
double norm(Vec2 a) {
  return std::sqrt(dot(a, a));
}
Vec2 unit(Vec2 a) {
  return (1.0 / norm(a)) * a;
}
Vec2 left_normal(Vec2 a) {
  return {-a.y, a.x};
}

// Rounds to the 0.1 mm resolution of the file formats, so the truth and the ranges survive a
// round trip through CSV unchanged.
double round_to_format(double value) {
  return std::round(value * 1e4) / 1e4;
}

// The antenna path: a polyline followed at constant speed. Curves are sampled finely enough
// (chords of a few centimetres) that the polyline is the path; the truth is the polyline.
class Path {
 public:
  explicit Path(std::vector<Vec2> vertices, bool closed) : vertices_(std::move(vertices)) {
    if (closed &&
        (vertices_.front().x != vertices_.back().x || vertices_.front().y != vertices_.back().y)) {
      vertices_.push_back(vertices_.front());
    }
    closed_ = closed;
    measure();
  }

  double length() const { return cumulative_.back(); }
  bool closed() const { return closed_; }
  std::vector<Vec2>& vertices() { return vertices_; }
  const std::vector<Vec2>& vertices() const { return vertices_; }
  void measure() {
    cumulative_.assign(vertices_.size(), 0.0);
    for (std::size_t i = 1; i < vertices_.size(); ++i) {
      cumulative_[i] = cumulative_[i - 1] + norm(vertices_[i] - vertices_[i - 1]);
    }
  }

  // Position after `distance` metres: clamped to the ends of an open path, wrapped on a loop.
  Vec2 at(double distance) const {
    const double total = length();
    if (closed_) {
      distance = std::fmod(distance, total);
      if (distance < 0.0) {
        distance += total;
      }
    }
    distance = std::clamp(distance, 0.0, total);
    const auto upper = std::upper_bound(cumulative_.begin(), cumulative_.end(), distance);
    std::size_t segment = static_cast<std::size_t>(upper - cumulative_.begin());
    segment = std::clamp<std::size_t>(segment, 1, vertices_.size() - 1);
    const double start = cumulative_[segment - 1];
    const double span = cumulative_[segment] - start;
    const double fraction = span > 0.0 ? (distance - start) / span : 0.0;
    return vertices_[segment - 1] + fraction * (vertices_[segment] - vertices_[segment - 1]);
  }

 private:
  std::vector<Vec2> vertices_;
  std::vector<double> cumulative_;
  bool closed_ = false;
};

// A polyline through `nodes` whose corners are replaced by circular arcs of `radius` (0: sharp
// corners, as a crane that stops and reverses). For a closed route the last node equals the
// first and that corner is rounded too.
std::vector<Vec2> rounded_polyline(const std::vector<Vec2>& nodes, double radius, bool closed) {
  constexpr double kArcStep = 0.02;  // radians: on a 10 m radius the chords stay within 0.5 mm
  const std::size_t count = closed ? nodes.size() - 1 : nodes.size();
  std::vector<Vec2> out;
  auto corner = [&](std::size_t i, Vec2 previous, Vec2 next) {
    const Vec2 node = nodes[i];
    const Vec2 incoming = unit(node - previous);
    const Vec2 outgoing = unit(next - node);
    const double turn = std::atan2(cross(incoming, outgoing), dot(incoming, outgoing));
    if (radius <= 0.0 || std::abs(turn) < 1e-9) {
      out.push_back(node);
      return;
    }
    const double tangent = radius * std::tan(std::abs(turn) / 2.0);
    const Vec2 arc_start = node - tangent * incoming;
    const double side = turn > 0.0 ? 1.0 : -1.0;
    const Vec2 center = arc_start + (side * radius) * left_normal(incoming);
    const Vec2 from_center = arc_start - center;
    const double start_angle = std::atan2(from_center.y, from_center.x);
    const int steps = std::max(2, static_cast<int>(std::ceil(std::abs(turn) / kArcStep)));
    for (int step = 0; step <= steps; ++step) {
      const double angle = start_angle + turn * static_cast<double>(step) / steps;
      out.push_back(center + radius * Vec2{std::cos(angle), std::sin(angle)});
    }
  };
  for (std::size_t i = 0; i < count; ++i) {
    if (closed) {
      corner(i, nodes[(i + count - 1) % count], nodes[(i + 1) % count]);
    } else if (i == 0 || i + 1 == count) {
      out.push_back(nodes[i]);
    } else {
      corner(i, nodes[i - 1], nodes[i + 1]);
    }
  }
  return out;
}

// ---------------------------------------------------------------------------------------------
// Site layouts, built in a local frame and then moved to a random place and orientation.

struct PlannedTransponder {
  Vec2 position;
  double height_m = 0.0;
};

struct Layout {
  double antenna_height_m = 0.0;
  double transponder_height_m = 0.0;
  double rate_hz = 1.0;
  double speed_mps = 1.0;
  int cycles = 0;  // 0: as many as the path takes at speed_mps
  std::vector<PlannedTransponder> transponders;
  Path path{{{0.0, 0.0}, {1.0, 0.0}}, false};  // every layout replaces it
};

void add_transponder(Layout& layout, Vec2 position) {
  layout.transponders.push_back({position, layout.transponder_height_m});
}

// Mounting heights differ a little in practice; a few transponders get their own so that the
// per-transponder height of the site file is exercised.
void vary_heights(Layout& layout, const std::vector<double>& heights, Random& random) {
  std::vector<std::size_t> order(layout.transponders.size());
  std::iota(order.begin(), order.end(), std::size_t{0});
  shuffle(order, random);
  for (std::size_t i = 0; i < heights.size() && i < order.size(); ++i) {
    layout.transponders[order[i]].height_m = heights[i];
  }
}

// Crane bay 200 m x 30 m, transponders on both long walls, the antenna on the trolley sweeping
// across the bay while the bridge travels up the bay and back.
Layout hall_layout(Random& random) {
  constexpr double kBayLength = 200.0;
  constexpr double kBayWidth = 30.0;
  constexpr double kSpacing = 20.0;
  Layout layout;
  layout.antenna_height_m = 17.5;
  layout.transponder_height_m = 11.0;
  layout.rate_hz = 10.0;
  layout.speed_mps = 1.4;  // trolley and bridge about 1 m/s each
  for (double wall : {0.0, kBayWidth}) {
    for (int j = 0; j <= static_cast<int>(kBayLength / kSpacing); ++j) {
      add_transponder(layout,
                      {kSpacing * j + random.uniform(-0.4, 0.4), wall + random.uniform(-0.3, 0.3)});
    }
  }
  vary_heights(layout, {10.6, 11.4, 10.8}, random);

  constexpr double kTrolleyLow = 3.0;
  constexpr double kTrolleyHigh = 27.0;
  constexpr double kBridgeStart = 3.0;
  constexpr double kBridgeEnd = 197.0;
  constexpr int kSweeps = 8;  // per direction
  const double advance = (kBridgeEnd - kBridgeStart) / kSweeps;
  std::vector<Vec2> nodes;
  for (int j = 0; j <= kSweeps; ++j) {
    nodes.push_back({kBridgeStart + advance * j, j % 2 == 0 ? kTrolleyLow : kTrolleyHigh});
  }
  // Back down the bay half a sweep out of phase, so the return crosses the outward zigzag.
  bool trolley_low = kSweeps % 2 == 0;  // where the outward leg ended
  for (int j = 0;; ++j) {
    const double x = kBridgeEnd - advance / 2.0 - advance * j;
    trolley_low = !trolley_low;
    const double y = trolley_low ? kTrolleyLow : kTrolleyHigh;
    if (x < kBridgeStart) {
      const double fraction = (nodes.back().x - kBridgeStart) / advance;
      nodes.push_back({kBridgeStart, nodes.back().y + fraction * (y - nodes.back().y)});
      break;
    }
    nodes.push_back({x, y});
  }
  layout.path = Path(nodes, false);
  return layout;
}

// Site road: a 300 m x 200 m rectangle and a cross road through the middle, parallel to the
// short side; transponders beside the roads; a route driving every road several times in both
// directions.
Layout loop_layout(Random& random) {
  constexpr double kLength = 300.0;
  constexpr double kWidth = 200.0;
  constexpr double kHalfRoad = 3.0;  // road edge from its centre line
  Layout layout;
  layout.antenna_height_m = 3.0;
  layout.transponder_height_m = 5.0;
  layout.rate_hz = 5.0;
  layout.cycles = 5500;  // the speed follows from the route length, about 5.4 m/s

  auto off_edge = [&] { return kHalfRoad + random.uniform(5.0, 15.0); };
  // Corners: outside both roads.
  for (Vec2 corner : {Vec2{0, 0}, Vec2{kLength, 0}, Vec2{kLength, kWidth}, Vec2{0, kWidth}}) {
    const double sx = corner.x == 0.0 ? -1.0 : 1.0;
    const double sy = corner.y == 0.0 ? -1.0 : 1.0;
    add_transponder(layout, {corner.x + sx * off_edge(), corner.y + sy * off_edge()});
  }
  // Along a road from `from` to `to`, at the given distances, sides alternating; side +1 is
  // left of the direction of travel. A station at a T-junction goes to the side away from it.
  auto along = [&](Vec2 from, Vec2 to, const std::vector<double>& stations, double first_side,
                   double junction_at) {
    const Vec2 direction = unit(to - from);
    double side = first_side;
    for (double station : stations) {
      double s = station + random.uniform(-4.0, 4.0);
      double this_side = side;
      if (station == junction_at) {
        s = station + random.uniform(-2.0, 2.0);
        this_side = -1.0;  // roads are listed so that the right side is outside the rectangle
      }
      add_transponder(layout,
                      from + s * direction + (this_side * off_edge()) * left_normal(direction));
      side = -side;
    }
  };
  const double first = random.chance(0.5) ? 1.0 : -1.0;
  constexpr double kNone = -1.0;
  // Counter-clockwise, so the right side (-1) of each road faces outwards.
  along({0, 0}, {kLength, 0}, {40, 95, 150, 205, 260}, first, 150);
  along({kLength, kWidth}, {0, kWidth}, {40, 95, 150, 205, 260}, -first, 150);
  along({kLength, 0}, {kLength, kWidth}, {35, 68, 100, 132, 165}, first, kNone);
  along({0, kWidth}, {0, 0}, {35, 68, 100, 132, 165}, -first, kNone);
  along({kLength / 2, 0}, {kLength / 2, kWidth}, {20, 55, 90, 110, 145, 180}, first, kNone);
  vary_heights(layout, {4.6, 5.5, 6.0}, random);

  const Vec2 sw{0, 0};
  const Vec2 s{kLength / 2, 0};
  const Vec2 se{kLength, 0};
  const Vec2 ne{kLength, kWidth};
  const Vec2 n{kLength / 2, kWidth};
  const Vec2 nw{0, kWidth};
  const std::vector<Vec2> route = {
      s,  se, ne, n,  nw, sw, s,    // lap counter-clockwise
      n,                            // cross road north
      ne, se, s,                    // east half clockwise
      sw, nw, n,                    // west half clockwise
      s,                            // cross road south
      sw, nw, n,  ne, se, s,        // lap clockwise
      n,                            // cross road north
      nw, sw, s,                    // west half counter-clockwise
      se, ne, n,                    // east half counter-clockwise
      s,                            // cross road south
      se, ne, n,  nw, sw, s,  se};  // lap counter-clockwise and on to the east corner
  layout.path = Path(rounded_polyline(route, 10.0, false), false);
  layout.speed_mps = layout.path.length() * layout.rate_hz / (layout.cycles - 1);
  return layout;
}

// The paper's validation size: 20 transponders, 540 cycles, a small site with a curvy closed
// drive (a rounded rectangle with a lateral wiggle), driven about one and a third times.
Layout seed_layout(Random& random) {
  Layout layout;
  layout.antenna_height_m = 2.5;
  layout.transponder_height_m = 4.0;
  layout.rate_hz = 2.0;
  layout.speed_mps = 1.5;
  layout.cycles = 540;

  // Outer ring about 12 m outside the drive, inner group inside it.
  const std::vector<Vec2> ring = {{-2, -2}, {122, -2}, {122, 82}, {-2, 82}, {-2, -2}};
  const Path ring_path(ring, true);
  constexpr int kOuter = 14;
  const double spacing = ring_path.length() / kOuter;
  const double phase = random.uniform(0.0, spacing);
  for (int j = 0; j < kOuter; ++j) {
    const Vec2 p = ring_path.at(phase + spacing * j + random.uniform(-3.0, 3.0));
    add_transponder(layout, {p.x + random.uniform(-3.0, 3.0), p.y + random.uniform(-3.0, 3.0)});
  }
  for (double x : {35.0, 60.0, 85.0}) {
    for (double y : {30.0, 50.0}) {
      add_transponder(layout, {x + random.uniform(-4.0, 4.0), y + random.uniform(-4.0, 4.0)});
    }
  }
  vary_heights(layout, {3.6, 4.5}, random);

  const std::vector<Vec2> corners = {{10, 10}, {110, 10}, {110, 70}, {10, 70}, {10, 10}};
  const Path base(rounded_polyline(corners, 12.0, true), true);
  // Resample evenly and push each point sideways by a sine with a whole number of waves.
  constexpr double kStep = 0.25;
  constexpr double kAmplitude = 2.5;
  const double waves = std::round(base.length() / 30.0);
  const int samples = static_cast<int>(std::ceil(base.length() / kStep));
  std::vector<Vec2> wiggly;
  for (int j = 0; j < samples; ++j) {
    const double s = base.length() * j / samples;
    const Vec2 tangent = unit(base.at(s + kStep) - base.at(s - kStep));
    const double offset = kAmplitude * std::sin(2.0 * kPi * waves * j / samples);
    wiggly.push_back(base.at(s) + offset * left_normal(tangent));
  }
  layout.path = Path(wiggly, true);
  return layout;
}

// Crane rail: a straight 300 m track, transponders on both sides, out and back on the line.
Layout straight_layout(Random& random) {
  constexpr double kTrack = 300.0;
  Layout layout;
  layout.antenna_height_m = 15.0;
  layout.transponder_height_m = 12.0;
  layout.rate_hz = 5.0;
  layout.speed_mps = 1.0;
  for (int j = 0; j < 8; ++j) {
    add_transponder(layout, {40.0 * j + random.uniform(-3.0, 3.0), random.uniform(5.0, 20.0)});
    add_transponder(layout,
                    {20.0 + 40.0 * j + random.uniform(-3.0, 3.0), -random.uniform(5.0, 20.0)});
  }
  vary_heights(layout, {11.6, 12.5}, random);
  layout.path = Path({{0, 0}, {kTrack, 0}, {0, 0}}, false);
  return layout;
}

// A grid of roads between container stacks: east-west roads spread evenly over the width,
// north-south ones over the length, transponders beside the roads every 14.5 m; the drive covers
// every road in both serpentines, three times over. Transponders far apart never share a cycle.
struct RoadGrid {
  double length_m = 0.0;
  double width_m = 0.0;
  int east_west_roads = 0;
  int north_south_roads = 0;
  int cycles = 0;
};

Layout road_grid_layout(const RoadGrid& grid, Random& random) {
  const double row_gap = grid.width_m / (grid.east_west_roads - 1);
  const double column_gap = grid.length_m / (grid.north_south_roads - 1);
  constexpr double kSpacing = 14.5;
  constexpr double kClearOfJunction = 8.0;  // no transponder in a crossing
  Layout layout;
  layout.antenna_height_m = 3.0;
  layout.transponder_height_m = 6.0;
  layout.rate_hz = 5.0;
  layout.cycles = grid.cycles;
  auto beside = [&](Vec2 from, Vec2 to, double junction_gap) {
    const Vec2 direction = unit(to - from);
    const double length = norm(to - from);
    double side = random.chance(0.5) ? 1.0 : -1.0;
    for (double s = kSpacing / 2.0; s < length; s += kSpacing) {
      const double station = s + random.uniform(-3.0, 3.0);
      const double to_junction = std::fmod(station, junction_gap);
      if (to_junction < kClearOfJunction || junction_gap - to_junction < kClearOfJunction) {
        continue;
      }
      add_transponder(layout, from + station * direction +
                                  (side * random.uniform(5.0, 9.0)) * left_normal(direction));
      side = -side;
    }
  };
  for (int row = 0; row < grid.east_west_roads; ++row) {
    beside({0.0, row * row_gap}, {grid.length_m, row * row_gap}, column_gap);
  }
  for (int column = 0; column < grid.north_south_roads; ++column) {
    beside({column * column_gap, 0.0}, {column * column_gap, grid.width_m}, row_gap);
  }
  vary_heights(layout, {5.5, 6.5, 7.0}, random);

  // East-west serpentine, then north-south serpentine back, three times.
  std::vector<Vec2> lap;
  for (int row = 0; row < grid.east_west_roads; ++row) {
    const bool east = row % 2 == 0;
    lap.push_back({east ? 0.0 : grid.length_m, row * row_gap});
    lap.push_back({east ? grid.length_m : 0.0, row * row_gap});
  }
  const bool ended_east = (grid.east_west_roads - 1) % 2 == 0;
  for (int j = 0; j < grid.north_south_roads; ++j) {
    const int column = ended_east ? grid.north_south_roads - 1 - j : j;
    const bool south = j % 2 == 0;
    lap.push_back({column * column_gap, south ? grid.width_m : 0.0});
    lap.push_back({column * column_gap, south ? 0.0 : grid.width_m});
  }
  std::vector<Vec2> route;
  for (int pass = 0; pass < 3; ++pass) {
    for (const Vec2& v : lap) {
      if (route.empty() || norm(v - route.back()) > 1e-9) {
        route.push_back(v);
      }
    }
  }
  layout.path = Path(rounded_polyline(route, 10.0, false), false);
  layout.speed_mps = layout.path.length() * layout.rate_hz / (layout.cycles - 1);
  return layout;
}

// Container port: a 1000 m x 360 m grid, seven roads east-west 60 m apart and eleven
// north-south 100 m apart (about 600 transponders), 200 000 cycles. The speed issue's large site.
Layout port_layout(Random& random) {
  return road_grid_layout({1000.0, 360.0, 7, 11, 200000}, random);
}

// Container terminal: the largest case, 2000 m x 800 m, eleven roads east-west 80 m
// apart and seventeen north-south 125 m apart (about 2000 transponders), 10^6 cycles.
Layout terminal_layout(Random& random) {
  return road_grid_layout({2000.0, 800.0, 11, 17, 1000000}, random);
}

// Rotates by a random angle and translates to a random place in 0..1000 m, then rounds to the
// format resolution. The rotation comes from a random point of the unit disk, not from an angle,
// so no trigonometry is involved.
void place_randomly(Layout& layout, Random& random) {
  double c = 0.0;
  double s = 0.0;
  double r2 = 0.0;
  do {
    c = random.uniform(-1.0, 1.0);
    s = random.uniform(-1.0, 1.0);
    r2 = c * c + s * s;
  } while (r2 > 1.0 || r2 < 0.01);
  const double r = std::sqrt(r2);
  c /= r;
  s /= r;
  auto rotate = [&](Vec2 p) { return Vec2{c * p.x - s * p.y, s * p.x + c * p.y}; };
  Vec2 low{std::numeric_limits<double>::max(), std::numeric_limits<double>::max()};
  Vec2 high{-low.x, -low.y};
  auto extend = [&](Vec2 p) {
    low = {std::min(low.x, p.x), std::min(low.y, p.y)};
    high = {std::max(high.x, p.x), std::max(high.y, p.y)};
  };
  for (auto& t : layout.transponders) {
    t.position = rotate(t.position);
    extend(t.position);
  }
  for (auto& v : layout.path.vertices()) {
    v = rotate(v);
    extend(v);
  }
  constexpr double kArea = 1000.0;
  const Vec2 shift{random.uniform(0.0, std::max(0.0, kArea - (high.x - low.x))) - low.x,
                   random.uniform(0.0, std::max(0.0, kArea - (high.y - low.y))) - low.y};
  for (auto& t : layout.transponders) {
    t.position = t.position + shift;
    t.position = {round_to_format(t.position.x), round_to_format(t.position.y)};
  }
  for (auto& v : layout.path.vertices()) {
    v = v + shift;
  }
  layout.path.measure();
}

// Known coordinates: A fully known; B by x and C by y, or (the paper's example) B and C by y.
// They must be far apart and not on a line. A known coordinate of B or C fixes the rotation
// about A with the lever of the other coordinate's offset from A (x known: dy, y known: dx). A
// known x at the same x as A (or y at the same y) would leave the mirror image about the line
// through A open, so with x and y those offsets must be large too. Among the good triples one
// is picked at random.
struct KnownChoice {
  std::size_t full = 0;
  std::size_t second = 0;  // x known (y in the paper's example)
  std::size_t third = 0;   // y known
};

KnownChoice choose_known(const std::vector<PlannedTransponder>& transponders, bool paper,
                         Random& random) {
  const std::size_t count = transponders.size();
  double diameter = 0.0;
  for (std::size_t i = 0; i < count; ++i) {
    for (std::size_t j = i + 1; j < count; ++j) {
      diameter = std::max(diameter, norm(transponders[i].position - transponders[j].position));
    }
  }
  struct Scored {
    KnownChoice choice;
    double score;
  };
  std::vector<Scored> scored;
  // Every triple of a large site would be hundreds of millions; every stride-th transponder
  // still spans it (stride 1 up to 60 transponders, so the small sites are unchanged).
  const std::size_t stride = std::max<std::size_t>(1, count / 60);
  for (bool strict : {true, false}) {
    for (std::size_t a = 0; a < count; a += stride) {
      for (std::size_t b = 0; b < count; b += stride) {
        // In the paper's example B and C play the same part: take each pair once.
        for (std::size_t c = paper ? b + stride : 0; c < count; c += stride) {
          if (a == b || a == c || b == c) {
            continue;
          }
          const Vec2 pa = transponders[a].position;
          const Vec2 ab = transponders[b].position - pa;
          const Vec2 ac = transponders[c].position - pa;
          const double bc = norm(ac - ab);
          const double shortest = std::min({norm(ab), norm(ac), bc});
          const double longest = std::max({norm(ab), norm(ac), bc});
          if (strict && shortest < 0.4 * diameter) {
            continue;
          }
          const double flatness = std::abs(cross(ab, ac)) / (longest * longest);
          if (strict && flatness < 0.05) {
            continue;
          }
          const double lever =
              paper ? std::sqrt(ab.x * ab.x + ac.x * ac.x)
                    : std::min({std::abs(ab.x), std::abs(ab.y), std::abs(ac.x), std::abs(ac.y)});
          scored.push_back({{a, b, c}, flatness * lever / diameter});
        }
      }
    }
    if (!scored.empty()) {
      break;
    }
  }
  double best = 0.0;
  for (const auto& s : scored) {
    best = std::max(best, s.score);
  }
  std::vector<KnownChoice> good;
  for (const auto& s : scored) {
    if (s.score >= 0.8 * best) {
      good.push_back(s.choice);
    }
  }
  return good[static_cast<std::size_t>(random.uniform_int(0, static_cast<int>(good.size()) - 1))];
}

void validate(const SimulationOptions& o) {
  auto fail = [](const std::string& what) {
    throw std::invalid_argument("simulation options: " + what);
  };
  auto probability = [&](double p, const char* name) {
    if (!(p >= 0.0 && p <= 1.0)) {
      fail(std::string(name) + ": must be in [0, 1]");
    }
  };
  if (o.kind != SiteKind::kHall && o.kind != SiteKind::kLoop && o.kind != SiteKind::kSeed &&
      o.kind != SiteKind::kStraight && o.kind != SiteKind::kPort && o.kind != SiteKind::kTerminal) {
    fail("kind: unknown site kind");
  }
  // The site file requires a positive sigma; 1e-4 m is as good as noise-free at the 0.1 mm
  // resolution of the drive.
  if (!(o.range_sigma_m > 0.0 && o.range_sigma_m < 10.0)) {
    fail("range_sigma_m: must be in (0, 10) m");
  }
  if (!(o.max_range_m > 0.0 && std::isfinite(o.max_range_m))) {
    fail("max_range_m: must be positive");
  }
  if (o.min_visible < 1 || o.max_visible < o.min_visible || o.max_visible > 1000) {
    fail("min_visible, max_visible: need 1 <= min_visible <= max_visible");
  }
  if (o.cycles < 0 || o.cycles == 1) {
    fail("cycles: must be 0 (the site kind's own) or at least 2");
  }
  probability(o.dropout_probability, "dropout_probability");
  probability(o.multipath_fraction, "multipath_fraction");
  probability(o.gross_outlier_probability, "gross_outlier_probability");
  probability(o.unit_error_probability, "unit_error_probability");
  if (o.gross_outlier_probability + o.unit_error_probability > 1.0) {
    fail("gross_outlier_probability + unit_error_probability: must not exceed 1");
  }
  if (!(std::abs(o.range_offset_m) <= 10.0)) {
    fail("range_offset_m: must be within +-10 m");
  }
  if (!(o.range_scale >= 0.9 && o.range_scale <= 1.1)) {
    fail("range_scale: must be in [0.9, 1.1]");
  }
  if (!(o.poll_share >= 0.0 && o.poll_share < 1.0)) {
    fail("poll_share: must be in [0, 1)");
  }
  if (!(o.multipath_min_m >= 0.0 && o.multipath_max_m >= o.multipath_min_m &&
        std::isfinite(o.multipath_max_m))) {
    fail("multipath_min_m, multipath_max_m: need 0 <= min <= max");
  }
}

// One range before its errors are applied.
struct Sighting {
  std::int64_t cycle = 0;
  std::size_t transponder = 0;  // index into the layout
  double true_range_m = 0.0;
  double time_s = 0.0;
  double multipath_m = 0.0;
};

// Multipath: runs of 10..60 consecutive sightings of one transponder carry a positive, slowly
// drifting bias, until the runs hold the requested fraction of all ranges.
void place_multipath_bursts(std::vector<Sighting>& sightings, std::size_t transponder_count,
                            const SimulationOptions& options, Random& random) {
  constexpr int kMinRun = 10;
  constexpr int kMaxRun = 60;
  constexpr std::int64_t kMaxGapCycles = 30;  // a reflection does not survive a long gap
  const int total = static_cast<int>(sightings.size());
  const int target = static_cast<int>(std::lround(options.multipath_fraction * total));
  if (target < kMinRun) {
    return;
  }
  // For each sighting, the index of the same transponder's next sighting.
  std::vector<int> next(sightings.size(), -1);
  std::vector<int> last(transponder_count, -1);
  for (int i = total - 1; i >= 0; --i) {
    const std::size_t t = sightings[static_cast<std::size_t>(i)].transponder;
    next[static_cast<std::size_t>(i)] = last[t];
    last[t] = i;
  }
  std::vector<char> taken(sightings.size(), 0);
  int placed = 0;
  const int max_attempts = 100 * (target / kMinRun + 1);
  for (int attempt = 0; attempt < max_attempts && target - placed >= kMinRun; ++attempt) {
    const int length = std::min(random.uniform_int(kMinRun, kMaxRun), target - placed);
    std::vector<int> run;
    for (int i = random.uniform_int(0, total - 1); i >= 0 && static_cast<int>(run.size()) < length;
         i = next[static_cast<std::size_t>(i)]) {
      const auto& s = sightings[static_cast<std::size_t>(i)];
      if (taken[static_cast<std::size_t>(i)] ||
          (!run.empty() &&
           s.cycle - sightings[static_cast<std::size_t>(run.back())].cycle > kMaxGapCycles)) {
        break;
      }
      run.push_back(i);
    }
    if (static_cast<int>(run.size()) < kMinRun) {
      continue;
    }
    const double start = random.uniform(options.multipath_min_m, options.multipath_max_m);
    const double end = std::clamp(start + random.uniform(-0.3, 0.3), options.multipath_min_m,
                                  options.multipath_max_m);
    const double steps = static_cast<double>(run.size() - 1);
    for (std::size_t j = 0; j < run.size(); ++j) {
      const auto index = static_cast<std::size_t>(run[j]);
      taken[index] = 1;
      sightings[index].multipath_m = start + (end - start) * static_cast<double>(j) / steps;
    }
    placed += static_cast<int>(run.size());
  }
}

}  // namespace

namespace {

// A fully asynchronous log: the transponders of a cycle are polled one after
// another across the cycle, each range taken where the antenna is at its own
// instant, and the log has no cycle numbers. The range errors drawn for the
// cycle (noise, multipath, outliers) are kept; only the geometry moves.
void make_asynchronous(const Layout& layout, const std::vector<int>& ids, Simulation* sim) {
  std::map<int, std::size_t> index_of;
  for (std::size_t i = 0; i < ids.size(); ++i) {
    index_of[ids[i]] = i;
  }
  auto true_range = [&](std::size_t t, double time_s) {
    const Vec2 at = layout.path.at(layout.speed_mps * (time_s - 1.0 / layout.rate_hz));
    const Vec2 d = layout.transponders[t].position - at;
    const double dh = layout.antenna_height_m - layout.transponders[t].height_m;
    return std::sqrt(d.x * d.x + d.y * d.y + dh * dh);
  };
  std::vector<RangeMeasurement>& ranges = sim->drive.ranges;
  const double period = 1.0 / layout.rate_hz;
  for (std::size_t begin = 0; begin < ranges.size();) {
    std::size_t end = begin;
    while (end < ranges.size() && ranges[end].cycle == ranges[begin].cycle) {
      ++end;
    }
    const double slot = period / static_cast<double>(end - begin);
    for (std::size_t i = begin; i < end; ++i) {
      RangeMeasurement& m = ranges[i];
      const std::size_t t = index_of.at(m.transponder);
      const double cycle_time = m.time_s;
      m.time_s = std::round((cycle_time + slot * static_cast<double>(i - begin)) * 1e4) / 1e4;
      if (m.error_code == 0) {
        m.range_m = std::max(
            0.1, round_to_format(m.range_m + true_range(t, m.time_s) - true_range(t, cycle_time)));
      }
    }
    begin = end;
  }
  std::stable_sort(
      ranges.begin(), ranges.end(),
      [](const RangeMeasurement& a, const RangeMeasurement& b) { return a.time_s < b.time_s; });
  for (std::size_t i = 0; i < ranges.size(); ++i) {
    ranges[i].cycle = static_cast<std::int64_t>(i);
  }
  sim->drive.has_cycle = false;
}

}  // namespace

bool apply_effects(const std::string& name, SimulationOptions* options) {
  const SimulationOptions defaults;
  if (name == "default" || name == "clean" || name == "real") {
    options->multipath_fraction = defaults.multipath_fraction;
    options->gross_outlier_probability = defaults.gross_outlier_probability;
    options->unit_error_probability = defaults.unit_error_probability;
    options->dropout_probability = defaults.dropout_probability;
    options->range_offset_m = defaults.range_offset_m;
    options->range_scale = defaults.range_scale;
    options->poll_share = defaults.poll_share;
  } else {
    return false;
  }
  if (name == "clean") {
    options->multipath_fraction = 0.0;
    options->gross_outlier_probability = 0.0;
    options->unit_error_probability = 0.0;
  } else if (name == "real") {
    options->range_offset_m = 0.2;
    options->range_scale = 1.002;
    options->poll_share = 0.8;
    options->multipath_fraction = 0.10;
    options->gross_outlier_probability = 0.005;
  }
  return true;
}

Simulation simulate(const SimulationOptions& options) {
  validate(options);
  Random layout_random(options.seed, options.kind, Stream::kLayout);
  Layout layout;
  switch (options.kind) {
    case SiteKind::kHall:
      layout = hall_layout(layout_random);
      break;
    case SiteKind::kLoop:
      layout = loop_layout(layout_random);
      break;
    case SiteKind::kSeed:
      layout = seed_layout(layout_random);
      break;
    case SiteKind::kStraight:
      layout = straight_layout(layout_random);
      break;
    case SiteKind::kPort:
      layout = port_layout(layout_random);
      break;
    case SiteKind::kTerminal:
      layout = terminal_layout(layout_random);
      break;
  }
  if (options.cycles > 0) {
    layout.cycles = options.cycles;
    layout.speed_mps = layout.path.length() * layout.rate_hz / (layout.cycles - 1);
  }
  place_randomly(layout, layout_random);
  const std::size_t count = layout.transponders.size();
  // Ids 1..count in random order, so that nothing can lean on ids following the geometry.
  std::vector<int> ids(count);
  std::iota(ids.begin(), ids.end(), 1);
  shuffle(ids, layout_random);
  const KnownChoice known =
      choose_known(layout.transponders, options.paper_known_coordinates, layout_random);

  Simulation sim;
  Site& site = sim.site;
  site.name = std::string("simulated ") + to_string(options.kind) + ", seed " +
              std::to_string(options.seed);
  site.antenna_height_m = layout.antenna_height_m;
  site.transponder_height_m = layout.transponder_height_m;
  site.tolerance_m = 0.15;
  site.range_sigma_m = options.range_sigma_m;
  // The site asks the solver for the corrections this unit needs.
  if (options.range_offset_m != 0.0) {
    site.range_offset = RangeOffsetModel::kGlobal;
  }
  site.range_scale = options.range_scale != 1.0;
  // With a range scale to estimate, four known values fix the frame and the
  // scale and leave nothing to check them with: a wrong one would scale the
  // whole survey unseen (docs/solver.md, "Range offset and scale"). C is then
  // given fully, as a site engineer would survey one point more.
  const bool third_fully = site.range_scale && !options.paper_known_coordinates;
  for (std::size_t i = 0; i < count; ++i) {
    const PlannedTransponder& t = layout.transponders[i];
    TransponderSpec spec;
    spec.id = ids[i];
    const bool second_by_x = !options.paper_known_coordinates;
    if (i == known.full || (i == known.second && second_by_x) ||
        (i == known.third && third_fully)) {
      spec.x_m = t.position.x;
    }
    if (i == known.full || (i == known.second && !second_by_x) || i == known.third) {
      spec.y_m = t.position.y;
    }
    if (t.height_m != layout.transponder_height_m) {
      spec.height_m = t.height_m;
    }
    if (spec.x_m || spec.y_m || spec.height_m) {
      site.transponders.push_back(spec);
    }
    sim.truth.push_back({ids[i], kNotGiven, t.position.x, t.position.y});
  }
  std::sort(site.transponders.begin(), site.transponders.end(),
            [](const TransponderSpec& a, const TransponderSpec& b) { return a.id < b.id; });
  std::sort(sim.truth.begin(), sim.truth.end(),
            [](const TruePosition& a, const TruePosition& b) { return a.key < b.key; });

  // Antenna positions and which transponders answer in each cycle.
  Random visibility(options.seed, options.kind, Stream::kVisibility);
  const int cycles =
      layout.cycles > 0
          ? layout.cycles
          : static_cast<int>(layout.path.length() * layout.rate_hz / layout.speed_mps) + 1;
  std::vector<Sighting> sightings;
  sightings.reserve(static_cast<std::size_t>(cycles * options.max_visible));
  std::vector<std::size_t> candidates;
  std::vector<double> distance(count);
  std::vector<double> weight;
  std::vector<Sighting> answered;
  for (int cycle = 1; cycle <= cycles; ++cycle) {
    const double time_s =
        std::round((cycle / layout.rate_hz + visibility.uniform(-0.001, 0.001)) * 1e4) / 1e4;
    const Vec2 at = layout.path.at(layout.speed_mps * (time_s - 1.0 / layout.rate_hz));
    const Vec2 antenna{round_to_format(at.x), round_to_format(at.y)};
    sim.truth_trajectory.push_back({cycle, time_s, antenna.x, antenna.y});

    candidates.clear();
    for (std::size_t i = 0; i < count; ++i) {
      const Vec2 d = layout.transponders[i].position - antenna;
      const double dh = layout.antenna_height_m - layout.transponders[i].height_m;
      distance[i] = std::sqrt(d.x * d.x + d.y * d.y + dh * dh);
      if (distance[i] <= options.max_range_m) {
        candidates.push_back(i);
      }
    }
    const int wanted = std::min(visibility.uniform_int(options.min_visible, options.max_visible),
                                static_cast<int>(candidates.size()));
    // Near transponders answer more reliably: draw without replacement, weight 1 / range.
    weight.resize(candidates.size());
    for (std::size_t j = 0; j < candidates.size(); ++j) {
      weight[j] = 1.0 / std::max(distance[candidates[j]], 1.0);
    }
    answered.clear();
    for (int pick = 0; pick < wanted; ++pick) {
      double total = 0.0;
      for (double w : weight) {
        total += w;
      }
      double u = visibility.uniform(0.0, total);
      std::size_t chosen = weight.size();
      for (std::size_t j = 0; j < weight.size(); ++j) {
        if (weight[j] == 0.0) {
          continue;
        }
        chosen = j;  // the last one left if rounding carries u past the end
        if (u < weight[j]) {
          break;
        }
        u -= weight[j];
      }
      weight[chosen] = 0.0;
      const bool dropped = visibility.chance(options.dropout_probability);
      if (!dropped) {
        const std::size_t t = candidates[chosen];
        answered.push_back({cycle, t, distance[t], time_s, 0.0});
      }
    }
    std::sort(answered.begin(), answered.end(), [&ids](const Sighting& a, const Sighting& b) {
      return ids[a.transponder] < ids[b.transponder];
    });
    if (options.poll_share > 0.0) {
      // One after another in id order, each measured where the antenna is at its own instant.
      const double slot = options.poll_share / (layout.rate_hz * options.max_visible);
      for (std::size_t j = 0; j < answered.size(); ++j) {
        Sighting& sighting = answered[j];
        sighting.time_s = std::round((time_s + slot * static_cast<double>(j)) * 1e4) / 1e4;
        const Vec2 path_point =
            layout.path.at(layout.speed_mps * (sighting.time_s - 1.0 / layout.rate_hz));
        const Vec2 there{round_to_format(path_point.x), round_to_format(path_point.y)};
        const Vec2 d = layout.transponders[sighting.transponder].position - there;
        const double dh =
            layout.antenna_height_m - layout.transponders[sighting.transponder].height_m;
        sighting.true_range_m = std::sqrt(d.x * d.x + d.y * d.y + dh * dh);
      }
    }
    sightings.insert(sightings.end(), answered.begin(), answered.end());
  }

  const std::uint64_t noise_seed = options.noise_seed != 0 ? options.noise_seed : options.seed;
  Random bursts(noise_seed, options.kind, Stream::kBursts);
  place_multipath_bursts(sightings, count, options, bursts);

  // What the unit reports for each sighting.
  Random noise(noise_seed, options.kind, Stream::kNoise);
  constexpr std::array<int, 4> kErrorCodes = {1, 2, 4, 5};  // no peak, too low, speed, botched
  Drive& drive = sim.drive;
  drive.source = "";
  drive.has_time = true;
  drive.has_level = true;
  drive.has_error_code = true;
  drive.ranges.reserve(sightings.size());
  for (const Sighting& s : sightings) {
    RangeMeasurement m;
    m.transponder = ids[s.transponder];
    m.cycle = s.cycle;
    m.time_s = s.time_s;
    m.source_line = 0;
    // Free-space loss from -40 dB at 10 m; a reflected path arrives weaker.
    double level = -40.0 - 20.0 * std::log10(s.true_range_m / 10.0) + 2.0 * noise.normal();
    const double category = noise.uniform();
    if (category < options.unit_error_probability) {
      m.error_code = kErrorCodes[static_cast<std::size_t>(noise.uniform_int(0, 3))];
      m.range_m = noise.uniform(0.1, 200.0);
      level -= noise.uniform(10.0, 30.0);
    } else if (category < options.unit_error_probability + options.gross_outlier_probability) {
      m.range_m = noise.uniform(0.5, 150.0);
      level -= noise.uniform(0.0, 6.0);
    } else {
      m.range_m = options.range_scale * s.true_range_m + options.range_offset_m + s.multipath_m +
                  options.range_sigma_m * noise.normal();
      if (s.multipath_m > 0.0) {
        level -= noise.uniform(3.0, 9.0);
      }
    }
    m.range_m = std::max(0.1, round_to_format(m.range_m));
    m.level_db = std::round(level * 10.0) / 10.0;
    drive.ranges.push_back(m);
  }
  if (options.asynchronous) {
    make_asynchronous(layout, ids, &sim);
  }
  return sim;
}

}  // namespace lprcal
