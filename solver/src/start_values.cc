#include "start_values.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <numeric>
#include <unordered_map>

#include "block_system.h"
#include "levenberg_marquardt.h"
#include "multilateration.h"
#include "objectives.h"

namespace lprcal::internal {

namespace {

constexpr double kPi = 3.14159265358979323846;

// The ranges each cycle and each transponder may use, as observation indices.
struct Visibility {
  std::vector<std::vector<int>> by_cycle;
  std::vector<std::vector<int>> by_transponder;
};

Visibility build_visibility(const Problem& problem, const std::vector<char>& allowed) {
  Visibility v;
  v.by_cycle.resize(problem.num_cycles());
  v.by_transponder.resize(problem.num_transponders());
  for (int k = 0; k < problem.num_cycles(); ++k) {
    for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
      if (allowed.empty() || allowed[o] != 0) {
        v.by_cycle[k].push_back(o);
        v.by_transponder[problem.obs[o].transponder].push_back(o);
      }
    }
  }
  return v;
}

double median_of(std::vector<double> values) {
  if (values.empty()) {
    return 0.0;
  }
  std::nth_element(values.begin(), values.begin() + values.size() / 2, values.end());
  return values[values.size() / 2];
}

// ---------------------------------------------------------------------------
// Seed block: a few transponders seen together from many cycles.

struct Block {
  std::vector<int> transponders;
  std::vector<int> cycles;
};

struct BlockSolution {
  bool ok = false;
  double score = -1.0;  // spread of the positions across their main direction, metres
  State state;
  std::array<int, 2> gauge{-1, -1};  // transponder fixed fully, transponder fixed in y
};

std::vector<Block> candidate_blocks(const Problem& problem, const Visibility& visibility,
                                    int max_candidates) {
  constexpr int kBlockSize = 4;
  constexpr int kMaxPerCycle = 9;
  constexpr int kMaxCountedCycles = 30000;
  std::unordered_map<std::uint64_t, int> counts;
  const int n = problem.num_cycles();
  const int stride = std::max(1, n / kMaxCountedCycles);
  std::vector<std::pair<double, int>> seen;
  for (int k = 0; k < n; k += stride) {
    seen.clear();
    for (int o : visibility.by_cycle[k]) {
      seen.push_back({problem.obs[o].range_m, problem.obs[o].transponder});
    }
    if (static_cast<int>(seen.size()) < kBlockSize) {
      continue;
    }
    std::sort(seen.begin(), seen.end());
    seen.resize(std::min<std::size_t>(seen.size(), kMaxPerCycle));
    std::vector<int> ids;
    for (const auto& s : seen) {
      ids.push_back(s.second);
    }
    std::sort(ids.begin(), ids.end());
    const int m = static_cast<int>(ids.size());
    for (int a = 0; a < m; ++a) {
      for (int b = a + 1; b < m; ++b) {
        for (int c = b + 1; c < m; ++c) {
          for (int d = c + 1; d < m; ++d) {
            const std::uint64_t key = static_cast<std::uint64_t>(ids[a]) |
                                      (static_cast<std::uint64_t>(ids[b]) << 16) |
                                      (static_cast<std::uint64_t>(ids[c]) << 32) |
                                      (static_cast<std::uint64_t>(ids[d]) << 48);
            ++counts[key];
          }
        }
      }
    }
  }
  std::vector<std::pair<int, std::uint64_t>> ranked;
  ranked.reserve(counts.size());
  for (const auto& [key, count] : counts) {
    if (count >= 8) {
      ranked.push_back({count, key});
    }
  }
  std::sort(ranked.begin(), ranked.end(), [](const auto& a, const auto& b) {
    return a.first != b.first ? a.first > b.first : a.second < b.second;
  });
  if (static_cast<int>(ranked.size()) > max_candidates) {
    ranked.resize(max_candidates);
  }
  std::vector<Block> blocks;
  std::vector<int> mark(problem.num_transponders(), 0);
  for (const auto& [count, key] : ranked) {
    Block block;
    for (int i = 0; i < kBlockSize; ++i) {
      block.transponders.push_back(static_cast<int>((key >> (16 * i)) & 0xffff));
    }
    for (int t : block.transponders) {
      mark[t] = 1;
    }
    for (int k = 0; k < n; ++k) {
      int hits = 0;
      for (int o : visibility.by_cycle[k]) {
        hits += mark[problem.obs[o].transponder];
      }
      if (hits == kBlockSize) {
        block.cycles.push_back(k);
      }
    }
    for (int t : block.transponders) {
      mark[t] = 0;
    }
    constexpr std::size_t kMaxBlockCycles = 80;
    if (block.cycles.size() > kMaxBlockCycles) {
      std::vector<int> thinned;
      for (std::size_t i = 0; i < kMaxBlockCycles; ++i) {
        thinned.push_back(block.cycles[i * block.cycles.size() / kMaxBlockCycles]);
      }
      block.cycles = thinned;
    }
    blocks.push_back(block);
  }
  return blocks;
}

// Closed-form TOA factorisation of a complete block (Kuang, Burgess, Astrom
// 2013, in 2-D): the doubly centred matrix of squared horizontal ranges is
// -2 T B^T, rank 2; the unknown 2x2 upgrade follows linearly from the column
// means, which are the squared distances of each position from the
// transponders' centroid.
bool factorize_block(const Problem& problem, const Visibility& visibility, const Block& block,
                     State* state) {
  const int m = static_cast<int>(block.transponders.size());
  const int n = static_cast<int>(block.cycles.size());
  if (m < 3 || n < 6) {
    return false;
  }
  Eigen::MatrixXd squared(m, n);
  for (int c = 0; c < n; ++c) {
    const int k = block.cycles[c];
    for (int o : visibility.by_cycle[k]) {
      const Observation& obs = problem.obs[o];
      for (int i = 0; i < m; ++i) {
        if (block.transponders[i] == obs.transponder) {
          const double dz = problem.height_difference[obs.transponder];
          squared(i, c) = std::max(obs.range_m * obs.range_m - dz * dz, 0.0);
        }
      }
    }
  }
  const Eigen::VectorXd row_mean = squared.rowwise().mean();
  const Eigen::RowVectorXd column_mean = squared.colwise().mean();
  const double mean = squared.mean();
  Eigen::MatrixXd centred = squared;
  centred.colwise() -= row_mean;
  centred.rowwise() -= column_mean;
  centred.array() += mean;
  Eigen::JacobiSVD<Eigen::MatrixXd> svd(centred, Eigen::ComputeThinU | Eigen::ComputeThinV);
  const Eigen::VectorXd sv = svd.singularValues();
  if (sv.size() < 2 || !(sv(1) > 1e-9 * sv(0))) {
    return false;
  }
  const Eigen::MatrixXd u = svd.matrixU().leftCols(2) * sv.head(2).cwiseSqrt().asDiagonal();
  const Eigen::MatrixXd v = svd.matrixV().leftCols(2) * sv.head(2).cwiseSqrt().asDiagonal();
  Eigen::MatrixXd design(n, 6);
  for (int c = 0; c < n; ++c) {
    const double v1 = v(c, 0);
    const double v2 = v(c, 1);
    design.row(c) << 0.25 * v1 * v1, 0.5 * v1 * v2, 0.25 * v2 * v2, -v1, -v2, 1.0;
  }
  const Eigen::VectorXd x = design.colPivHouseholderQr().solve(column_mean.transpose());
  Mat2 p;
  p << x(0), x(1), x(1), x(2);
  Eigen::LLT<Mat2> llt(p);
  if (!x.allFinite() || llt.info() != Eigen::Success) {
    return false;
  }
  const Mat2 l = llt.matrixL();
  const Mat2 mm = l.inverse();  // M with M^-1 M^-T = P
  const Vec2 t = mm * Vec2(x(3), x(4));
  for (int i = 0; i < m; ++i) {
    state->transponder[block.transponders[i]] = mm * Vec2(u(i, 0), u(i, 1));
  }
  for (int c = 0; c < n; ++c) {
    state->position[block.cycles[c]] = -0.5 * l.transpose() * Vec2(v(c, 0), v(c, 1)) + t;
  }
  return state->transponder[block.transponders[0]].allFinite();
}

// Gauge for a frame of our own: the first transponder fixed, the second fixed across
// the line joining them. Rotates the state so that line is the x axis.
std::array<int, 2> fix_gauge(const std::vector<int>& located, State* state) {
  const int a = located[0];
  int b = located[1];
  double best = 0.0;
  for (int t : located) {
    const double d = (state->transponder[t] - state->transponder[a]).norm();
    if (t != a && d > best) {
      best = d;
      b = t;
    }
  }
  const Vec2 origin = state->transponder[a];
  const Vec2 axis = (state->transponder[b] - origin).normalized();
  Mat2 rotation;
  rotation << axis.x(), axis.y(), -axis.y(), axis.x();
  for (Vec2& t : state->transponder) {
    t = rotation * (t - origin);
  }
  for (Vec2& b_k : state->position) {
    b_k = rotation * (b_k - origin);
  }
  return {a, b};
}

ActiveSet gauge_active_set(const Problem& problem, const State& state,
                           const std::vector<char>& allowed, const std::array<int, 2>& gauge) {
  ActiveSet active = ActiveSet::from_state(problem, state, allowed, /*fix_known=*/false);
  active.transponder_free[2 * gauge[0]] = 0;
  active.transponder_free[2 * gauge[0] + 1] = 0;
  active.transponder_free[2 * gauge[1] + 1] = 0;
  return active;
}

LmResult refine(const Problem& problem, const State& shape, const std::vector<char>& allowed,
                const std::array<int, 2>& gauge, double loss_scale, int max_iterations,
                int threads, State* state) {
  const ActiveSet active = gauge_active_set(problem, shape, allowed, gauge);
  SchurSolver solver(problem, active, LinearSolverType::kAutomatic, 600, threads);
  RangeObjective objective(problem, RobustLoss{Loss::kCauchy, loss_scale});
  LmOptions options;
  options.max_iterations = max_iterations;
  options.function_tolerance = 1e-8;
  options.parameter_tolerance = 1e-8;
  return levenberg_marquardt(problem, active, objective, solver, options, state);
}

BlockSolution solve_block(const Problem& problem, const Visibility& visibility, const Block& block,
                          double sigma, int threads) {
  BlockSolution solution;
  State& state = solution.state;
  state.resize(problem);
  if (!factorize_block(problem, visibility, block, &state)) {
    return solution;
  }
  for (int t : block.transponders) {
    state.transponder_active[t] = 1;
  }
  for (int k : block.cycles) {
    state.position_active[k] = 1;
  }
  solution.gauge = fix_gauge(block.transponders, &state);
  std::vector<char> allowed(problem.num_obs(), 0);
  for (int k : block.cycles) {
    for (int o : visibility.by_cycle[k]) {
      allowed[o] = 1;
    }
  }
  const double loss_scale = std::max(3.0 * sigma, 0.1);
  refine(problem, state, allowed, solution.gauge, loss_scale, 100, threads, &state);
  std::vector<double> residuals;
  std::vector<Anchor> positions;
  for (int k : block.cycles) {
    positions.push_back(Anchor{state.position[k], 0.0, 0.0});
    for (int o : visibility.by_cycle[k]) {
      if (state.transponder_active[problem.obs[o].transponder] != 0) {
        residuals.push_back(std::abs(predicted_range(problem, state, problem.obs[o], k) -
                                     problem.obs[o].range_m));
      }
    }
  }
  std::vector<Anchor> transponders;
  for (int t : block.transponders) {
    transponders.push_back(Anchor{state.transponder[t], 0.0, 0.0});
  }
  const double residual = median_of(residuals);
  const Line path = principal_line(positions);
  const Line layout = principal_line(transponders);
  solution.ok = residual <= std::max(3.0 * sigma, 0.05) && layout.across_spread > 0.5 &&
                state.transponder[block.transponders[0]].allFinite();
  solution.score = solution.ok ? std::min(path.across_spread, path.along_spread) : -1.0;
  return solution;
}

// ---------------------------------------------------------------------------
// Growth.

class Grower {
 public:
  Grower(const Problem& problem, const std::vector<char>& allowed, const StartOptions& options,
         State* state)
      : problem_(problem),
        allowed_(allowed),
        visibility_(build_visibility(problem, allowed)),
        sigma_(options.range_sigma_m),
        threads_(options.threads),
        state_(*state),
        loss_{Loss::kCauchy, std::max(3.0 * options.range_sigma_m, 0.1)},
        accept_median_(std::max(10.0 * options.range_sigma_m, 0.3)) {}

