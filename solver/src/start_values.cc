#include "start_values.h"

#include <Eigen/Dense>
#include <algorithm>
#include <array>
#include <atomic>
#include <cassert>
#include <cmath>
#include <cstdint>
#include <exception>
#include <numeric>
#include <system_error>
#include <thread>
#include <vector>

#include "block_system.h"
#include "key_counter.h"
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
  std::vector<Vec2> coordinates;  // of `transponders`, in the block's own frame
  std::vector<int> cycles;
};

struct BlockSolution {
  bool ok = false;
  double score = -1.0;  // spread of the positions across their main direction, metres
  double residual_p75 = 0.0;
  std::vector<int> transponders;
  std::vector<Vec2> coordinates;  // of `transponders`, in the block's own frame
  State state;
  std::array<int, 2> gauge{-1, -1};  // transponder fixed fully, transponder fixed in y
};

std::vector<Block> candidate_blocks(const Problem& problem, const Visibility& visibility,
                                    int max_candidates) {
  constexpr int kBlockSize = 4;
  constexpr int kMaxPerCycle = 9;
  constexpr int kMaxCountedCycles = 30000;
  KeyCounter counts;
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
            counts.add(key);
          }
        }
      }
    }
  }
  std::vector<std::pair<int, std::uint64_t>> ranked;
  counts.for_each([&ranked](std::uint64_t key, int count) {
    if (count >= 8) {
      ranked.push_back({count, key});
    }
  });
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
    // Only the cycles of the block's least seen transponder can see all four: scanning
    // those, not the whole drive once per candidate, keeps the candidates linear in the
    // drive.
    int rarest = block.transponders[0];
    for (int t : block.transponders) {
      mark[t] = 1;
      if (visibility.by_transponder[t].size() < visibility.by_transponder[rarest].size()) {
        rarest = t;
      }
    }
    int previous = -1;
    for (int o_rarest : visibility.by_transponder[rarest]) {
      const int k = problem.obs_cycle[o_rarest];
      if (k == previous) {
        continue;
      }
      previous = k;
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

// TOA factorisation of a complete block (Kuang, Burgess, Astrom, ICASSP 2013,
// in 2-D): the doubly centred matrix of squared horizontal ranges is
// -2 T B^T, rank 2. With u, v its balanced rank-2 factors, every solution is
// T_i = M u_i, B_k = -M^-T v_k / 2 + t for some 2x2 M and shift t: five
// unknowns once the rotation is fixed (M upper triangular). The linear
// upgrade from the column means fails whenever the positions lie on a conic,
// and a corner of two straight roads is one, so the five are fitted to all
// ranges of the block by Gauss-Newton from a handful of starts instead.
struct Factorisation {
  Eigen::MatrixXd u;           // m x 2
  Eigen::MatrixXd v;           // n x 2
  Eigen::MatrixXd horizontal;  // m x n horizontal ranges
};

struct Upgrade {
  double a = 1.0, b = 0.0, c = 1.0;
  Vec2 t = Vec2::Zero();

  Mat2 m() const {
    Mat2 out;
    out << a, b, 0.0, c;
    return out;
  }
  Mat2 m_inverse_transpose() const {
    Mat2 out;
    out << 1.0 / a, 0.0, -b / (a * c), 1.0 / c;
    return out;
  }
};

// The block's transponders T_i = M u_i under one upgrade, computed once per
// evaluation instead of once per range (14 % of the fit's instructions). A
// block has four transponders; the buffer is on the stack, as nothing in the
// upgrade fit's iterations allocates.
class UpgradedTransponders {
 public:
  static constexpr int kMaxTransponders = 8;

  UpgradedTransponders(const Factorisation& f, const Upgrade& g) {
    const int count = static_cast<int>(f.u.rows());
    assert(count <= kMaxTransponders);
    const Mat2 mm = g.m();
    for (int i = 0; i < count; ++i) {
      points_[static_cast<std::size_t>(i)] = mm * Vec2(f.u(i, 0), f.u(i, 1));
    }
  }
  const Vec2& at(int i) const { return points_[static_cast<std::size_t>(i)]; }

 private:
  std::array<Vec2, kMaxTransponders> points_;
};

// Gauss-Newton normal equations of the upgrade's residuals, with the analytic
// Jacobian: r_ki = |T_i - B_k| - h_ik, T_i = M u_i, B_k = -M^-T v_k / 2 + t.
// Summed range by range without forming the Jacobian, so an iteration costs
// one pass over the block's ranges (a forward-difference Jacobian cost six,
// and allocated each time).
double upgrade_normal_equations(const Factorisation& f, const Upgrade& g,
                                Eigen::Matrix<double, 5, 5>* jtj,
                                Eigen::Matrix<double, 5, 1>* jtr) {
  const int m = static_cast<int>(f.u.rows());
  const int n = static_cast<int>(f.v.rows());
  const Mat2 mit = g.m_inverse_transpose();
  const UpgradedTransponders transponders(f, g);
  // Summed in locals, not through the output pointers: the compiler cannot
  // rule out that those alias the factorisation it reads, so every term was a
  // load and a store to memory and the loop waited on its own stores.
  Eigen::Matrix<double, 5, 5> sum_jtj = Eigen::Matrix<double, 5, 5>::Zero();
  Eigen::Matrix<double, 5, 1> sum_jtr = Eigen::Matrix<double, 5, 1>::Zero();
  double cost = 0.0;
  for (int k = 0; k < n; ++k) {
    const double v0 = f.v(k, 0);
    const double v1 = f.v(k, 1);
    const Vec2 b = -0.5 * mit * Vec2(v0, v1) + g.t;
    // dB/d(a, b, c); dB/dt is the identity.
    const Vec2 db_da(0.5 * v0 / (g.a * g.a), -0.5 * g.b * v0 / (g.a * g.a * g.c));
    const Vec2 db_db(0.0, 0.5 * v0 / (g.a * g.c));
    const Vec2 db_dc(0.0, -0.5 * g.b * v0 / (g.a * g.c * g.c) + 0.5 * v1 / (g.c * g.c));
    for (int i = 0; i < m; ++i) {
      const double u0 = f.u(i, 0);
      const double u1 = f.u(i, 1);
      const Vec2 d = transponders.at(i) - b;
      const double length = d.norm();
      const double r = length - f.horizontal(i, k);
      cost += r * r;
      const Vec2 unit = d / std::max(length, 1e-12);
      const double j[5] = {unit.x() * u0 - unit.dot(db_da), unit.x() * u1 - unit.dot(db_db),
                           unit.y() * u1 - unit.dot(db_dc), -unit.x(), -unit.y()};
      // The upper triangle by hand: Eigen's rank update of a 5x5 cost twice the rest.
      for (int row = 0; row < 5; ++row) {
        sum_jtr(row) += r * j[row];
        for (int col = row; col < 5; ++col) {
          sum_jtj(row, col) += j[row] * j[col];
        }
      }
    }
  }
  for (int row = 0; row < 5; ++row) {
    for (int col = 0; col < row; ++col) {
      sum_jtj(row, col) = sum_jtj(col, row);
    }
  }
  *jtj = sum_jtj;
  *jtr = sum_jtr;
  return cost;
}

double upgrade_cost(const Factorisation& f, const Upgrade& g) {
  const int m = static_cast<int>(f.u.rows());
  const int n = static_cast<int>(f.v.rows());
  const Mat2 mit = g.m_inverse_transpose();
  const UpgradedTransponders transponders(f, g);
  double cost = 0.0;
  for (int k = 0; k < n; ++k) {
    const Vec2 b = -0.5 * mit * Vec2(f.v(k, 0), f.v(k, 1)) + g.t;
    for (int i = 0; i < m; ++i) {
      const double r = (transponders.at(i) - b).norm() - f.horizontal(i, k);
      cost += r * r;
    }
  }
  return cost;
}

Upgrade fit_upgrade(const Factorisation& f, Upgrade g, double* cost) {
  Eigen::Matrix<double, 5, 5> jtj;
  Eigen::Matrix<double, 5, 1> jtr;
  double current = upgrade_normal_equations(f, g, &jtj, &jtr);
  double lambda = 1e-3;
  auto parameters = [](const Upgrade& x) {
    Eigen::Matrix<double, 5, 1> p;
    p << x.a, x.b, x.c, x.t.x(), x.t.y();
    return p;
  };
  auto from = [](const Eigen::Matrix<double, 5, 1>& p) {
    Upgrade x;
    x.a = p(0);
    x.b = p(1);
    x.c = p(2);
    x.t = Vec2(p(3), p(4));
    return x;
  };
  for (int iteration = 0; iteration < 60; ++iteration) {
    const Eigen::Matrix<double, 5, 1> p = parameters(g);
    bool improved = false;
    while (lambda < 1e10) {
      Eigen::Matrix<double, 5, 5> damped = jtj;
      damped.diagonal() += lambda * jtj.diagonal().cwiseMax(1e-9);
      const Eigen::Matrix<double, 5, 1> step = -damped.ldlt().solve(jtr);
      const Upgrade candidate = from(p + step);
      const double value = (candidate.a > 0.0 && std::abs(candidate.c) > 1e-9)
                               ? upgrade_cost(f, candidate)
                               : std::numeric_limits<double>::infinity();
      if (std::isfinite(value) && value < current) {
        const bool small = current - value < 1e-8 * current;
        g = candidate;
        current = value;
        lambda = std::max(lambda / 4.0, 1e-12);
        improved = !small;
        break;
      }
      lambda *= 4.0;
    }
    if (!improved) {
      break;
    }
    upgrade_normal_equations(f, g, &jtj, &jtr);
  }
  *cost = current;
  return g;
}

bool factorize_block(const Problem& problem, const Visibility& visibility, const Block& block,
                     State* state) {
  const int m = static_cast<int>(block.transponders.size());
  const int n = static_cast<int>(block.cycles.size());
  if (m < 3 || m > UpgradedTransponders::kMaxTransponders || n < 6) {
    return false;
  }
  Factorisation f;
  f.horizontal.resize(m, n);
  Eigen::MatrixXd squared(m, n);
  for (int c = 0; c < n; ++c) {
    const int k = block.cycles[c];
    for (int o : visibility.by_cycle[k]) {
      const Observation& obs = problem.obs[o];
      for (int i = 0; i < m; ++i) {
        if (block.transponders[i] == obs.transponder) {
          const double dz = problem.height_difference[obs.transponder];
          squared(i, c) = std::max(obs.range_m * obs.range_m - dz * dz, 0.0);
          f.horizontal(i, c) = std::sqrt(squared(i, c));
        }
      }
    }
  }
  const Eigen::VectorXd row_mean = squared.rowwise().mean();
  const Eigen::RowVectorXd column_mean = squared.colwise().mean();
  Eigen::MatrixXd centred = squared;
  centred.colwise() -= row_mean;
  centred.rowwise() -= column_mean;
  centred.array() += squared.mean();
  Eigen::JacobiSVD<Eigen::MatrixXd> svd(centred, Eigen::ComputeThinU | Eigen::ComputeThinV);
  const Eigen::VectorXd sv = svd.singularValues();
  if (sv.size() < 2 || !(sv(1) > 1e-9 * sv(0))) {
    return false;
  }
  f.u = svd.matrixU().leftCols(2) * sv.head(2).cwiseSqrt().asDiagonal();
  f.v = svd.matrixV().leftCols(2) * sv.head(2).cwiseSqrt().asDiagonal();

  // Starts: a log-spaced grid over the scale, aspect and shear of M, and the
  // shift from the positions' centroid to the transponders' at a few places.
  std::vector<std::pair<double, Upgrade>> starts;
  const double spread = std::sqrt(f.horizontal.array().square().mean());
  for (double a : {0.5, 1.0, 2.0}) {
    for (double aspect : {0.5, 1.0, 2.0}) {
      for (double shear : {-1.0, 0.0, 1.0}) {
        for (int shift = 0; shift < 5; ++shift) {
          Upgrade g;
          g.a = a;
          g.c = a * aspect;
          g.b = a * shear;
          const double angle = shift * kPi / 2.0;
          g.t = Vec2(std::cos(angle), std::sin(angle)) * (shift == 0 ? 0.0 : 0.5 * spread);
          starts.push_back({upgrade_cost(f, g), g});
        }
      }
    }
  }
  std::sort(starts.begin(), starts.end(),
            [](const auto& x, const auto& y) { return x.first < y.first; });
  constexpr std::size_t kRefinedStarts = 12;
  double best_cost = std::numeric_limits<double>::infinity();
  Upgrade best;
  // Starts that end in the same basin end at the same cost; once three have
  // reached the lowest one, the other starts are not tried (on the loop most
  // blocks reach their minimum from the first three starts of twelve).
  constexpr int kAgreeingStarts = 3;
  int agreeing = 0;
  for (std::size_t s = 0; s < std::min(kRefinedStarts, starts.size()); ++s) {
    double cost = 0.0;
    const Upgrade g = fit_upgrade(f, starts[s].second, &cost);
    if (std::abs(cost - best_cost) <= 1e-6 * best_cost) {
      ++agreeing;
    } else if (cost < best_cost) {
      agreeing = 1;
    }
    if (cost < best_cost) {
      best_cost = cost;
      best = g;
    }
    if (agreeing >= kAgreeingStarts) {
      break;
    }
  }
  if (!std::isfinite(best_cost)) {
    return false;
  }
  const Mat2 mm = best.m();
  const Mat2 mit = best.m_inverse_transpose();
  for (int i = 0; i < m; ++i) {
    state->transponder[block.transponders[i]] = mm * Vec2(f.u(i, 0), f.u(i, 1));
  }
  for (int c = 0; c < n; ++c) {
    state->position[block.cycles[c]] = -0.5 * mit * Vec2(f.v(c, 0), f.v(c, 1)) + best.t;
  }
  return true;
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

LmResult refine_active(const Problem& problem, const ActiveSet& active, double loss_scale,
                       int max_iterations, int threads, State* state, double function_tolerance) {
  // Dense where at most 600 coordinates are free: the dense reduced system holds only those
  // (once it was sized by all the site's transponders, located or not, and factorising
  // 1208 x 1208 was 44 % of the instructions of the port route's solve in 20 000 cycles).
  // The growth's windows on the port free a few hundred at a time, which CHOLMOD took
  // about 11 ms each to factorise and a dense Cholesky of 600 takes 7 ms.
  constexpr int kDenseLimit = 600;
  SchurSolver solver(problem, active, LinearSolverType::kAutomatic, kDenseLimit, threads);
  RangeObjective objective(problem, RobustLoss{Loss::kCauchy, loss_scale}, solver.workers());
  LmOptions options;
  options.max_iterations = max_iterations;
  options.function_tolerance = function_tolerance;
  options.parameter_tolerance = 1e-8;
  return levenberg_marquardt(problem, active, objective, solver, options, state);
}

LmResult refine(const Problem& problem, const State& shape, const std::vector<char>& allowed,
                const std::array<int, 2>& gauge, double loss_scale, int max_iterations, int threads,
                State* state, double function_tolerance = 1e-8) {
  const ActiveSet active = gauge_active_set(problem, shape, allowed, gauge);
  return refine_active(problem, active, loss_scale, max_iterations, threads, state,
                       function_tolerance);
}

BlockSolution solve_block_locally(const Problem& problem, const Visibility& visibility,
                                  const Block& block, double sigma, int threads) {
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
  // Positions the factorisation left in a wrong local minimum are located afresh
  // from the block's transponders, then the block is refined once more.
  const RobustLoss loss{Loss::kCauchy, loss_scale};
  int relocated = 0;
  for (int k : block.cycles) {
    const std::vector<Anchor> anchors =
        anchors_from_transponders(problem, state, visibility.by_cycle[k]);
    const PointFit current = fit_point(anchors, state.position[k], loss);
    if (current.median_abs_residual > 3.0 * loss_scale) {
      const LocatedPoint located = locate_point(anchors, loss);
      if (located.ok && located.best.cost < current.cost) {
        state.position[k] = located.best.point;
        ++relocated;
      }
    }
  }
  if (relocated > 0) {
    refine(problem, state, allowed, solution.gauge, loss_scale, 100, threads, &state);
  }
  std::vector<double> residuals;
  std::vector<Anchor> positions;
  for (int k : block.cycles) {
    positions.push_back(Anchor{state.position[k], 0.0, 0.0});
    for (int o : visibility.by_cycle[k]) {
      if (state.transponder_active[problem.obs[o].transponder] != 0) {
        residuals.push_back(
            std::abs(predicted_range(problem, state, problem.obs[o], k) - problem.obs[o].range_m));
      }
    }
  }
  std::vector<Anchor> transponders;
  for (int t : block.transponders) {
    transponders.push_back(Anchor{state.transponder[t], 0.0, 0.0});
  }
  // Most of the block's ranges must fit, not just half: a wrong local minimum
  // can fit half of them well.
  std::sort(residuals.begin(), residuals.end());
  const double residual = residuals.empty() ? std::numeric_limits<double>::infinity()
                                            : residuals[residuals.size() * 3 / 4];
  solution.residual_p75 = residual;
  const Line path = principal_line(positions);
  const Line layout = principal_line(transponders);
  solution.ok = residual <= std::max(2.0 * sigma, 0.04) && layout.across_spread > 0.5 &&
                state.transponder[block.transponders[0]].allFinite();
  solution.score = solution.ok ? std::min(path.across_spread, path.along_spread) : -1.0;
  return solution;
}

// Solves a block on a problem of its own: the block's transponders and cycles
// and only the ranges between them. Its refinements then cost what the block
// holds (a few hundred ranges), not what the whole drive holds, which made
// the block solutions grow with the drive times the number of blocks.
BlockSolution solve_block(const Problem& problem, const Visibility& visibility, const Block& block,
                          double sigma, int threads) {
  Problem sub;
  std::vector<int> local(problem.num_transponders(), -1);
  Block local_block;
  for (std::size_t i = 0; i < block.transponders.size(); ++i) {
    const int t = block.transponders[i];
    local[t] = static_cast<int>(i);
    local_block.transponders.push_back(static_cast<int>(i));
    sub.transponder_ids.push_back(problem.transponder_ids[t]);
    sub.height_difference.push_back(problem.height_difference[t]);
    sub.fixed.push_back({false, false});
    sub.known.push_back(Vec2::Zero());
    sub.flagged_by_unit.push_back(0);
  }
  sub.cycle_begin.push_back(0);
  for (std::size_t c = 0; c < block.cycles.size(); ++c) {
    const int k = block.cycles[c];
    local_block.cycles.push_back(static_cast<int>(c));
    sub.cycle_ids.push_back(problem.cycle_ids[k]);
    sub.cycle_time.push_back(problem.cycle_time[k]);
    for (int o : visibility.by_cycle[k]) {
      Observation observation = problem.obs[o];
      if (local[observation.transponder] < 0) {
        continue;
      }
      observation.transponder = local[observation.transponder];
      sub.obs.push_back(observation);
      sub.obs_cycle.push_back(static_cast<int>(c));
    }
    sub.cycle_begin.push_back(sub.num_obs());
  }
  const Visibility sub_visibility = build_visibility(sub, {});
  BlockSolution solution = solve_block_locally(sub, sub_visibility, local_block, sigma, threads);
  solution.transponders = block.transponders;
  if (!solution.state.transponder.empty()) {
    for (std::size_t i = 0; i < block.transponders.size(); ++i) {
      solution.coordinates.push_back(solution.state.transponder[i]);
    }
  }
  for (int& g : solution.gauge) {
    g = g >= 0 ? block.transponders[g] : g;
  }
  solution.state = State{};
  return solution;
}

}  // namespace

struct BlockCache {
  std::vector<BlockSolution> good;
};
void BlockCacheDeleter::operator()(BlockCache* cache) const {
  delete cache;
}

namespace {

// ---------------------------------------------------------------------------
// Growth.

double weakest_information(const PointFit& fit) {
  return Eigen::SelfAdjointEigenSolver<Mat2>(fit.information).eigenvalues()(0);
}

// A transponder located from positions: where, its robust cost and its
// mirror image's about the line of the positions, and that line.
struct TransponderFix {
  Vec2 point = Vec2::Zero();
  double cost = 0.0;
  double mirror_cost = 0.0;
  Line line;
};

// Locates a transponder from the positions that see it once they pass three
// tests: six or more, spread along their line, and a cross-range sigma under
// kMaxTransponderCrossSigma. Seen from a narrow angle only, a transponder is
// poorly placed across the lines of sight; the growth waits until the drive
// has seen it from further round.
constexpr double kMaxTransponderCrossSigma = 0.5;  // metres
bool locate_transponder(const std::vector<Anchor>& anchors, const RobustLoss& loss, double sigma,
                        double accept_median, TransponderFix* fix) {
  if (anchors.size() < 6) {
    return false;
  }
  const Line line = principal_line(anchors);
  if (line.along_spread < 2.0) {
    return false;
  }
  const LocatedPoint located = locate_point(anchors, loss);
  if (!located.ok || located.best.median_abs_residual > accept_median) {
    return false;
  }
  const PointFit& best = located.best;
  const double anchor_sigma = std::max(1.5 * best.median_abs_residual, 3.0 * sigma);
  if (anchor_sigma / std::sqrt(std::max(weakest_information(best), 1e-12)) >
      kMaxTransponderCrossSigma) {
    return false;
  }
  fix->point = best.point;
  fix->cost = best.cost;
  fix->mirror_cost = located.mirror_cost;
  fix->line = line;
  return true;
}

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
        accept_median_(std::max(5.0 * options.range_sigma_m, 0.15)) {}

  StartResult run(int attempt, BlockCachePtr* cache) {
    StartResult result;
    // Many small blocks, each solved on its own, then joined where they share
    // three transponders not on a line: a block decides its own mirror image,
    // so the joined layout carries no undecided sides.
    BlockCachePtr local;
    if (cache == nullptr) {
      cache = &local;
    }
    if (!*cache) {
      cache->reset(new BlockCache);
      const std::vector<Block> blocks = candidate_blocks(problem_, visibility_, kMaxBlocks);
      std::vector<BlockSolution> solutions = solve_blocks(blocks);
      for (BlockSolution& solution : solutions) {
        if (solution.ok && solution.score >= kMinBlockSpread) {
          (*cache)->good.push_back(std::move(solution));
        }
      }
      std::sort((*cache)->good.begin(), (*cache)->good.end(),
                [](const BlockSolution& a, const BlockSolution& b) { return a.score > b.score; });
    }
    std::vector<BlockSolution> good = (*cache)->good;
    if (good.empty()) {
      result.message =
          "no block of four transponders seen together from well-spread positions: the drive "
          "is too short or too straight to start from";
      return result;
    }
    // The seed of attempt a is the a-th block sharing no transponder with the earlier seeds.
    std::vector<char> used(problem_.num_transponders(), 0);
    std::size_t seed = good.size();
    for (std::size_t b = 0, found = 0; b < good.size(); ++b) {
      bool disjoint = true;
      for (int t : good[b].transponders) {
        disjoint = disjoint && used[t] == 0;
      }
      if (!disjoint) {
        continue;
      }
      if (static_cast<int>(found++) == attempt) {
        seed = b;
        break;
      }
      for (int t : good[b].transponders) {
        used[t] = 1;
      }
    }
    if (seed == good.size()) {
      result.message = "no further seed block to start from";
      result.no_further_seed = true;
      return result;
    }
    std::rotate(good.begin(), good.begin() + static_cast<std::ptrdiff_t>(seed),
                good.begin() + static_cast<std::ptrdiff_t>(seed) + 1);
    result.joined_transponders = join_blocks(good);
    result.good_blocks = static_cast<int>(good.size());
    std::vector<int> located;
    for (int t = 0; t < problem_.num_transponders(); ++t) {
      if (state_.transponder_active[t] != 0) {
        located.push_back(t);
      }
    }
    gauge_ = fix_gauge(located, &state_);
    side_uncertain_.assign(problem_.num_transponders(), 0);
    position_firm_.assign(problem_.num_cycles(), 0);
    soft_run_.assign(problem_.num_cycles(), 0);
    closed_form_refused_.assign(problem_.num_cycles(), -1);
    for (int k = 0; k < problem_.num_cycles(); ++k) {
      try_locate_position(k, -1);
    }
    joint_refine(50);
    drop_misfit_positions();
    side_line_.assign(problem_.num_transponders(), Line{});
    votes_mirrored_.assign(problem_.num_transponders(), 0.0);
    votes_as_located_.assign(problem_.num_transponders(), 0.0);
    anchored_votes_mirrored_.assign(problem_.num_transponders(), 0.0);
    anchored_votes_as_located_.assign(problem_.num_transponders(), 0.0);
    anchors_at_check_.assign(problem_.num_transponders(), 0);
    grow();
    result.windowed_growth_refinements = windowed_growth_refinements_;
    result.whole_growth_refinements = whole_growth_refinements_;
    const std::vector<char> undecided_after_growth = side_uncertain_;
    polish(12);
    // Final joint refinement in our own frame, with mirror tests until stable.
    joint_refine(100);
    for (int round = 0; round < 3; ++round) {
      if (flip_mirrored_transponders(problem_, allowed_, loss_.scale, &state_, threads_) == 0) {
        break;
      }
      joint_refine(100);
    }
    result.transponders_located = static_cast<int>(
        std::count(state_.transponder_active.begin(), state_.transponder_active.end(), 1));
    result.cycles_located = static_cast<int>(
        std::count(state_.position_active.begin(), state_.position_active.end(), 1));
    // A transponder with a known coordinate seen only from a straight
    // stretch: the ranges leave its side open (the polish clears the flag
    // whenever it locates it, decided or not, so the growth's verdict is
    // taken), the known coordinates can close it. Loop seed 2 with every
    // real-world effect: transponder 3 (y known) 27.5 m off on the wrong
    // side, the start refused at 3.0 m misfit.
    for (int t = 0; t < problem_.num_transponders(); ++t) {
      if (undecided_after_growth[t] == 0 || state_.transponder_active[t] == 0 ||
          !(problem_.fixed[t][0] || problem_.fixed[t][1])) {
        continue;
      }
      const std::vector<Anchor> anchors = position_anchors(t);
      const PointFit current = fit_point(anchors, state_.transponder[t], loss_);
      const PointFit other =
          fit_point(anchors, mirror(side_line_[t], state_.transponder[t]), loss_);
      // Only where the ranges do not tell decisively (loop seed 2: the wrong
      // side was 6.4 decisive costs cheaper, the polish having fitted the
      // positions near it to that side); every test after the start still
      // applies to the survey grown from the choice.
      if (other.point.allFinite() && current.point.allFinite() &&
          other.cost < current.cost + kKnownSideMargin * decisive_cost() &&
          (other.point - current.point).norm() > 10.0 * loss_.scale) {
        result.known_side_alternatives.push_back({t, other.point});
      }
    }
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

  static constexpr int kMaxBlocks = 150;
  static constexpr double kMinBlockSpread = 3.0;  // metres, positions across their main line

  // The blocks on the cores, one block per core at a time, each on one
  // thread: a block is a few hundred ranges, and split over the cores inside
  // (a worker pool per refinement) its synchronisation cost more than its
  // ranges. A block's solution no longer depends on the machine's cores.
  std::vector<BlockSolution> solve_blocks(const std::vector<Block>& blocks) const {
    std::vector<BlockSolution> solutions(blocks.size());
    std::atomic<std::size_t> next{0};
    const int workers = thread_count(threads_, static_cast<int>(blocks.size()));
    std::vector<std::exception_ptr> failures(static_cast<std::size_t>(workers));
    const auto work = [&](int worker) {
      try {
        for (std::size_t b = next++; b < blocks.size(); b = next++) {
          solutions[b] = solve_block(problem_, visibility_, blocks[b], sigma_, 1);
        }
      } catch (...) {
        failures[static_cast<std::size_t>(worker)] = std::current_exception();
        next = blocks.size();
      }
    };
    std::vector<std::thread> helpers;
    for (int worker = 1; worker < workers; ++worker) {
      try {
        helpers.emplace_back(work, worker);
      } catch (const std::system_error&) {
        break;  // no thread to be had: the others, this one included, take its blocks
      }
    }
    work(0);
    for (std::thread& helper : helpers) {
      helper.join();
    }
    for (const std::exception_ptr& failure : failures) {
      if (failure) {
        std::rethrow_exception(failure);
      }
    }
    return solutions;
  }

  // Joins block solutions into one layout of transponders, starting from the
  // best spread block; each further block is fitted by the orthogonal
  // Procrustes map (rotation or reflection) on the transponders it shares.
  // Returns the number of transponders placed.
  int join_blocks(const std::vector<BlockSolution>& blocks) {
    const int p = problem_.num_transponders();
    std::vector<Vec2> sum(p, Vec2::Zero());
    std::vector<int> count(p, 0);
    std::vector<char> joined(blocks.size(), 0);
    for (std::size_t i = 0; i < blocks[0].transponders.size(); ++i) {
      sum[blocks[0].transponders[i]] = blocks[0].coordinates[i];
      count[blocks[0].transponders[i]] = 1;
    }
    joined[0] = 1;
    const double limit = std::max(5.0 * sigma_, 0.15);
    bool progress = true;
    while (progress) {
      progress = false;
      for (std::size_t b = 0; b < blocks.size(); ++b) {
        if (joined[b] != 0) {
          continue;
        }
        std::vector<Anchor> shared;
        std::vector<Vec2> source;
        std::vector<Vec2> target;
        for (std::size_t i = 0; i < blocks[b].transponders.size(); ++i) {
          const int t = blocks[b].transponders[i];
          if (count[t] > 0) {
            source.push_back(blocks[b].coordinates[i]);
            target.push_back(sum[t] / count[t]);
            shared.push_back(Anchor{target.back(), 0.0, 0.0});
          }
        }
        if (source.size() < 3 || source.size() == blocks[b].transponders.size() ||
            principal_line(shared).across_spread < kMinBlockSpread) {
          continue;
        }
        Vec2 cs = Vec2::Zero();
        Vec2 ct = Vec2::Zero();
        for (std::size_t i = 0; i < source.size(); ++i) {
          cs += source[i];
          ct += target[i];
        }
        cs /= static_cast<double>(source.size());
        ct /= static_cast<double>(source.size());
        Mat2 h = Mat2::Zero();
        for (std::size_t i = 0; i < source.size(); ++i) {
          h += (source[i] - cs) * (target[i] - ct).transpose();
        }
        Eigen::JacobiSVD<Mat2> svd(h, Eigen::ComputeFullU | Eigen::ComputeFullV);
        const Mat2 map = svd.matrixV() * svd.matrixU().transpose();
        double squares = 0.0;
        for (std::size_t i = 0; i < source.size(); ++i) {
          squares += (map * (source[i] - cs) + ct - target[i]).squaredNorm();
        }
        if (std::sqrt(squares / static_cast<double>(source.size())) > limit) {
          continue;  // a block in a wrong local minimum, or one that disagrees
        }
        for (std::size_t i = 0; i < blocks[b].transponders.size(); ++i) {
          const int t = blocks[b].transponders[i];
          const Vec2 placed = map * (blocks[b].coordinates[i] - cs) + ct;
          if (count[t] == 0) {
            sum[t] = placed;
            count[t] = 1;
          }
        }
        joined[b] = 1;
        progress = true;
      }
    }
    int placed = 0;
    for (int t = 0; t < p; ++t) {
      if (count[t] > 0) {
        state_.transponder[t] = sum[t] / count[t];
        state_.transponder_active[t] = 1;
        ++placed;
      }
    }
    return placed;
  }

  void joint_refine(int max_iterations) {
    transponders_moved();
    refine(problem_, state_, allowed_, gauge_, loss_.scale, max_iterations, threads_, &state_);
  }

  // The refinements between growth rounds only steady what the next round
  // builds on; the last digits of the cost are the final refinement's job.
  // Their iterations over the whole drive were a fifth of the start's work.
  //
  // Only the part of the drive the round changed is refined: the transponders
  // located or moved since the last refinement and those seen from the cycles
  // located since, with every located cycle that sees one of them; the rest is
  // held (its ranges are left out, since they involve nothing free). On a site
  // whose every round touches most of the drive (the loop: 30 transponders seen
  // from everywhere) that window is most of it and the whole drive is refined
  // as before; on the port the rounds add a few transponders at the front, and
  // refining the whole located drive each time made the growth grow with the
  // transponders times the drive. The polish and the final joint refinement
  // still refine the whole drive.
  void growth_refine() {
    constexpr int kGrowthIterations = 12;
    constexpr double kGrowthFunctionTolerance = 1e-6;
    transponders_moved();
    const int p = problem_.num_transponders();
    const int n = problem_.num_cycles();
    std::vector<char> transponder_free(p, 0);
    for (int t = 0; t < p; ++t) {
      transponder_free[t] =
          state_.transponder_active[t] != 0 &&
          (transponder_active_at_refine_[t] == 0 ||
           (state_.transponder[t] - transponder_at_refine_[t]).norm() > kWindowMoveM);
    }
    for (int k = 0; k < n; ++k) {
      if (state_.position_active[k] == 0 || position_active_at_refine_[k] != 0) {
        continue;
      }
      for (int o : visibility_.by_cycle[k]) {
        const int t = problem_.obs[o].transponder;
        transponder_free[t] = transponder_free[t] || state_.transponder_active[t] != 0;
      }
    }
    std::vector<char> in_window(n, 0);
    int window_cycles = 0;
    for (int k = 0; k < n; ++k) {
      if (state_.position_active[k] == 0) {
        continue;
      }
      for (int o : visibility_.by_cycle[k]) {
        if (transponder_free[problem_.obs[o].transponder] != 0) {
          in_window[k] = 1;
          ++window_cycles;
          break;
        }
      }
    }
    if (2 * window_cycles > located_positions()) {
      ++whole_growth_refinements_;
      refine(problem_, state_, allowed_, gauge_, loss_.scale, kGrowthIterations, threads_, &state_,
             kGrowthFunctionTolerance);
    } else {
      ActiveSet active = gauge_active_set(problem_, state_, allowed_, gauge_);
      for (int t = 0; t < p; ++t) {
        if (transponder_free[t] == 0) {
          active.transponder_free[2 * t] = 0;
          active.transponder_free[2 * t + 1] = 0;
        }
      }
      for (int k = 0; k < n; ++k) {
        if (in_window[k] != 0) {
          continue;
        }
        active.position_active[k] = 0;
        for (int o = problem_.cycle_begin[k]; o < problem_.cycle_begin[k + 1]; ++o) {
          active.obs_used[o] = 0;
        }
      }
      ++windowed_growth_refinements_;
      refine_active(problem_, active, loss_.scale, kGrowthIterations, threads_, &state_,
                    kGrowthFunctionTolerance);
    }
    remember_refined();
  }

  // What the last growth refinement saw, for the next one's window.
  void remember_refined() {
    transponder_at_refine_ = state_.transponder;
    transponder_active_at_refine_ = state_.transponder_active;
    position_active_at_refine_ = state_.position_active;
  }
  static constexpr double kWindowMoveM = 0.01;

  // Located transponders seen in cycle k. One whose side is still undecided
  // (seen only from a straight stretch) is used only where the side does not
  // matter: near the line it was seen from, where both mirror images give
  // ranges within the noise (range difference 2 h d / r for a point h off the
  // line and a transponder d off it).
  struct Undecided {
    int transponder;
    Anchor as_located;  // the side it was placed on
    Anchor mirrored;    // its mirror image about the line it was seen from
  };

  // Observation o's transponder where it stands, as an anchor for o's cycle.
  Anchor transponder_anchor(int o) const {
    const int t = problem_.obs[o].transponder;
    return Anchor{state_.transponder[t], problem_.obs[o].range_m, problem_.height_difference[t]};
  }

  std::vector<Anchor> transponder_anchors(int k, const Vec2* near,
                                          std::vector<Undecided>* undecided = nullptr) const {
    std::vector<Anchor> anchors;
    for (int o : visibility_.by_cycle[k]) {
      const int t = problem_.obs[o].transponder;
      if (state_.transponder_active[t] == 0) {
        continue;
      }
      const Anchor anchor = transponder_anchor(o);
      if (side_uncertain_[t] != 0) {
        if (near == nullptr) {
          continue;
        }
        const Line& line = side_line_[t];
        const Vec2 normal(-line.direction.y(), line.direction.x());
        const double h = std::abs((*near - line.centre).dot(normal));
        const double d = std::abs((state_.transponder[t] - line.centre).dot(normal));
        if (2.0 * h * d / std::max(problem_.obs[o].range_m, 1.0) > side_tolerance_m()) {
          if (undecided != nullptr) {
            Anchor other = anchor;
            other.point = mirror(line, anchor.point);
            undecided->push_back(Undecided{t, anchor, other});
          }
          continue;
        }
      }
      anchors.push_back(anchor);
    }
    return anchors;
  }

  double side_tolerance_m() const { return std::max(2.0 * sigma_, 0.05); }

  std::int64_t closed_form_key(std::size_t anchors) const {
    return transponder_epoch_ * 65536 + static_cast<std::int64_t>(anchors);
  }
  // Called wherever located transponders move or change their side.
  void transponders_moved() { ++transponder_epoch_; }

  std::vector<Anchor> position_anchors(int t) const {
    std::vector<Anchor> anchors;
    for (int o : visibility_.by_transponder[t]) {
      const int k = problem_.obs_cycle[o];
      if (state_.position_active[k] != 0 && position_firm_[k] != 0) {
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
    if (j < 0) {
      // No neighbour to follow: the ranges alone must decide, mirror included.
      const std::vector<Anchor> anchors = transponder_anchors(k, nullptr);
      if (anchors.size() < 3) {
        return false;
      }
      // Between two moves of the located transponders their set only grows, so the same
      // epoch and anchor count mean the same anchors and the same refusal: every growth
      // round retried every cycle still unlocated, a closed-form fit each.
      const std::int64_t key = closed_form_key(anchors.size());
      if (closed_form_refused_[k] == key) {
        return false;
      }
      const LocatedPoint located = locate_point(anchors, loss_);
      if (!located.ok || located.best.median_abs_residual > accept_median_ ||
          weakest_information(located.best) < kMinPositionInformation ||
          located.mirror_cost - located.best.cost < decisive_cost()) {
        closed_form_refused_[k] = key;
        return false;
      }
      state_.position[k] = located.best.point;
      state_.position_active[k] = 1;
      position_firm_[k] = 1;
      return true;
    }
    Vec2 prediction = state_.position[j];
    const int jj = j + (j > k ? 1 : -1);
    if (jj >= 0 && jj < problem_.num_cycles() && state_.position_active[jj] != 0) {
      prediction +=
          (state_.position[j] - state_.position[jj]) * static_cast<double>(std::abs(k - j));
    }
    std::vector<Undecided> undecided;
    const std::vector<Anchor> anchors = transponder_anchors(k, &prediction, &undecided);
    constexpr std::size_t kMaxHypotheses = 3;
    if (undecided.size() > kMaxHypotheses) {
      undecided.resize(kMaxHypotheses);
    }
    // Three ranges at least, so that a wrong anchor shows in the residuals.
    if (anchors.size() + undecided.size() < 3) {
      return false;
    }
    // Off the line an undecided transponder was seen from, both of its mirror
    // images are tried; the ranges of this cycle vote for the side that fits.
    const double prior_sigma = std::max(0.5 * typical_step_, 0.05);
    const int combinations = 1 << undecided.size();
    std::vector<PointFit> fits(combinations);
    int best = -1;
    for (int combination = 0; combination < combinations; ++combination) {
      std::vector<Anchor> all = anchors;
      for (std::size_t u = 0; u < undecided.size(); ++u) {
        all.push_back(((combination >> u) & 1) != 0 ? undecided[u].mirrored
                                                    : undecided[u].as_located);
      }
      // Ranges enter the fit with unit weight, so the prior is weighted by
      // (range sigma / prior sigma)^2: it holds only what the ranges leave free.
      const double range_sigma = std::max(sigma_, 0.01);
      fits[combination] = fit_point(all, prediction, loss_, 30, prediction,
                                    (range_sigma * range_sigma) / (prior_sigma * prior_sigma));
      if (fits[combination].point.allFinite() &&
          (best < 0 || fits[combination].cost < fits[best].cost)) {
        best = combination;
      }
    }
    if (best < 0) {
      return false;
    }
    const PointFit& fit = fits[best];
    const double max_jump = 1.0 + 5.0 * typical_step_ * std::abs(k - j);
    if ((fit.point - state_.position[j]).norm() > max_jump ||
        fit.median_abs_residual > accept_median_) {
      return false;
    }
    // With fewer than two settled transponders some choice of mirror images
    // always fits: the position carries the track on, but it is soft, placing
    // no transponders lest a drifting track spread its error. It still votes
    // (soft votes settle many sides correctly), but a side is settled only with
    // support from positions that hold on to a settled transponder
    // (settle_sides_by_votes).
    const bool firm = anchors.size() >= 2;
    // A soft track is followed only a short way from the last firm position:
    // long enough to round a corner, too short to wander off into a ghost.
    const int soft_run = firm ? 0 : soft_run_[j] + 1;
    if (soft_run > kMaxSoftRun) {
      return false;
    }
    soft_run_[k] = soft_run;
    position_firm_[k] = firm ? 1 : 0;
    for (std::size_t u = 0; u < undecided.size(); ++u) {
      double other = std::numeric_limits<double>::infinity();
      for (int combination = 0; combination < combinations; ++combination) {
        if ((((combination ^ best) >> u) & 1) != 0 && fits[combination].point.allFinite()) {
          other = std::min(other, fits[combination].cost);
        }
      }
      const double margin = std::min(other - fit.cost, 10.0 * decisive_cost());
      const int t = undecided[u].transponder;
      const bool for_mirror = ((best >> u) & 1) != 0;
      (for_mirror ? votes_mirrored_[t] : votes_as_located_[t]) += margin;
      if (!anchors.empty()) {
        (for_mirror ? anchored_votes_mirrored_[t] : anchored_votes_as_located_[t]) += margin;
      }
    }
    state_.position[k] = fit.point;
    state_.position_active[k] = 1;
    return true;
  }

  // Settles undecided sides once the votes of the positions off their line agree.
  int settle_sides_by_votes(bool need_anchored) {
    int settled = 0;
    const double needed = settling_cost();
    for (int t = 0; t < problem_.num_transponders(); ++t) {
      if (side_uncertain_[t] == 0) {
        continue;
      }
      const double for_mirror = votes_mirrored_[t];
      const double against = votes_as_located_[t];
      if (std::max(for_mirror, against) < needed ||
          std::min(for_mirror, against) > 0.2 * std::max(for_mirror, against)) {
        continue;
      }
      // A position located from none of the settled transponders is fitted to
      // the undecided ones and the track alone; where that track has drifted, a
      // run of such positions votes for the wrong sides in unison (loop seed 5:
      // transponders 3 and 12 mirrored on their votes only, 8 transponders
      // 17-217 m off and the first start attempt refused). So part of the
      // winning side's evidence must come from positions with an anchor; a
      // third of what is needed, 0.1 let loop seed 4 go wrong the same way.
      // Early in some drives such votes are all there is and they are right
      // (loop seed 12: transponders 2 and 21), so where the growth stalls the
      // sides held back settle on the votes they have (grow()).
      const double anchored =
          for_mirror > against ? anchored_votes_mirrored_[t] : anchored_votes_as_located_[t];
      if (need_anchored && anchored < kMinAnchoredVoteShare * needed) {
        continue;
      }
      settle_side(t, for_mirror > against);
      ++settled;
    }
    return settled;
  }

  // Settles undecided transponder t on its mirror image about the line it
  // was seen from, or where it is, and fits it there to its positions.
  void settle_side(int t, bool mirrored) {
    if (mirrored) {
      state_.transponder[t] = mirror(side_line_[t], state_.transponder[t]);
    }
    const PointFit fit = fit_point(position_anchors(t), state_.transponder[t], loss_);
    if (fit.point.allFinite()) {
      state_.transponder[t] = fit.point;
    }
    side_uncertain_[t] = 0;
    transponders_moved();
    votes_mirrored_[t] = votes_as_located_[t] = 0.0;
    anchored_votes_mirrored_[t] = anchored_votes_as_located_[t] = 0.0;
  }

  // Settles the sides of undecided transponders together, from the cycles no
  // growth reached. A stretch of road whose transponders were all placed from
  // the straight roads before and after it is seen only from cycles that need
  // their sides to be located, and the track entering it is soft: loop seed
  // 11's east road (9 transponders placed undecided from the roads at either
  // end, its five passes of about 150 cycles each never located, the votes of
  // the soft entries contradictory) left 6 of them 28-136 m off and all three
  // start attempts refused. Each unlocated cycle is located for every choice
  // of sides of the undecided transponders it sees; the choice for all of
  // them that explains those cycles best settles each side whose other
  // choice costs decisively more. Returns the sides settled.
  int settle_sides_jointly() {
    std::vector<int> slot(static_cast<std::size_t>(problem_.num_transponders()), -1);
    std::vector<int> members;
    for (int t = 0; t < problem_.num_transponders(); ++t) {
      if (side_uncertain_[t] != 0 && state_.transponder_active[t] != 0) {
        members.push_back(t);
      }
    }
    if (members.empty()) {
      return 0;
    }
    // The unlocated cycles that see an undecided transponder, and how many
    // of them see each.
    std::vector<int> cycles;
    std::vector<int> views(static_cast<std::size_t>(problem_.num_transponders()), 0);
    for (int k = 0; k < problem_.num_cycles(); ++k) {
      if (state_.position_active[k] != 0) {
        continue;
      }
      bool sees = false;
      for (int o : visibility_.by_cycle[k]) {
        const int t = problem_.obs[o].transponder;
        if (side_uncertain_[t] != 0 && state_.transponder_active[t] != 0) {
          ++views[static_cast<std::size_t>(t)];
          sees = true;
        }
      }
      if (sees) {
        cycles.push_back(k);
      }
    }
    // The most seen, as many as an enumeration of their choices allows.
    std::sort(members.begin(), members.end(), [&](int a, int b) {
      return views[static_cast<std::size_t>(a)] != views[static_cast<std::size_t>(b)]
                 ? views[static_cast<std::size_t>(a)] > views[static_cast<std::size_t>(b)]
                 : a < b;
    });
    while (!members.empty() && views[static_cast<std::size_t>(members.back())] == 0) {
      members.pop_back();
    }
    if (members.size() > kMaxJointSides) {
      members.resize(kMaxJointSides);
    }
    if (members.empty()) {
      return 0;
    }
    for (std::size_t m = 0; m < members.size(); ++m) {
      slot[static_cast<std::size_t>(members[m])] = static_cast<int>(m);
    }
    // Consecutive cycles tell much the same: every stride-th is enough.
    const std::size_t stride = std::max<std::size_t>(1, cycles.size() / kMaxJointCycles);
    // Per cycle, the members it sees (bit i of its local choice is member
    // seen[i]) and the robust cost of its best location for each choice.
    struct CycleChoices {
      std::vector<int> seen;
      std::vector<double> cost;
      std::vector<char> fits;  // the location's residuals within acceptance
    };
    std::vector<CycleChoices> table;
    for (std::size_t c = 0; c < cycles.size(); c += stride) {
      const int k = cycles[c];
      std::vector<Anchor> decided;
      std::vector<Anchor> as_located;
      std::vector<int> seen;
      for (int o : visibility_.by_cycle[k]) {
        const int t = problem_.obs[o].transponder;
        if (state_.transponder_active[t] == 0) {
          continue;
        }
        const Anchor anchor = transponder_anchor(o);
        if (side_uncertain_[t] == 0) {
          decided.push_back(anchor);
        } else if (slot[static_cast<std::size_t>(t)] >= 0 && seen.size() < kMaxJointCycleSides) {
          as_located.push_back(anchor);
          seen.push_back(slot[static_cast<std::size_t>(t)]);
        }
      }
      // Four ranges at least: with three, some choice nearly always fits.
      if (seen.empty() || decided.size() + seen.size() < 4) {
        continue;
      }
      CycleChoices choices;
      choices.seen = seen;
      const int combinations = 1 << seen.size();
      choices.cost.assign(static_cast<std::size_t>(combinations), 0.0);
      choices.fits.assign(static_cast<std::size_t>(combinations), 0);
      for (int combination = 0; combination < combinations; ++combination) {
        std::vector<Anchor> anchors = decided;
        for (std::size_t i = 0; i < seen.size(); ++i) {
          Anchor anchor = as_located[i];
          if (((combination >> i) & 1) != 0) {
            anchor.point =
                mirror(side_line_[members[static_cast<std::size_t>(seen[i])]], anchor.point);
          }
          anchors.push_back(anchor);
        }
        const LocatedPoint located = locate_point(anchors, loss_);
        // A choice no point fits costs what every range as an outlier would.
        double cost = 0.0;
        for (const Anchor& anchor : anchors) {
          cost += 0.5 * loss_.rho(anchor.range_m * anchor.range_m);
        }
        if (located.ok && located.best.cost < cost) {
          cost = located.best.cost;
          choices.fits[static_cast<std::size_t>(combination)] =
              located.best.median_abs_residual <= accept_median_ ? 1 : 0;
        }
        choices.cost[static_cast<std::size_t>(combination)] = cost;
      }
      table.push_back(std::move(choices));
    }
    if (table.empty()) {
      return 0;
    }
    const std::uint32_t choices_of_all = 1U << members.size();
    std::vector<double> total(choices_of_all, 0.0);
    std::vector<int> fitting(choices_of_all, 0);
    for (std::uint32_t choice = 0; choice < choices_of_all; ++choice) {
      for (const CycleChoices& cycle : table) {
        int local = 0;
        for (std::size_t i = 0; i < cycle.seen.size(); ++i) {
          local |= static_cast<int>((choice >> cycle.seen[i]) & 1U) << i;
        }
        total[choice] += cycle.cost[static_cast<std::size_t>(local)];
        fitting[choice] += cycle.fits[static_cast<std::size_t>(local)];
      }
    }
    const std::uint32_t best =
        static_cast<std::uint32_t>(std::min_element(total.begin(), total.end()) - total.begin());
    // A choice that leaves most of these cycles unexplained says the
    // transponders are wrong in more than their sides.
    if (2 * fitting[best] < static_cast<int>(table.size())) {
      return 0;
    }
    const double needed = settling_cost();
    int settled = 0;
    for (std::size_t m = 0; m < members.size(); ++m) {
      double other = std::numeric_limits<double>::infinity();
      for (std::uint32_t choice = 0; choice < choices_of_all; ++choice) {
        if (((choice ^ best) >> m & 1U) != 0) {
          other = std::min(other, total[choice]);
        }
      }
      if (other - total[best] < needed) {
        continue;
      }
      settle_side(members[m], (best >> m & 1U) != 0);
      ++settled;
    }
    return settled;
  }
  static constexpr std::size_t kMaxJointSides = 12;
  static constexpr std::size_t kMaxJointCycleSides = 6;
  static constexpr std::size_t kMaxJointCycles = 400;

  bool try_locate_transponder(int t) {
    const std::vector<Anchor> anchors = position_anchors(t);
    TransponderFix fix;
    if (!locate_transponder(anchors, loss_, sigma_, accept_median_, &fix)) {
      return false;
    }
    state_.transponder[t] = fix.point;
    state_.transponder_active[t] = 1;
    side_uncertain_[t] = side_decided(fix.line, fix.cost, fix.mirror_cost) ? 0 : 1;
    side_line_[t] = fix.line;
    anchors_at_check_[t] = static_cast<int>(anchors.size());
    return true;
  }

  // Positions from lines of sight crossing at less than about 30 degrees drift
  // along the bisector; they are left for a later round with more transponders.
  static constexpr double kMinPositionInformation = 0.13;

  // The side of a transponder is decided by how far the positions that see it
  // stray from a straight line. Positions located from transponders ahead and
  // behind carry cross-track errors of decimetres, so a bend of less than a few
  // metres is no evidence, however well the ranges seem to fit.
  static constexpr double kMinDecidingBend = 2.0;  // metres, across-track spread
  // How much the ranges may prefer one side of an undecided known transponder
  // and still let the known coordinates choose (decisive costs).
  static constexpr double kKnownSideMargin = 10.0;

  bool side_decided(const Line& line, double best_cost, double mirror_cost) const {
    return line.across_spread >= kMinDecidingBend && mirror_cost - best_cost >= decisive_cost();
  }

  double decisive_cost() const { return 12.5 * loss_.scale * loss_.scale; }
  // The evidence that settles an undecided side, by votes or jointly.
  double settling_cost() const { return 20.0 * decisive_cost(); }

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
      transponders_moved();
      const Line line = principal_line(anchors);
      const PointFit current = fit_point(anchors, state_.transponder[t], loss_);
      const PointFit flipped = fit_point(anchors, mirror(line, current.point), loss_);
      // Once the drive has turned, the mirror image about the line of all the
      // positions is no longer the other candidate: a transponder placed on the
      // wrong side of one straight road has its right place elsewhere (loop
      // seed 1 with every real-world effect: transponder 13 placed 112 m off,
      // its mirror image about the bent line 133 m off, and located afresh
      // from the same positions 1.3 m off at a quarter of the robust cost). So
      // it is located afresh too, and the cheapest of the three is compared
      // with the cheapest one elsewhere.
      const LocatedPoint located = locate_point(anchors, loss_);
      std::vector<const PointFit*> candidates{&current};
      if (flipped.point.allFinite()) {
        candidates.push_back(&flipped);
      }
      if (located.ok && located.best.point.allFinite()) {
        candidates.push_back(&located.best);
      }
      const PointFit* best = candidates[0];
      for (const PointFit* candidate : candidates) {
        best = candidate->cost < best->cost ? candidate : best;
      }
      double elsewhere = std::numeric_limits<double>::infinity();
      for (const PointFit* candidate : candidates) {
        if ((candidate->point - best->point).norm() > 10.0 * loss_.scale) {
          elsewhere = std::min(elsewhere, candidate->cost);
        }
      }
      // Only a decided comparison moves it: on a straight stretch the two sides
      // fit alike and the noise alone would pick one.
      const bool decided = std::isfinite(elsewhere) && side_decided(line, best->cost, elsewhere);
      const bool moved = decided && best != &current;
      state_.transponder[t] = moved ? best->point : current.point;
      side_uncertain_[t] = decided ? 0 : 1;
      side_line_[t] = line;
    }
  }

  void grow() {
    const int n = problem_.num_cycles();
    const int p = problem_.num_transponders();
    int positions_at_refine = located_positions();
    int transponders_at_refine = located_transponders();
    remember_refined();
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
      settle_sides_by_votes(/*need_anchored=*/true);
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
      // Two more transponders on a small site, a sixteenth more on a large one: a fixed two
      // refined the whole located drive some 300 times on the port's 600 transponders.
      const bool grew_enough =
          located_positions() > positions_at_refine * 13 / 10 ||
          located_transponders() >=
              transponders_at_refine + std::max(2, transponders_at_refine / 16);
      if (grew_enough || (!changed && (located_positions() != positions_at_refine ||
                                       located_transponders() != transponders_at_refine))) {
        growth_refine();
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
        // Stalled: the sides held back for want of anchored votes settle on
        // the votes they have, and the growth goes on from them.
        if (settle_sides_by_votes(/*need_anchored=*/false) > 0) {
          continue;
        }
        if (settle_sides_jointly() > 0) {
          continue;
        }
        break;
      }
    }
  }

  // Alternating resection and intersection over everything located: each
  // transponder is located afresh from all positions that see it (mirror image
  // included) and kept where that fits better, then each position from all
  // transponders it sees. Most of both are right after the growth, so the few
  // that went astray (a side chosen on a straight stretch, a position led off
  // by one) are outvoted under the robust loss.
  //
  // A transponder is located afresh in a later pass only if that pass can find
  // it elsewhere: when a position that sees it was relocated, or its anchors
  // changed by a tenth. The joint refinement between passes moves everything a
  // little, which moves no minimum of its ranges far; locating every
  // transponder from its thousand positions in every pass cost 0.8 G of the
  // loop's 16 G instructions.
  //
  // The transponders are located on the cores: each from the positions alone,
  // which this loop does not move, writing only its own entries (on the port
  // the first pass's 600 multilaterations were 0.25 s on one core).
  void polish(int max_passes) {
    const int p = problem_.num_transponders();
    std::vector<char> relocate(p, 1);
    std::vector<std::size_t> anchors_at_locate(p, 0);
    // Whether transponder t moved to a new place (or was located).
    auto polish_transponder = [&](int t) {
      if (t == gauge_[0] || t == gauge_[1]) {
        return false;
      }
      const std::vector<Anchor> anchors = position_anchors(t);
      if (anchors.size() < 6) {
        return false;
      }
      const bool active = state_.transponder_active[t] != 0;
      if (!active) {
        // New ones pass the growth's tests (spread, cross-range sigma) first.
        return try_locate_transponder(t);
      }
      const std::size_t before = anchors_at_locate[t];
      if (relocate[t] == 0 &&
          10 * std::max(anchors.size(), before) <= 11 * std::min(anchors.size(), before)) {
        const PointFit current = fit_point(anchors, state_.transponder[t], loss_);
        state_.transponder[t] = current.point;
        return false;
      }
      const LocatedPoint located = locate_point(anchors, loss_);
      if (!located.ok || located.best.median_abs_residual > accept_median_) {
        return false;
      }
      relocate[t] = 0;
      anchors_at_locate[t] = anchors.size();
      const PointFit current = fit_point(anchors, state_.transponder[t], loss_);
      side_uncertain_[t] = 0;
      if (located.best.cost < current.cost - decisive_cost()) {
        state_.transponder[t] = located.best.point;
        return true;
      }
      state_.transponder[t] = current.point;
      return false;
    };
    WorkerPool pool(thread_count(threads_, p));
    std::vector<int> moved_by(static_cast<std::size_t>(pool.size()), 0);
    for (int pass = 0; pass < max_passes; ++pass) {
      std::fill(moved_by.begin(), moved_by.end(), 0);
      std::atomic<int> next{0};
      pool.run(pool.size(), [&](int worker, int /*begin*/, int /*end*/) {
        for (int t = next++; t < p; t = next++) {
          moved_by[static_cast<std::size_t>(worker)] += polish_transponder(t) ? 1 : 0;
        }
      });
      int changed = std::accumulate(moved_by.begin(), moved_by.end(), 0);
      for (int k = 0; k < problem_.num_cycles(); ++k) {
        const std::vector<Anchor> anchors =
            anchors_from_transponders(problem_, state_, visibility_.by_cycle[k]);
        if (anchors.size() < 3) {
          continue;
        }
        const bool active = state_.position_active[k] != 0;
        const PointFit current =
            active ? fit_point(anchors, state_.position[k], loss_) : PointFit{};
        if (active && current.median_abs_residual <= 3.0 * loss_.scale) {
          state_.position[k] = current.point;
          position_firm_[k] = 1;
          continue;
        }
        const LocatedPoint located = locate_point(anchors, loss_);
        if (located.ok && located.best.median_abs_residual <= accept_median_ &&
            located.mirror_cost - located.best.cost >= decisive_cost() &&
            (!active || located.best.cost < current.cost)) {
          state_.position[k] = located.best.point;
          state_.position_active[k] = 1;
          position_firm_[k] = 1;
          ++changed;
          for (int o : visibility_.by_cycle[k]) {
            relocate[problem_.obs[o].transponder] = 1;
          }
        }
      }
      joint_refine(30);
      drop_misfit_positions();
      if (changed == 0) {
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
  std::vector<char> position_firm_;  // located from two settled transponders or more
  std::vector<int> soft_run_;        // soft positions in a row up to this one
  static constexpr int kMaxSoftRun = 40;
  std::vector<Line> side_line_;         // the line each undecided transponder was seen from
  std::vector<double> votes_mirrored_;  // evidence from positions off that line
  std::vector<double> votes_as_located_;
  std::vector<double> anchored_votes_mirrored_;  // the part from positions with an anchor
  std::vector<double> anchored_votes_as_located_;
  static constexpr double kMinAnchoredVoteShare = 0.3;
  std::vector<int> anchors_at_check_;
  std::vector<Vec2> transponder_at_refine_;  // the state at the last growth refinement
  std::vector<char> transponder_active_at_refine_;
  std::vector<char> position_active_at_refine_;
  int windowed_growth_refinements_ = 0;
  int whole_growth_refinements_ = 0;
  std::int64_t transponder_epoch_ = 0;
  std::vector<std::int64_t> closed_form_refused_;  // closed_form_key of the last refusal, or -1
};

}  // namespace

int flip_mirrored_transponders(const Problem& problem, const std::vector<char>& obs_allowed,
                               double loss_scale_m, State* state, int threads) {
  constexpr std::size_t kCoarseStride = 8;
  constexpr std::size_t kMinCoarseAnchors = 16;
  const RobustLoss loss{Loss::kCauchy, loss_scale_m};
  const Visibility visibility = build_visibility(problem, obs_allowed);
  // Each transponder is re-fitted from the positions alone and writes only its
  // own place: the transponders are split over the threads, and the result
  // does not depend on the split (on the port, 600 transponders and their
  // 1.2 M ranges were a serial stretch between two screenings).
  WorkerPool pool(thread_count(threads, problem.num_transponders()));
  std::vector<int> flipped_by(static_cast<std::size_t>(pool.size()), 0);
  pool.run(problem.num_transponders(), [&](int worker, int first, int last) {
    for (int t = first; t < last; ++t) {
      if (state->transponder_active[t] == 0 || problem.fixed[t][0] || problem.fixed[t][1]) {
        continue;
      }
      const std::vector<Anchor> anchors =
          anchors_from_positions(problem, *state, visibility.by_transponder[t]);
      if (anchors.size() < 3) {
        continue;
      }
      const Line line = principal_line(anchors);
      const Vec2 mirrored = mirror(line, state->transponder[t]);
      // A first look on every eighth position: a mirror image whose fit
      // there slides back to where the transponder is (no minimum of its
      // own), or ends worse by half, is no better a place on all of them.
      // The full fits are for the rest (on the port the mirror's fit from
      // ~2 000 positions, about ten iterations, was most of the test, and
      // for nearly every transponder it slid back).
      if (anchors.size() >= kCoarseStride * kMinCoarseAnchors) {
        std::vector<Anchor> coarse;
        coarse.reserve(anchors.size() / kCoarseStride + 1);
        for (std::size_t i = 0; i < anchors.size(); i += kCoarseStride) {
          coarse.push_back(anchors[i]);
        }
        const double held_cost = fit_point(coarse, state->transponder[t], loss, 0).cost;
        const PointFit coarse_other = fit_point(coarse, mirrored, loss);
        if (coarse_other.point.allFinite() &&
            (coarse_other.cost > 1.5 * held_cost + 10.0 * loss_scale_m * loss_scale_m ||
             (coarse_other.point - state->transponder[t]).norm() <= 3.0 * loss_scale_m)) {
          continue;
        }
      }
      const PointFit current = fit_point(anchors, state->transponder[t], loss);
      const PointFit other = fit_point(anchors, mirrored, loss);
      if (other.point.allFinite() &&
          other.cost < current.cost - 1e-3 * loss_scale_m * loss_scale_m &&
          (other.point - current.point).norm() > 10.0 * loss_scale_m) {
        state->transponder[t] = other.point;
        ++flipped_by[static_cast<std::size_t>(worker)];
      }
    }
  });
  return std::accumulate(flipped_by.begin(), flipped_by.end(), 0);
}

int relocate_mostly_rejected(const Problem& problem, const std::vector<char>& allowed, double share,
                             double loss_scale_m, State* state) {
  const RobustLoss loss{Loss::kCauchy, loss_scale_m};
  // Only the transponders' lists: the cycles' 200 000 small lists of a full
  // visibility were most of this function's time on the port.
  std::vector<std::vector<int>> by_transponder(problem.num_transponders());
  for (int o = 0; o < problem.num_obs(); ++o) {
    by_transponder[problem.obs[o].transponder].push_back(o);
  }
  int moved = 0;
  for (int t = 0; t < problem.num_transponders(); ++t) {
    if (state->transponder_active[t] == 0 || problem.fixed[t][0] || problem.fixed[t][1]) {
      continue;
    }
    // Counted before the anchors are made: most transponders lose few ranges.
    int seen = 0;
    int rejected = 0;
    for (int o : by_transponder[t]) {
      const bool placed = state->position_active[problem.obs_cycle[o]] != 0;
      seen += placed;
      rejected += placed && allowed[o] == 0;
    }
    if (seen < 6 || rejected <= share * static_cast<double>(seen)) {
      continue;
    }
    const std::vector<Anchor> anchors = anchors_from_positions(problem, *state, by_transponder[t]);
    const LocatedPoint located = locate_point(anchors, loss);
    const PointFit current = fit_point(anchors, state->transponder[t], loss);
    const double limit = 3.0 * loss_scale_m;
    if (located.ok &&
        consensus_score(anchors, located.best.point, limit) >
            consensus_score(anchors, current.point, limit) &&
        (located.best.point - current.point).norm() > loss_scale_m) {
      state->transponder[t] = located.best.point;
      ++moved;
    }
  }
  return moved;
}

int relocate_mostly_rejected_positions(const Problem& problem, std::vector<char>* allowed,
                                       double share, double loss_scale_m, State* state,
                                       int threads) {
  const RobustLoss loss{Loss::kCauchy, loss_scale_m};
  const double limit = 3.0 * loss_scale_m;
  // Each cycle is located from the transponders alone and writes only its
  // own position and ranges: the cycles are split over the threads.
  WorkerPool pool(cycle_pass_threads(threads, problem.num_cycles()));
  std::vector<int> moved_by(static_cast<std::size_t>(pool.size()), 0);
  pool.run(problem.num_cycles(), [&](int worker, int begin, int end) {
    for (int k = begin; k < end; ++k) {
      if (state->position_active[k] == 0) {
        continue;
      }
      // Counted before the anchors are made: most cycles lose none of their ranges.
      int seen = 0;
      int rejected = 0;
      for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
        const bool located_transponder = state->transponder_active[problem.obs[o].transponder] != 0;
        seen += located_transponder;
        rejected += located_transponder && (*allowed)[o] == 0;
      }
      if (seen < 3 || rejected <= share * static_cast<double>(seen)) {
        continue;
      }
      const std::vector<Anchor> anchors = anchors_from_transponders(problem, *state, k);
      const LocatedPoint located = locate_point(anchors, loss);
      if (located.ok && consensus_score(anchors, located.best.point, limit) >
                            consensus_score(anchors, state->position[k], limit)) {
        state->position[k] = located.best.point;
        for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
          (*allowed)[o] = 1;
        }
        ++moved_by[static_cast<std::size_t>(worker)];
      }
    }
  });
  return std::accumulate(moved_by.begin(), moved_by.end(), 0);
}

Alignment align_to_known_coordinates(const Problem& problem, State* state, bool fit_scale) {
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
  int known_transponders = 0;
  for (int t = 0; t < problem.num_transponders(); ++t) {
    known_transponders +=
        state->transponder_active[t] != 0 && (problem.fixed[t][0] || problem.fixed[t][1]);
  }
  Alignment alignment;
  // The same rule as the site check, over the located ones: fewer leave a mirror free.
  if (axis_count[0] < 2 || axis_count[1] < 2 || known_transponders < 3) {
    alignment.rms_m = alignment.other_mirror_rms_m = std::numeric_limits<double>::infinity();
    return alignment;
  }
  // A scale needs a known value beyond the four that fix a similarity, or
  // every start would fit (and its mirror image alike).
  const bool scaled = fit_scale && known.size() > 4;
  struct Motion {
    double cost = 0.0;  // sum of the squared misfits of the known values
    Vec2 translation = Vec2::Zero();
    double scale = 1.0;
  };
  // For a given rotation (and mirror), the best translation is the mean misfit
  // per axis; with a scale, the scale is the least-squares slope of the known
  // values over the rotated start's, about those means, within the plausible
  // range.
  auto motion_at = [&](double angle, bool mirrored) {
    const double c = std::cos(angle);
    const double s = std::sin(angle);
    Vec2 sum = Vec2::Zero();
    Vec2 value_mean = Vec2::Zero();
    Vec2 moved_mean = Vec2::Zero();
    std::vector<Vec2> moved;
    for (const Known& k : known) {
      const Vec2 p(k.point.x(), mirrored ? -k.point.y() : k.point.y());
      const Vec2 q(c * p.x() - s * p.y(), s * p.x() + c * p.y());
      moved.push_back(q);
      sum(k.axis) += k.value - q(k.axis);
      value_mean(k.axis) += k.value / axis_count[k.axis];
      moved_mean(k.axis) += q(k.axis) / axis_count[k.axis];
    }
    Motion motion;
    motion.translation = Vec2(sum.x() / axis_count[0], sum.y() / axis_count[1]);
    if (scaled) {
      double covariance = 0.0;
      double variance = 0.0;
      for (std::size_t i = 0; i < known.size(); ++i) {
        const int a = known[i].axis;
        const double dq = moved[i](a) - moved_mean(a);
        covariance += dq * (known[i].value - value_mean(a));
        variance += dq * dq;
      }
      if (variance > 0.0) {
        motion.scale = std::clamp(covariance / variance, 1.0 - kMaxStartRangeScaleError,
                                  1.0 + kMaxStartRangeScaleError);
      }
      motion.translation = value_mean - motion.scale * moved_mean;
    }
    for (std::size_t i = 0; i < known.size(); ++i) {
      const int a = known[i].axis;
      const double r = known[i].value - motion.scale * moved[i](a) - motion.translation(a);
      motion.cost += r * r;
    }
    return motion;
  };
  double best_cost = std::numeric_limits<double>::infinity();
  double other_cost = std::numeric_limits<double>::infinity();
  double best_angle = 0.0;
  bool best_mirrored = false;
  for (int mirrored = 0; mirrored < 2; ++mirrored) {
    constexpr int kSteps = 3600;
    double angle_best = 0.0;
    double cost_best = std::numeric_limits<double>::infinity();
    for (int i = 0; i < kSteps; ++i) {
      const double angle = 2.0 * kPi * i / kSteps;
      const double cost = motion_at(angle, mirrored != 0).cost;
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
      if (motion_at(m1, mirrored != 0).cost < motion_at(m2, mirrored != 0).cost) {
        hi = m2;
      } else {
        lo = m1;
      }
    }
    angle_best = 0.5 * (lo + hi);
    cost_best = motion_at(angle_best, mirrored != 0).cost;
    if (cost_best < best_cost) {
      other_cost = best_cost;
      best_cost = cost_best;
      best_angle = angle_best;
      best_mirrored = mirrored != 0;
    } else {
      other_cost = cost_best;
    }
  }
  const Motion best = motion_at(best_angle, best_mirrored);
  const double c = std::cos(best_angle);
  const double s = std::sin(best_angle);
  auto transform = [&](Vec2* v) {
    const Vec2 p(v->x(), best_mirrored ? -v->y() : v->y());
    *v = best.scale * Vec2(c * p.x() - s * p.y(), s * p.x() + c * p.y()) + best.translation;
  };
  for (Vec2& t : state->transponder) {
    transform(&t);
  }
  for (Vec2& b : state->position) {
    transform(&b);
  }
  alignment.rms_m = std::sqrt(best_cost / static_cast<double>(known.size()));
  alignment.other_mirror_rms_m = std::sqrt(other_cost / static_cast<double>(known.size()));
  alignment.scaled = scaled;
  alignment.scale = best.scale;
  return alignment;
}

int locate_missing_positions(const Problem& problem, const std::vector<char>& allowed, double sigma,
                             State* state, bool prediction_first, int threads) {
  const double inlier_limit = std::max(4.0 * sigma, 0.1);
  const RobustLoss loss{Loss::kCauchy, std::max(3.0 * sigma, 0.05)};
  // The cycles are placed in stretches of the drive, each on one thread, the
  // even stretches first and the odd ones after them. A cycle's neighbour line
  // sees the placements of its own stretch so far, those of the even stretches
  // once they are done, and elsewhere the cycles located before this call: no
  // thread reads a placement another may be writing, and the result does not
  // depend on the thread count. (On the port, 140 000 cycles placed one after
  // another were 1.5 s on one core.)
  constexpr int kStretchCycles = 4096;
  const int cycles = problem.num_cycles();
  const int stretches = (cycles + kStretchCycles - 1) / kStretchCycles;
  const std::vector<char> located_before = state->position_active;
  auto place_stretch = [&](int stretch, bool even_done) {
    const int first = stretch * kStretchCycles;
    const int last = std::min(cycles, first + kStretchCycles);
    auto located = [&](int j) -> const Vec2* {
      const int of = j / kStretchCycles;
      const bool placed_visible = of == stretch || (even_done && of % 2 == 0);
      const char active = placed_visible ? state->position_active[j] : located_before[j];
      return active != 0 ? &state->position[j] : nullptr;
    };
    int placed = 0;
    for (int k = first; k < last; ++k) {
      if (state->position_active[k] != 0) {
        continue;
      }
      const std::vector<Anchor> anchors = anchors_from_transponders(problem, *state, k, allowed);
      if (anchors.size() < 3) {
        continue;
      }
      const NeighbourLine line = fit_neighbour_line_through(problem, k, nullptr, located);
      PointFit predicted;
      int predicted_score = -1;
      if (line.fitted) {
        predicted = fit_point(anchors, line.at_cycle, loss);
        if (predicted.point.allFinite()) {
          predicted_score = consensus_score(anchors, predicted.point, inlier_limit);
        }
      }
      bool found = false;
      Vec2 point = Vec2::Zero();
      int score = 0;
      // A cycle that agrees with its neighbours' line but for one range (the
      // port's thinned start: a fifth of the cycles, mostly one reflection
      // each) is placed there too; the multilateration could only prefer a
      // point that fits the one range as well. Four ranges agreeing at least.
      const int anchor_count = static_cast<int>(anchors.size());
      if (!prediction_first || predicted_score < std::max(4, anchor_count - 1)) {
        const LocatedPoint located_point = locate_point(anchors, loss);
        if (located_point.ok) {
          found = true;
          point = located_point.best.point;
          score = consensus_score(anchors, point, inlier_limit);
        }
      }
      if (predicted_score >= 0 && (!found || predicted_score > score)) {
        found = true;
        point = predicted.point;
        score = predicted_score;
      }
      // Three ranges that agree, as a cycle the count of unexplained cycles explains.
      if (!found || score < 3) {
        continue;
      }
      state->position[k] = point;
      state->position_active[k] = 1;
      ++placed;
    }
    return placed;
  };
  WorkerPool pool(thread_count(threads, (stretches + 1) / 2));
  std::vector<int> placed_by(static_cast<std::size_t>(pool.size()), 0);
  for (int parity = 0; parity < 2; ++parity) {
    std::atomic<int> next{0};
    const int of_parity = (stretches + 1 - parity) / 2;
    pool.run(pool.size(), [&](int worker, int /*begin*/, int /*end*/) {
      for (int i = next++; i < of_parity; i = next++) {
        placed_by[static_cast<std::size_t>(worker)] += place_stretch(2 * i + parity, parity == 1);
      }
    });
  }
  return std::accumulate(placed_by.begin(), placed_by.end(), 0);
}

int locate_transponders_from_positions(const Problem& problem, const std::vector<char>& allowed,
                                       double sigma, State* state) {
  const RobustLoss loss{Loss::kCauchy, std::max(3.0 * sigma, 0.1)};
  const double accept_median = std::max(5.0 * sigma, 0.15);
  const Visibility visibility = build_visibility(problem, allowed);
  int located = 0;
  for (int t = 0; t < problem.num_transponders(); ++t) {
    if (state->transponder_active[t] != 0) {
      continue;
    }
    TransponderFix fix;
    if (locate_transponder(anchors_from_positions(problem, *state, visibility.by_transponder[t]),
                           loss, sigma, accept_median, &fix)) {
      state->transponder[t] = fix.point;
      state->transponder_active[t] = 1;
      ++located;
    }
  }
  return located;
}

int start_cycle_stride(int cycles, int transponders, int max_start_cycles) {
  if (max_start_cycles <= 0) {
    return 1;
  }
  const long long target = std::max<long long>(
      max_start_cycles, static_cast<long long>(kStartCyclesPerTransponder) * transponders);
  return static_cast<int>(std::max<long long>(1, cycles / target));
}

namespace {

// A drive of one cycle in `stride`, with the transponders of the whole.
struct ThinnedDrive {
  Problem problem;
  std::vector<char> allowed;
  std::vector<int> cycle;  // thinned cycle index -> the whole drive's
};

// From each stretch of `stride` cycles the one with the most usable ranges,
// so that thinning does not pick the one cycle of a stretch that saw little.
ThinnedDrive thin_drive(const Problem& whole, const std::vector<char>& allowed, int stride) {
  ThinnedDrive thinned;
  Problem& p = thinned.problem;
  p.transponder_ids = whole.transponder_ids;
  p.height_difference = whole.height_difference;
  p.fixed = whole.fixed;
  p.known = whole.known;
  p.prior_weight = whole.prior_weight;
  p.drive_names = whole.drive_names;
  p.flagged_by_unit = whole.flagged_by_unit;
  const auto usable = [&](int k) {
    int count = 0;
    for (int o = whole.cycle_begin[k]; o < whole.cycle_begin[k + 1]; ++o) {
      count += allowed[o] != 0 ? 1 : 0;
    }
    return count;
  };
  p.cycle_begin.push_back(0);
  for (int first = 0; first < whole.num_cycles(); first += stride) {
    const int end = std::min(first + stride, whole.num_cycles());
    int chosen = first;
    int chosen_count = usable(first);
    for (int k = first + 1; k < end; ++k) {
      const int count = usable(k);
      if (count > chosen_count) {
        chosen = k;
        chosen_count = count;
      }
    }
    const int index = p.num_cycles();
    thinned.cycle.push_back(chosen);
    p.cycle_ids.push_back(whole.cycle_ids[chosen]);
    p.cycle_time.push_back(whole.cycle_time[chosen]);
    if (!whole.cycle_drive.empty()) {
      p.cycle_drive.push_back(whole.cycle_drive[chosen]);
    }
    for (int o = whole.cycle_begin[chosen]; o < whole.cycle_begin[chosen + 1]; ++o) {
      p.obs.push_back(whole.obs[o]);
      p.obs_cycle.push_back(index);
      p.multipath.push_back(whole.multipath.empty() ? 0 : whole.multipath[o]);
      thinned.allowed.push_back(allowed[o]);
    }
    p.cycle_begin.push_back(p.num_obs());
  }
  return thinned;
}

// The start proper: grown on `problem` as it is, then aligned.
StartResult start_and_align(const Problem& problem, const std::vector<char>& obs_allowed,
                            const StartOptions& options, State* state, BlockCachePtr* cache) {
  state->resize(problem);
  Grower grower(problem, obs_allowed, options, state);
  StartResult result = grower.run(options.attempt, cache);
  if (!result.ok) {
    return result;
  }
  const State unaligned = *state;
  result.alignment = align_to_known_coordinates(problem, state, options.fit_scale);
  // Each choice of sides of the undecided known transponders, aligned in
  // turn; the one the known coordinates fit best is kept.
  constexpr std::size_t kMaxUndecidedKnown = 4;
  const std::size_t undecided = std::min(result.known_side_alternatives.size(), kMaxUndecidedKnown);
  for (unsigned choice = 1; choice < (1u << undecided); ++choice) {
    State trial = unaligned;
    for (std::size_t i = 0; i < undecided; ++i) {
      if (((choice >> i) & 1u) != 0) {
        const auto& [t, point] = result.known_side_alternatives[i];
        trial.transponder[t] = point;
      }
    }
    const Alignment alignment = align_to_known_coordinates(problem, &trial, options.fit_scale);
    if (alignment.rms_m < result.alignment.rms_m) {
      result.alignment = alignment;
      *state = std::move(trial);
    }
  }
  if (!std::isfinite(result.alignment.rms_m)) {
    std::string missing;
    for (int t = 0; t < problem.num_transponders(); ++t) {
      if ((problem.fixed[t][0] || problem.fixed[t][1]) && state->transponder_active[t] == 0) {
        missing += (missing.empty() ? "" : ", ") + std::to_string(problem.transponder_ids[t]);
      }
    }
    result.ok = false;
    result.message =
        "the drive does not locate enough of the transponders with known "
        "coordinates to fix the frame (not located: " +
        missing + ")";
  }
  return result;
}

}  // namespace

StartResult compute_start_values(const Problem& problem, const std::vector<char>& obs_allowed,
                                 const StartOptions& options, State* state, BlockCachePtr* cache) {
  const int stride = start_cycle_stride(problem.num_cycles(), problem.num_transponders(),
                                        options.max_start_cycles);
  if (stride <= 1) {
    return start_and_align(problem, obs_allowed, options, state, cache);
  }
  const ThinnedDrive thinned = thin_drive(problem, obs_allowed, stride);
  State thinned_state;
  StartResult result =
      start_and_align(thinned.problem, thinned.allowed, options, &thinned_state, cache);
  result.start_stride = stride;
  state->resize(problem);
  state->transponder = thinned_state.transponder;
  state->transponder_active = thinned_state.transponder_active;
  for (std::size_t j = 0; j < thinned.cycle.size(); ++j) {
    state->position[thinned.cycle[j]] = thinned_state.position[j];
    state->position_active[thinned.cycle[j]] = thinned_state.position_active[j];
  }
  if (!result.ok) {
    return result;
  }
  const double sigma = options.range_sigma_m;
  result.placed_cycles =
      locate_missing_positions(problem, obs_allowed, sigma, state, true, options.threads);
  result.placed_transponders =
      locate_transponders_from_positions(problem, obs_allowed, sigma, state);
  if (result.placed_transponders > 0) {
    result.placed_cycles +=
        locate_missing_positions(problem, obs_allowed, sigma, state, true, options.threads);
  }
  result.transponders_located = static_cast<int>(
      std::count(state->transponder_active.begin(), state->transponder_active.end(), 1));
  result.cycles_located =
      static_cast<int>(std::count(state->position_active.begin(), state->position_active.end(), 1));
  return result;
}

}  // namespace lprcal::internal
