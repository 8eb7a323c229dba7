#include "reflection_test.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstdint>

#include "block_system.h"

namespace lprcal::internal {

double one_sided_score(double residual_m, double sigma_m, double long_sigmas, double short_sigmas) {
  const double z = residual_m / sigma_m;
  const double cap = residual_m > 0.0 ? long_sigmas : short_sigmas;
  return 0.5 * std::min(z * z, cap * cap);
}

namespace {

struct Ranged {
  int obs = 0;
  Vec2 transponder;
  double dz = 0.0;
  double range_m = 0.0;
};

double residual(const Ranged& r, const Vec2& point) {
  const Vec2 d = point - r.transponder;
  return r.range_m - std::sqrt(d.squaredNorm() + r.dz * r.dz);
}

// Plain least squares of the point on the ranges with use[i] != 0, by
// Gauss-Newton from `point` (already close: the cycle's located position).
bool fit_point(const std::vector<Ranged>& ranged, const std::vector<char>& use, Vec2* point) {
  constexpr int kIterations = 8;
  for (int iteration = 0; iteration < kIterations; ++iteration) {
    Mat2 normal = Mat2::Zero();
    Vec2 rhs = Vec2::Zero();
    for (std::size_t i = 0; i < ranged.size(); ++i) {
      if (use[i] == 0) {
        continue;
      }
      const Vec2 d = *point - ranged[i].transponder;
      const double predicted = std::sqrt(d.squaredNorm() + ranged[i].dz * ranged[i].dz);
      if (!(predicted > 1e-9)) {
        return false;
      }
      const Vec2 gradient = d / predicted;
      normal += gradient * gradient.transpose();
      rhs += gradient * (ranged[i].range_m - predicted);
    }
    Vec2 step;
    if (!solve_spd(normal, rhs, &step, 1e-8)) {
      return false;
    }
    *point += step;
    if (step.norm() < 1e-7) {
      break;
    }
  }
  return point->allFinite();
}

// Where the drive puts cycle k by its neighbours alone (some on each side),
// at the cycle's instant. NaN where the neighbours do not say.
Vec2 predicted_by_neighbours(const Problem& problem, const State& state, int k) {
  const NeighbourLine line = fit_neighbour_line(problem, state, k);
  if (line.before == 0 || line.after == 0 || !line.fitted) {
    return Vec2(std::nan(""), std::nan(""));
  }
  return line.at_cycle;
}

}  // namespace

int place_cycles_one_sided(const Problem& problem, const ReflectionTestOptions& options,
                           std::vector<char>* allowed, State* state,
                           const std::vector<char>* only) {
  const double sigma = options.sigma_m;
  auto score_of = [&](const std::vector<Ranged>& ranged, const Vec2& point) {
    double score = 0.0;
    for (const Ranged& r : ranged) {
      score +=
          one_sided_score(residual(r, point), sigma, options.long_sigmas, options.short_sigmas);
    }
    return score;
  };
  auto explained = [&](const Ranged& r, const Vec2& point) {
    const double e = residual(r, point) / sigma;
    return e <= options.long_sigmas && e >= -options.short_sigmas;
  };
  // The drive is smooth: a placement off the line of its neighbours costs
  // as a range off its geometry does, at the scatter of the neighbours'
  // prediction (robust over all cycles), capped as a reflection is (the
  // neighbours may be misplaced themselves).
  std::vector<Vec2> predicted(static_cast<std::size_t>(problem.num_cycles()));
  std::vector<double> deviations;
  for (int k = 0; k < problem.num_cycles(); ++k) {
    predicted[k] = predicted_by_neighbours(problem, *state, k);
    if (state->position_active[k] != 0 && predicted[k].allFinite()) {
      deviations.push_back((state->position[k] - predicted[k]).norm());
    }
  }
  double scatter = 0.0;
  if (deviations.size() >= 10) {
    std::nth_element(deviations.begin(), deviations.begin() + deviations.size() / 2,
                     deviations.end());
    // The median of a 2-D normal's norm is 1.177 of its per-axis sigma.
    scatter = std::max(deviations[deviations.size() / 2] / 1.177, 0.1 * sigma);
  }
  auto motion_score = [&](int k, const Vec2& point) {
    if (!(scatter > 0.0) || !predicted[k].allFinite()) {
      return 0.0;
    }
    const double z = (point - predicted[k]).norm() / scatter;
    return 0.5 * std::min(z * z, options.long_sigmas * options.long_sigmas);
  };
  // Each cycle reads the transponders and its own placement and writes only
  // its own placement and ranges: the cycles are split over the threads, and
  // the result does not depend on the split.
  const int threads = thread_count(options.threads);
  WorkerPool pool(threads);
  std::vector<int> moved_by(static_cast<std::size_t>(pool.size()), 0);
  pool.run(problem.num_cycles(), [&](int worker, int first, int last) {
    std::vector<Ranged> ranged;
    std::vector<char> use;
    std::vector<std::uint64_t> explained_sets;  // of the cycle's subsets so far
    int& moved = moved_by[static_cast<std::size_t>(worker)];
    for (int k = first; k < last; ++k) {
      if (state->position_active[k] == 0 || (only != nullptr && (*only)[k] == 0)) {
        continue;
      }
      ranged.clear();
      for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
        const int t = problem.obs[o].transponder;
        if (state->transponder_active[t] != 0 && problem.multipath[o] == 0) {
          ranged.push_back(Ranged{o, state->transponder[t], problem.height_difference[t],
                                  problem.obs[o].range_m});
        }
      }
      const int n = static_cast<int>(ranged.size());
      // Leaving a range out must leave the point overdetermined.
      if (n < 4) {
        continue;
      }
      const Vec2 current = state->position[k];
      // A cycle whose every range is used and fits within the noise has no
      // reflection that placed it: the subsets cannot gain, and trying them is
      // most of this test's cost.
      bool suspect = false;
      for (const Ranged& r : ranged) {
        const double z = residual(r, current) / sigma;
        suspect = suspect || (*allowed)[r.obs] == 0 || std::abs(z) > options.suspect_sigmas;
      }
      if (!suspect) {
        continue;
      }
      const double current_score = score_of(ranged, current) + motion_score(k, current);
      double best_score = current_score;
      Vec2 best = current;
      // Each subset is refitted on what it explains (twice), so one left-out
      // reflection can take a second, or a clean range come back, and the
      // placement is the fit of its explained ranges.
      //
      // What a subset's first fit explains decides the rest: the refits are
      // least squares on that set from a point already near its fit. A
      // subset whose first fit explains the same ranges as an earlier one's
      // ends where that one did, and is not refitted again; most subsets
      // left out a clean range that the first fit explains again (the port:
      // 68 000 suspect cycles, up to 37 subsets each, three fits a subset).
      explained_sets.clear();
      const bool remember_sets = n <= 64;
      auto try_without = [&](int left_out_a, int left_out_b) {
        use.assign(ranged.size(), 1);
        if (left_out_a < 0) {
          for (std::size_t i = 0; i < ranged.size(); ++i) {
            use[i] = explained(ranged[i], current) ? 1 : 0;
          }
        } else {
          use[static_cast<std::size_t>(left_out_a)] = 0;
        }
        if (left_out_b >= 0) {
          use[static_cast<std::size_t>(left_out_b)] = 0;
        }
        Vec2 point = current;
        for (int round = 0; round < 2; ++round) {
          if (!fit_point(ranged, use, &point)) {
            return;
          }
          int kept = 0;
          std::uint64_t set = 0;
          for (std::size_t i = 0; i < ranged.size(); ++i) {
            use[i] = explained(ranged[i], point) ? 1 : 0;
            kept += use[i];
            set |= static_cast<std::uint64_t>(use[i]) << i;
          }
          if (kept < 3) {
            return;
          }
          if (round == 0 && remember_sets) {
            if (std::find(explained_sets.begin(), explained_sets.end(), set) !=
                explained_sets.end()) {
              return;
            }
            explained_sets.push_back(set);
          }
        }
        // The placement is the fit of what it explains.
        if (!fit_point(ranged, use, &point)) {
          return;
        }
        const double score = score_of(ranged, point) + motion_score(k, point);
        if (score < best_score) {
          best_score = score;
          best = point;
        }
      };
      try_without(-1, -1);  // the refit on what the placement explains
      for (int a = 0; a < n; ++a) {
        try_without(a, -1);
        for (int b = a + 1; b < n && n >= 5; ++b) {
          try_without(a, b);
        }
      }
      // Moved only where the better placement lies off the noise of this one
      // and explains other ranges than the allowed ones: a refit of the same
      // ranges is the refinement's work.
      bool changes = false;
      for (const Ranged& r : ranged) {
        changes = changes || (explained(r, best) != ((*allowed)[r.obs] != 0));
      }
      if (best_score >= current_score - options.min_gain || !changes ||
          (best - current).norm() <= sigma) {
        continue;
      }
      state->position[k] = best;
      for (const Ranged& r : ranged) {
        (*allowed)[r.obs] = explained(r, best) ? 1 : 0;
      }
      ++moved;
    }
  });
  int moved = 0;
  for (int count : moved_by) {
    moved += count;
  }
  return moved;
}