  StartResult run() {
    StartResult result;
    std::vector<Block> blocks = candidate_blocks(problem_, visibility_, 40);
    BlockSolution best;
    for (const Block& block : blocks) {
      BlockSolution solution = solve_block(problem_, visibility_, block, sigma_, threads_);
      if (solution.ok && solution.score > best.score) {
        best = std::move(solution);
        result.seed_block_transponders = static_cast<int>(block.transponders.size());
        result.seed_block_cycles = static_cast<int>(block.cycles.size());
      }
    }
    if (!best.ok) {
      result.message =
          "no block of four transponders seen together from well-spread positions: the drive "
          "is too short or too straight to start from";
      return result;
    }
    state_ = best.state;
    gauge_ = best.gauge;
    side_uncertain_.assign(problem_.num_transponders(), 0);
    anchors_at_check_.assign(problem_.num_transponders(), 0);
    grow();
    // Final joint refinement in our own frame, with mirror tests until stable.
    joint_refine(100);
    for (int round = 0; round < 3; ++round) {
      if (flip_mirrored_transponders(problem_, allowed_, loss_.scale, &state_) == 0) {
        break;
      }
      joint_refine(100);
    }
    result.transponders_located = static_cast<int>(
        std::count(state_.transponder_active.begin(), state_.transponder_active.end(), 1));
    result.cycles_located = static_cast<int>(
        std::count(state_.position_active.begin(), state_.position_active.end(), 1));
    result.ok = true;
    return result;
  }

