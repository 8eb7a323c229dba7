#pragma once
// Small in-memory survey problems with known truth, built the same on every
// platform, for the linear-algebra and objective tests.

#include <cmath>
#include <cstdint>
#include <random>
#include <vector>

#include "lprcal/drive.h"
#include "lprcal/site.h"
#include "problem.h"

namespace lprcal::internal::test_problems {

inline constexpr double kPi = 3.14159265358979323846;

// The standard distributions are implementation-defined; these are not, so every platform
// builds the same problems.
class Rng {
 public:
  explicit Rng(std::uint64_t seed) : engine_(seed) {}
  double uniform() { return static_cast<double>(engine_() >> 11) * 0x1.0p-53; }
  double uniform(double low, double high) { return low + (high - low) * uniform(); }
  double normal() {
    const double u1 = 1.0 - uniform();  // (0, 1]: the logarithm stays finite
    const double u2 = uniform();
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * kPi * u2);
  }
  int index(int count) { return static_cast<int>(engine_() % static_cast<std::uint64_t>(count)); }

 private:
  std::mt19937_64 engine_;
};

struct ProblemSpec {
  int transponders = 6;
  int cycles = 40;
  int visible = 4;  // transponders ranged per cycle
  double noise_m = 0.0;
  std::uint64_t seed = 1;
  // Every n-th cycle ranges its first transponder twice (n = 0: never), as a unit that repeats
  // a reply does: two observations of one pair in one cycle.
  int duplicate_every = 0;
};

struct TestProblem {
  Problem problem;
  State truth;
};

// Transponders scattered over a 60 m x 40 m yard, positions scattered inside it, each cycle
// ranging `visible` distinct transponders. Transponder 1 is known fully, 2 by x, 3 by y: the
// smallest site build_problem accepts.
inline TestProblem make_problem(const ProblemSpec& spec) {
  Rng rng(spec.seed);
  Site site;
  site.antenna_height_m = 2.0;
  site.transponder_height_m = 4.0;
  std::map<int, Vec2> transponder_truth;
  for (int t = 0; t < spec.transponders; ++t) {
    const int id = t + 1;
    transponder_truth[id] = Vec2(rng.uniform(0.0, 60.0), rng.uniform(0.0, 40.0));
    TransponderSpec entry;
    entry.id = id;
    entry.height_m = rng.uniform(3.5, 4.5);
    if (t == 0 || t == 1) {
      entry.x_m = transponder_truth[id].x();
    }
    if (t == 0 || t == 2) {
      entry.y_m = transponder_truth[id].y();
    }
    site.transponders.push_back(entry);
  }
  Drive drive;
  std::map<std::int64_t, Vec2> position_truth;
  std::vector<int> order(spec.transponders);
  for (int k = 0; k < spec.cycles; ++k) {
    const std::int64_t cycle = 1000 + k;
    const Vec2 b(rng.uniform(5.0, 55.0), rng.uniform(5.0, 35.0));
    position_truth[cycle] = b;
    for (int t = 0; t < spec.transponders; ++t) {
      order[t] = t;
    }
    for (int j = 0; j < spec.visible; ++j) {
      std::swap(order[j], order[j + rng.index(spec.transponders - j)]);
      const int id = order[j] + 1;
      const double dz = site.height_of(id) - site.antenna_height_m;
      RangeMeasurement range;
      range.transponder = id;
      range.range_m = std::sqrt((transponder_truth[id] - b).squaredNorm() + dz * dz) +
                      spec.noise_m * rng.normal();
      range.cycle = cycle;
      range.time_s = 0.5 * k;
      drive.ranges.push_back(range);
      if (j == 0 && spec.duplicate_every > 0 && k % spec.duplicate_every == 0) {
        range.range_m += spec.noise_m * rng.normal();  // exact twice if noise-free
        drive.ranges.push_back(range);
      }
    }
  }
  TestProblem out;
  out.problem = build_problem(drive, site);
  out.truth.resize(out.problem);
  for (int t = 0; t < out.problem.num_transponders(); ++t) {
    out.truth.transponder[t] = transponder_truth[out.problem.transponder_ids[t]];
    out.truth.transponder_active[t] = 1;
  }
  for (int k = 0; k < out.problem.num_cycles(); ++k) {
    out.truth.position[k] = position_truth[out.problem.cycle_ids[k]];
    out.truth.position_active[k] = 1;
  }
  return out;
}

// `state` with every coordinate moved by N(0, sigma^2); known coordinates stay put when
// `keep_known`, as they do in a solve that holds them.
inline State perturbed(const Problem& problem, const State& state, double sigma, bool keep_known,
                       std::uint64_t seed) {
  Rng rng(seed);
  State out = state;
  for (int t = 0; t < problem.num_transponders(); ++t) {
    for (int c = 0; c < 2; ++c) {
      const double step = sigma * rng.normal();
      if (!(keep_known && problem.fixed[t][c])) {
        out.transponder[t](c) += step;
      }
    }
  }
  for (Vec2& b : out.position) {
    b += sigma * Vec2(rng.normal(), rng.normal());
  }
  return out;
}

}  // namespace lprcal::internal::test_problems