std::vector<char> cycles_to_test_again(const Problem& problem, const State& before,
                                       const std::vector<char>& allowed_before, const State& after,
                                       const std::vector<char>& allowed_after, double tolerance_m) {
  const auto moved = [&](const Vec2& a, const Vec2& b) { return !((a - b).norm() <= tolerance_m); };
  std::vector<char> transponder_moved(static_cast<std::size_t>(problem.num_transponders()), 0);
  for (int t = 0; t < problem.num_transponders(); ++t) {
    transponder_moved[t] = before.transponder_active[t] != after.transponder_active[t] ||
                                   moved(before.transponder[t], after.transponder[t])
                               ? 1
                               : 0;
  }
  std::vector<char> changed(static_cast<std::size_t>(problem.num_cycles()), 0);
  for (int k = 0; k < problem.num_cycles(); ++k) {
    bool differs = before.position_active[k] != after.position_active[k] ||
                   moved(before.position[k], after.position[k]);
    for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1] && !differs; ++o) {
      differs = allowed_before[o] != allowed_after[o] ||
                transponder_moved[problem.obs[o].transponder] != 0;
    }
    changed[k] = differs ? 1 : 0;
  }
  // fit_neighbour_line takes up to three located neighbours each side.
  constexpr int kNeighbours = 3;
  std::vector<char> again = changed;
  for (int k = 0; k < problem.num_cycles(); ++k) {
    if (changed[k] == 0) {
      continue;
    }
    for (int side : {-1, 1}) {
      for (int j = k + side, found = 0; j >= 0 && j < problem.num_cycles() && found < kNeighbours;
           j += side) {
        if (after.position_active[j] != 0) {
          again[j] = 1;
          ++found;
        }
      }
    }
  }
  return again;
}

}  // namespace lprcal::internal