 private:
  int located_transponders() const {
    return static_cast<int>(
        std::count(state_.transponder_active.begin(), state_.transponder_active.end(), 1));
  }
  int located_positions() const {
    return static_cast<int>(
        std::count(state_.position_active.begin(), state_.position_active.end(), 1));
  }

  void joint_refine(int max_iterations) {
    refine(problem_, state_, allowed_, gauge_, loss_.scale, max_iterations, threads_, &state_);
  }

  std::vector<Anchor> transponder_anchors(int k) const {
    std::vector<Anchor> anchors;
    for (int o : visibility_.by_cycle[k]) {
      const int t = problem_.obs[o].transponder;
      if (state_.transponder_active[t] != 0) {
        anchors.push_back(
            Anchor{state_.transponder[t], problem_.obs[o].range_m, problem_.height_difference[t]});
      }
    }
    return anchors;
  }

  std::vector<Anchor> position_anchors(int t) const {
    std::vector<Anchor> anchors;
    for (int o : visibility_.by_transponder[t]) {
      const int k = problem_.obs_cycle[o];
      if (state_.position_active[k] != 0) {
        anchors.push_back(
            Anchor{state_.position[k], problem_.obs[o].range_m, problem_.height_difference[t]});
      }
    }
    return anchors;
  }

  void update_typical_step() {
    std::vector<double> steps;
    for (int k = 1; k < problem_.num_cycles(); ++k) {
      if (state_.position_active[k] != 0 && state_.position_active[k - 1] != 0) {
        steps.push_back((state_.position[k] - state_.position[k - 1]).norm());
      }
    }
    if (steps.size() >= 10) {
      typical_step_ = std::max(median_of(steps), 0.01);
    }
  }

  // Locates cycle k from a located neighbour j (the vehicle moved little) or in closed form.
  bool try_locate_position(int k, int j) {
    const std::vector<Anchor> anchors = transponder_anchors(k);
    if (anchors.size() < 2) {
      return false;
    }
    std::vector<Vec2> starts;
    double max_jump = 0.0;
    if (j >= 0) {
      Vec2 start = state_.position[j];
      const int jj = j + (j > k ? 1 : -1);
      if (jj >= 0 && jj < problem_.num_cycles() && state_.position_active[jj] != 0) {
        start += (state_.position[j] - state_.position[jj]) * static_cast<double>(std::abs(k - j));
      }
      starts.push_back(start);
      max_jump = 1.0 + 5.0 * typical_step_ * std::abs(k - j);
    } else if (anchors.size() >= 3) {
      const LinearFix fix = linear_multilateration(anchors);
      for (int c = 0; c < fix.count; ++c) {
        starts.push_back(fix.candidates[c]);
      }
    }
    PointFit best;
    bool have = false;
    double second_cost = std::numeric_limits<double>::infinity();
    for (const Vec2& start : starts) {
      const PointFit fit = fit_point(anchors, start, loss_);
      if (!fit.point.allFinite()) {
        continue;
      }
      if (j >= 0 && (fit.point - state_.position[j]).norm() > max_jump) {
        continue;
      }
      if (!have || fit.cost < best.cost) {
        if (have) {
          second_cost = best.cost;
        }
        best = fit;
        have = true;
      } else {
        second_cost = std::min(second_cost, fit.cost);
      }
    }
    if (!have || best.median_abs_residual > accept_median_) {
      return false;
    }
    // Without a neighbour, two mirror candidates must be told apart by the ranges.
    if (j < 0 && starts.size() > 1 && second_cost - best.cost < 4.0 * loss_.scale * loss_.scale) {
      return false;
    }
    state_.position[k] = best.point;
    state_.position_active[k] = 1;
    return true;
  }

  bool try_locate_transponder(int t) {
    const std::vector<Anchor> anchors = position_anchors(t);
    if (anchors.size() < 6) {
      return false;
    }
    const Line line = principal_line(anchors);
    if (line.along_spread < 2.0) {
      return false;
    }
    const LinearFix fix = linear_multilateration(anchors);
    if (fix.count == 0) {
      return false;
    }
    const PointFit first = fit_point(anchors, fix.candidates[0], loss_);
    const PointFit second = fit_point(anchors, mirror(line, first.point), loss_);
    const bool second_better = second.point.allFinite() && second.cost < first.cost;
    const PointFit& best = second_better ? second : first;
    const double other_cost = second_better ? first.cost : second.cost;
    if (!best.point.allFinite() || best.median_abs_residual > accept_median_) {
      return false;
    }
    state_.transponder[t] = best.point;
    state_.transponder_active[t] = 1;
    side_uncertain_[t] = (other_cost - best.cost < decisive_cost()) ? 1 : 0;
    anchors_at_check_[t] = static_cast<int>(anchors.size());
    return true;
  }

  double decisive_cost() const { return 12.5 * loss_.scale * loss_.scale; }

  // Transponders whose side was undecided get re-tested once they are seen from more places.
  void recheck_sides() {
    for (int t = 0; t < problem_.num_transponders(); ++t) {
      if (side_uncertain_[t] == 0 || state_.transponder_active[t] == 0) {
        continue;
      }
      const std::vector<Anchor> anchors = position_anchors(t);
      if (static_cast<int>(anchors.size()) < anchors_at_check_[t] * 5 / 4 + 2) {
        continue;
      }
      anchors_at_check_[t] = static_cast<int>(anchors.size());
      const Line line = principal_line(anchors);
      const PointFit current = fit_point(anchors, state_.transponder[t], loss_);
      const PointFit flipped = fit_point(anchors, mirror(line, current.point), loss_);
      const bool flip = flipped.point.allFinite() && flipped.cost < current.cost;
      state_.transponder[t] = flip ? flipped.point : current.point;
      const double margin = std::abs(flipped.cost - current.cost);
      side_uncertain_[t] = margin < decisive_cost() ? 1 : 0;
    }
  }

  void grow() {
    const int n = problem_.num_cycles();
    const int p = problem_.num_transponders();
    int positions_at_refine = located_positions();
    int transponders_at_refine = located_transponders();
    for (int round = 0; round < 10000; ++round) {
      bool changed = false;
      update_typical_step();
      // Positions: sweep forward and backward so continuity carries through in one round.
      for (int k = 0; k < n; ++k) {
        if (state_.position_active[k] == 0) {
          const int j = (k > 0 && state_.position_active[k - 1] != 0) ? k - 1 : -1;
          changed |= try_locate_position(k, j);
        }
      }
      for (int k = n - 1; k >= 0; --k) {
        if (state_.position_active[k] == 0) {
          const int j = (k + 1 < n && state_.position_active[k + 1] != 0) ? k + 1 : -1;
          changed |= try_locate_position(k, j);
        }
      }
      // Transponders, best observed first.
      std::vector<std::pair<int, int>> order;
      for (int t = 0; t < p; ++t) {
        if (state_.transponder_active[t] == 0) {
          order.push_back({-static_cast<int>(position_anchors(t).size()), t});
        }
      }
      std::sort(order.begin(), order.end());
      for (const auto& [negative_count, t] : order) {
        changed |= try_locate_transponder(t);
      }
      recheck_sides();
      const bool grew_enough = located_positions() > positions_at_refine * 13 / 10 ||
                               located_transponders() >= transponders_at_refine + 2;
      if (grew_enough || (!changed && (located_positions() != positions_at_refine ||
                                       located_transponders() != transponders_at_refine))) {
        joint_refine(30);
        for (int t = 0; t < p; ++t) {
          anchors_at_check_[t] = side_uncertain_[t] != 0 ? 0 : anchors_at_check_[t];
        }
        recheck_sides();
        // Positions that no longer fit after the refinement are dropped and re-located.
        drop_misfit_positions();
        const bool progressed = located_positions() != positions_at_refine ||
                                located_transponders() != transponders_at_refine;
        positions_at_refine = located_positions();
        transponders_at_refine = located_transponders();
        changed = changed || progressed;
      }
      if (!changed) {
        break;
      }
    }
  }

  void drop_misfit_positions() {
    for (int k = 0; k < problem_.num_cycles(); ++k) {
      if (state_.position_active[k] == 0) {
        continue;
      }
      std::vector<double> residuals;
      for (int o : visibility_.by_cycle[k]) {
        if (state_.transponder_active[problem_.obs[o].transponder] != 0) {
          residuals.push_back(std::abs(predicted_range(problem_, state_, problem_.obs[o], k) -
                                       problem_.obs[o].range_m));
        }
      }
      if (residuals.size() < 2 || median_of(residuals) > accept_median_) {
        state_.position_active[k] = 0;
      }
    }
  }

  const Problem& problem_;
  const std::vector<char>& allowed_;
  Visibility visibility_;
  double sigma_;
  int threads_;
  State& state_;
  RobustLoss loss_;
  double accept_median_;
  double typical_step_ = 2.0;
  std::array<int, 2> gauge_{0, 1};
  std::vector<char> side_uncertain_;
  std::vector<int> anchors_at_check_;
};

}  // namespace

int flip_mirrored_transponders(const Problem& problem, const std::vector<char>& obs_allowed,
                               double loss_scale_m, State* state) {
  const RobustLoss loss{Loss::kCauchy, loss_scale_m};
  const Visibility visibility = build_visibility(problem, obs_allowed);
  int flipped = 0;
  for (int t = 0; t < problem.num_transponders(); ++t) {
    if (state->transponder_active[t] == 0 || problem.fixed[t][0] || problem.fixed[t][1]) {
      continue;
    }
    std::vector<Anchor> anchors;
    for (int o : visibility.by_transponder[t]) {
      const int k = problem.obs_cycle[o];
      if (state->position_active[k] != 0) {
        anchors.push_back(
            Anchor{state->position[k], problem.obs[o].range_m, problem.height_difference[t]});
      }
    }
    if (anchors.size() < 3) {
      continue;
    }
    const Line line = principal_line(anchors);
    const PointFit current = fit_point(anchors, state->transponder[t], loss);
    const PointFit other = fit_point(anchors, mirror(line, state->transponder[t]), loss);
    if (other.point.allFinite() && other.cost < current.cost - 1e-3 * loss_scale_m * loss_scale_m &&
        (other.point - current.point).norm() > 10.0 * loss_scale_m) {
      state->transponder[t] = other.point;
      ++flipped;
    }
  }
  return flipped;
}

Alignment align_to_known_coordinates(const Problem& problem, State* state) {
  struct Known {
    Vec2 point;
    int axis;
    double value;
  };
  std::vector<Known> known;
  for (int t = 0; t < problem.num_transponders(); ++t) {
    if (state->transponder_active[t] == 0) {
      continue;
    }
    for (int c = 0; c < 2; ++c) {
      if (problem.fixed[t][c]) {
        known.push_back(Known{state->transponder[t], c, problem.known[t](c)});
      }
    }
  }
  int axis_count[2] = {0, 0};
  for (const Known& k : known) {
    ++axis_count[k.axis];
  }
  Alignment alignment;
  if (axis_count[0] == 0 || axis_count[1] == 0) {
    alignment.rms_m = alignment.other_mirror_rms_m = std::numeric_limits<double>::infinity();
    return alignment;
  }
  // For a given rotation (and mirror), the best translation is the mean misfit per axis.
  auto misfit = [&](double angle, bool mirrored, Vec2* translation) {
    const double c = std::cos(angle);
    const double s = std::sin(angle);
    Vec2 sum = Vec2::Zero();
    std::vector<Vec2> moved;
    for (const Known& k : known) {
      const Vec2 p(k.point.x(), mirrored ? -k.point.y() : k.point.y());
      const Vec2 q(c * p.x() - s * p.y(), s * p.x() + c * p.y());
      moved.push_back(q);
      sum(k.axis) += k.value - q(k.axis);
    }
    *translation = Vec2(sum.x() / axis_count[0], sum.y() / axis_count[1]);
    double cost = 0.0;
    for (std::size_t i = 0; i < known.size(); ++i) {
      const double r = known[i].value - moved[i](known[i].axis) - (*translation)(known[i].axis);
      cost += r * r;
    }
    return cost;
  };
  double best_cost = std::numeric_limits<double>::infinity();
  double other_cost = std::numeric_limits<double>::infinity();
  double best_angle = 0.0;
  bool best_mirrored = false;
  for (int mirrored = 0; mirrored < 2; ++mirrored) {
    constexpr int kSteps = 3600;
    double angle_best = 0.0;
    double cost_best = std::numeric_limits<double>::infinity();
    Vec2 translation;
    for (int i = 0; i < kSteps; ++i) {
      const double angle = 2.0 * kPi * i / kSteps;
      const double cost = misfit(angle, mirrored != 0, &translation);
      if (cost < cost_best) {
        cost_best = cost;
        angle_best = angle;
      }
    }
    // Golden-section refinement within one grid step.
    double lo = angle_best - 2.0 * kPi / kSteps;
    double hi = angle_best + 2.0 * kPi / kSteps;
    for (int i = 0; i < 60; ++i) {
      const double m1 = lo + 0.381966 * (hi - lo);
      const double m2 = hi - 0.381966 * (hi - lo);
      if (misfit(m1, mirrored != 0, &translation) < misfit(m2, mirrored != 0, &translation)) {
        hi = m2;
      } else {
        lo = m1;
      }
    }
    angle_best = 0.5 * (lo + hi);
    cost_best = misfit(angle_best, mirrored != 0, &translation);
    if (cost_best < best_cost) {
      other_cost = best_cost;
      best_cost = cost_best;
      best_angle = angle_best;
      best_mirrored = mirrored != 0;
    } else {
      other_cost = cost_best;
    }
  }
  Vec2 translation;
  misfit(best_angle, best_mirrored, &translation);
  const double c = std::cos(best_angle);
  const double s = std::sin(best_angle);
  auto transform = [&](Vec2* v) {
    const Vec2 p(v->x(), best_mirrored ? -v->y() : v->y());
    *v = Vec2(c * p.x() - s * p.y(), s * p.x() + c * p.y()) + translation;
  };
  for (Vec2& t : state->transponder) {
    transform(&t);
  }
  for (Vec2& b : state->position) {
    transform(&b);
  }
  alignment.rms_m = std::sqrt(best_cost / static_cast<double>(known.size()));
  alignment.other_mirror_rms_m = std::sqrt(other_cost / static_cast<double>(known.size()));
  return alignment;
}

StartResult compute_start_values(const Problem& problem, const std::vector<char>& obs_allowed,
                                 const StartOptions& options, State* state) {
  state->resize(problem);
  Grower grower(problem, obs_allowed, options, state);
  StartResult result = grower.run();
  if (!result.ok) {
    return result;
  }
  result.alignment = align_to_known_coordinates(problem, state);
  if (!std::isfinite(result.alignment.rms_m)) {
    result.ok = false;
    result.message = "the transponders with known coordinates could not be located";
  }
  return result;
}

}  // namespace lprcal::internal
