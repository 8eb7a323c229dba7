#include "range_calibration.h"

#include <Eigen/Dense>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <limits>
#include <string>
#include <utility>
#include <vector>

namespace lprcal::internal {

Problem corrected_problem(const Problem& raw, const RangeCalibration& calibration) {
  Problem problem = raw;
  for (int o = 0; o < problem.num_obs(); ++o) {
    Observation& obs = problem.obs[o];
    obs.range_m = (obs.range_m - calibration.offset_m[raw.offset_slot(o)]) / calibration.scale;
  }
  return problem;
}

namespace {

// The antenna's motion about cycle k: velocity, acceleration and jerk of a
// cubic in time through k and the located cycles within kWindow seconds (up
// to kSide each side), by tricube-weighted least squares; a position far off
// the curve (a cycle placed where its reflections fit) is left out and the
// curve fitted again. A straight line through three neighbours each side, the
// model before, misses the turns: on loop seed 4 with every effect the survey
// came out at 8.7 mm rms where the same drive with its ranges moved along the
// true motion gives 6.4 mm (docs/solver.md, "Ranges polled during the cycle").
struct LocalMotion {
  bool fitted = false;
  Vec2 velocity = Vec2::Zero();
  Vec2 acceleration = Vec2::Zero();
  Vec2 jerk = Vec2::Zero();
};

LocalMotion fit_local_motion(const Problem& problem, const State& state, int k) {
  constexpr int kDegree = 3;
  constexpr int kSide = 8;           // located neighbours each side
  constexpr double kWindow = 2.0;    // seconds each side
  constexpr double kMinLimit = 0.1;  // metres: the rejection never cuts into the noise
  constexpr int kRounds = 4;
  constexpr int kMinPoints = kDegree + 3;  // the curve and two to spare
  constexpr int kTerms = kDegree + 1;
  using Basis = Eigen::Matrix<double, kTerms, 1>;
  LocalMotion motion;
  const double t0 = problem.cycle_time[k];
  std::vector<double> times;
  std::vector<Vec2> points;
  auto add = [&](int j, const Vec2& position) {
    times.push_back(problem.cycle_time[j] - t0);
    points.push_back(position);
  };
  add(k, state.position[k]);
  visit_neighbours(
      problem, k, kSide, kWindow,
      [&state](int j) { return state.position_active[j] != 0 ? &state.position[j] : nullptr; },
      add);
  const int count = static_cast<int>(times.size());
  double reach = 0.0;
  for (double t : times) {
    reach = std::max(reach, std::abs(t));
  }
  if (count < kMinPoints || !(reach > 0.0)) {
    return motion;
  }
  // Tricube weights: the near neighbours decide the turn, the far ones only
  // steady it; the farthest is kept just inside the window, with a weight.
  reach *= 1.05;
  std::vector<double> weight(count);
  for (int i = 0; i < count; ++i) {
    const double u = 1.0 - std::pow(std::abs(times[i]) / reach, 3);
    weight[i] = u * u * u;
  }
  auto basis_at = [](double t) { return Basis(1.0, t, t * t, t * t * t); };
  std::vector<char> keep(count, 1);
  std::vector<double> misfit(count, 0.0);
  Eigen::Matrix<double, kTerms, 2> coefficients = Eigen::Matrix<double, kTerms, 2>::Zero();
  for (int round = 0; round < kRounds; ++round) {
    Eigen::Matrix<double, kTerms, kTerms> normal = Eigen::Matrix<double, kTerms, kTerms>::Zero();
    Eigen::Matrix<double, kTerms, 2> right = Eigen::Matrix<double, kTerms, 2>::Zero();
    int kept = 0;
    for (int i = 0; i < count; ++i) {
      if (keep[i] != 0) {
        const Basis b = basis_at(times[i]);
        normal += weight[i] * b * b.transpose();
        right += weight[i] * b * points[i].transpose();
        ++kept;
      }
    }
    if (kept < kMinPoints) {
      return motion;
    }
    const Eigen::LDLT<Eigen::Matrix<double, kTerms, kTerms>> factor(normal);
    if (factor.info() != Eigen::Success || !(factor.rcond() > 1e-12)) {
      return motion;
    }
    coefficients = factor.solve(right);
    std::vector<double> kept_misfits;
    for (int i = 0; i < count; ++i) {
      const Basis b = basis_at(times[i]);
      misfit[i] = (points[i] - (coefficients.transpose() * b)).norm();
      if (keep[i] != 0) {
        kept_misfits.push_back(misfit[i]);
      }
    }
    std::nth_element(kept_misfits.begin(), kept_misfits.begin() + kept_misfits.size() / 2,
                     kept_misfits.end());
    const double limit = std::max(4.0 * 1.4826 * kept_misfits[kept_misfits.size() / 2], kMinLimit);
    std::vector<char> next(count);
    for (int i = 0; i < count; ++i) {
      next[i] = misfit[i] <= limit ? 1 : 0;
    }
    if (next == keep || std::count(next.begin(), next.end(), 1) < kMinPoints) {
      break;
    }
    keep = std::move(next);
  }
  motion.fitted = true;
  motion.velocity = coefficients.row(1).transpose();
  motion.acceleration = coefficients.row(2).transpose();
  motion.jerk = coefficients.row(3).transpose();
  return motion;
}

}  // namespace

Problem motion_corrected_problem(const Problem& measured, const Problem& aligned,
                                 const Drive& drive, const State& state) {
  Problem problem = aligned;
  const int cycles = measured.num_cycles();
  for (int k = 0; k < cycles; ++k) {
    if (state.position_active[k] == 0 || !std::isfinite(measured.cycle_time[k])) {
      continue;
    }
    const double t0 = measured.cycle_time[k];
    const LocalMotion motion = fit_local_motion(measured, state, k);
    if (!motion.fitted) {
      continue;
    }
    for (int o = measured.cycle_begin[k]; o < measured.cycle_begin[k + 1]; ++o) {
      Observation& obs = problem.obs[o];
      const double time = drive.ranges[static_cast<std::size_t>(obs.drive_index)].time_s;
      if (state.transponder_active[obs.transponder] == 0 || !std::isfinite(time)) {
        continue;
      }
      const double dt = time - t0;
      if (dt == 0.0) {
        continue;
      }
      const Vec2 there = state.position[k] + dt * motion.velocity + dt * dt * motion.acceleration +
                         dt * dt * dt * motion.jerk;
      const double dz = measured.height_difference[obs.transponder];
      const double moved =
          std::sqrt((state.transponder[obs.transponder] - there).squaredNorm() + dz * dz) -
          predicted_range(measured, state, obs, k);
      obs.range_m = measured.obs[o].range_m - moved;
    }
  }
  return problem;
}

namespace {

// Where each unknown sits in the reduced vector.
struct Layout {
  std::vector<int> coordinate;  // 2 per transponder, -1: not estimated
  std::vector<int> offset;      // per offset slot (Problem::offset_slot), -1: none estimated
  int scale = -1;
  int size = 0;
  // Per offset unknown: the slots it is the offset of, and its scope for the report.
  std::vector<std::vector<int>> offset_slots;
  std::vector<std::string> offset_scope;
};

Layout make_layout(const Problem& problem, const Site& site, const State& state,
                   const std::vector<char>& used_by, const std::vector<char>& used_by_drive) {
  Layout layout;
  const int p = problem.num_transponders();
  layout.coordinate.assign(2 * p, -1);
  const int drives = problem.num_drives();
  layout.offset.assign(static_cast<std::size_t>(drives) * p, -1);
  for (int t = 0; t < p; ++t) {
    if (state.transponder_active[t] == 0) {
      continue;
    }
    for (int c = 0; c < 2; ++c) {
      // A prior coordinate is an unknown with its prior residual (add_prior_terms),
      // as in the per-cycle solve: held exactly, it would be left out of the
      // covariance and its error would go into the offset and scale.
      if (!problem.fixed[t][c] || problem.has_prior(t, c)) {
        layout.coordinate[2 * t + c] = layout.size++;
      }
    }
  }
  auto add_offset = [&](std::vector<int> slots, std::string scope) {
    const int index = layout.size++;
    for (int slot : slots) {
      layout.offset[slot] = index;
    }
    layout.offset_slots.push_back(std::move(slots));
    layout.offset_scope.push_back(std::move(scope));
  };
  if (site.range_offset == RangeOffsetModel::kGlobal) {
    std::vector<int> slots(layout.offset.size());
    for (std::size_t slot = 0; slot < slots.size(); ++slot) {
      slots[slot] = static_cast<int>(slot);
    }
    add_offset(std::move(slots), "all transponders");
  } else if (site.range_offset == RangeOffsetModel::kPerTransponder) {
    for (int t = 0; t < p; ++t) {
      if (state.transponder_active[t] != 0 && used_by[t] != 0) {
        std::vector<int> slots;
        for (int d = 0; d < drives; ++d) {
          slots.push_back(d * p + t);
        }
        add_offset(std::move(slots), "transponder " + std::to_string(problem.transponder_ids[t]));
      }
    }
  } else if (site.range_offset == RangeOffsetModel::kPerDrive) {
    for (int d = 0; d < drives; ++d) {
      if (used_by_drive[d] == 0) {
        continue;
      }
      std::vector<int> slots;
      for (int t = 0; t < p; ++t) {
        slots.push_back(d * p + t);
      }
      add_offset(std::move(slots),
                 drives == 1 ? std::string("all transponders") : "drive " + problem.drive_names[d]);
    }
  }
  if (site.range_scale) {
    layout.scale = layout.size++;
  }
  return layout;
}

struct Linearized {
  Eigen::MatrixXd reduced;  // Schur complement over the positions
  Eigen::VectorXd rhs;      // -(g_x - E C^-1 g_B)
  std::vector<Mat2> position_inverse;
  std::vector<Vec2> position_gradient;
  // Per cycle: the reduced indices it touches and their coupling E (rows) with its position.
  std::vector<std::vector<int>> touched;
  std::vector<Eigen::MatrixXd> coupling;
  double cost = 0.0;
};

// The prior residuals w (x - x_prior) of the estimated prior coordinates, in
// metres of range (Problem::prior_weight): Gaussian, not robust, as in
// prior_cost (objectives.cc). Adds their cost and, where given, their
// gradient and information on the reduced unknowns.
double add_prior_terms(const Problem& problem, const Layout& layout, const State& state,
                       Eigen::VectorXd* gradient, Eigen::MatrixXd* information) {
  double cost = 0.0;
  for (int t = 0; t < problem.num_transponders(); ++t) {
    for (int c = 0; c < 2; ++c) {
      const int index = layout.coordinate[2 * t + c];
      if (index < 0 || !problem.has_prior(t, c)) {
        continue;
      }
      const double w = problem.prior_weight[t][c];
      const double e = w * (state.transponder[t](c) - problem.known[t](c));
      cost += 0.5 * e * e;
      if (gradient != nullptr) {
        (*gradient)(index) += w * e;
        (*information)(index, index) += w * w;
      }
    }
  }
  return cost;
}

bool used(const Problem& problem, const State& state, const std::vector<char>& allowed, int o,
          int k) {
  return allowed[o] != 0 && state.position_active[k] != 0 &&
         state.transponder_active[problem.obs[o].transponder] != 0;
}

// The transponders and the drives with at least one used range.
void mark_used(const Problem& raw, const State& state, const std::vector<char>& allowed,
               std::vector<char>* used_by, std::vector<char>* used_by_drive) {
  used_by->assign(raw.num_transponders(), 0);
  used_by_drive->assign(raw.num_drives(), 0);
  for (int k = 0; k < raw.num_cycles(); ++k) {
    for (int o = raw.cycle_begin[k]; o < raw.cycle_begin[k + 1]; ++o) {
      if (used(raw, state, allowed, o, k)) {
        (*used_by)[raw.obs[o].transponder] = 1;
        (*used_by_drive)[raw.drive_of_cycle(k)] = 1;
      }
    }
  }
}

double total_cost(const Problem& raw, const Layout& layout, const State& state,
                  const RangeCalibration& calibration, const std::vector<char>& allowed,
                  const RobustLoss& loss) {
  double cost = add_prior_terms(raw, layout, state, nullptr, nullptr);
  for (int k = 0; k < raw.num_cycles(); ++k) {
    for (int o = raw.cycle_begin[k]; o < raw.cycle_begin[k + 1]; ++o) {
      if (!used(raw, state, allowed, o, k)) {
        continue;
      }
      const Observation& obs = raw.obs[o];
      const double e = calibration.scale * predicted_range(raw, state, obs, k) +
                       calibration.offset_m[raw.offset_slot(o)] - obs.range_m;
      cost += 0.5 * loss.rho(e * e);
    }
  }
  return cost;
}

// Linearises at (state, calibration) and eliminates the positions; `lambda`
// damps every diagonal entry by lambda * max(entry, 1e-6).
bool linearize(const Problem& raw, const Layout& layout, const State& state,
               const RangeCalibration& calibration, const std::vector<char>& allowed,
               const RobustLoss& loss, double lambda, Linearized* out) {
  const int n = layout.size;
  out->reduced = Eigen::MatrixXd::Zero(n, n);
  Eigen::VectorXd gradient = Eigen::VectorXd::Zero(n);
  out->position_inverse.assign(raw.num_cycles(), Mat2::Zero());
  out->position_gradient.assign(raw.num_cycles(), Vec2::Zero());
  out->touched.assign(raw.num_cycles(), {});
  out->coupling.assign(raw.num_cycles(), Eigen::MatrixXd());
  out->cost = 0.0;
  std::vector<int> slot(n, -1);
  std::vector<Eigen::MatrixXd> schur_terms;
  for (int k = 0; k < raw.num_cycles(); ++k) {
    if (state.position_active[k] == 0) {
      continue;
    }
    std::vector<int>& touched = out->touched[k];
    Mat2 c = Mat2::Zero();
    Vec2 gb = Vec2::Zero();
    // Entries of E: (reduced index, d2/dx dB).
    std::vector<std::pair<int, Vec2>> entries;
    for (int o = raw.cycle_begin[k]; o < raw.cycle_begin[k + 1]; ++o) {
      if (!used(raw, state, allowed, o, k)) {
        continue;
      }
      const Observation& obs = raw.obs[o];
      const int t = obs.transponder;
      const double rho = predicted_range(raw, state, obs, k);
      const Vec2 u = (state.transponder[t] - state.position[k]) / std::max(rho, 1e-9);
      const int offset_slot = raw.offset_slot(o);
      const double e = calibration.scale * rho + calibration.offset_m[offset_slot] - obs.range_m;
      const double w = loss.weight(e * e);
      out->cost += 0.5 * loss.rho(e * e);
      const Vec2 jb = -calibration.scale * u;
      c += w * jb * jb.transpose();
      gb += w * jb * e;
      // The reduced unknowns of this range and their derivatives.
      int index[4];
      double jacobian[4];
      int count = 0;
      for (int axis = 0; axis < 2; ++axis) {
        if (layout.coordinate[2 * t + axis] >= 0) {
          index[count] = layout.coordinate[2 * t + axis];
          jacobian[count++] = calibration.scale * u(axis);
        }
      }
      if (layout.offset[offset_slot] >= 0) {
        index[count] = layout.offset[offset_slot];
        jacobian[count++] = 1.0;
      }
      if (layout.scale >= 0) {
        index[count] = layout.scale;
        jacobian[count++] = rho;
      }
      for (int a = 0; a < count; ++a) {
        gradient(index[a]) += w * jacobian[a] * e;
        for (int b = 0; b < count; ++b) {
          out->reduced(index[a], index[b]) += w * jacobian[a] * jacobian[b];
        }
        entries.push_back({index[a], w * jacobian[a] * jb});
      }
    }
    for (int axis = 0; axis < 2; ++axis) {
      c(axis, axis) += lambda * std::max(c(axis, axis), 1e-6);
    }
    const double determinant = c.determinant();
    if (!(determinant > 1e-18)) {
      return false;
    }
    const Mat2 inverse = c.inverse();
    out->position_inverse[k] = inverse;
    out->position_gradient[k] = gb;
    for (const auto& [index, value] : entries) {
      if (slot[index] < 0) {
        slot[index] = static_cast<int>(touched.size());
        touched.push_back(index);
      }
    }
    Eigen::MatrixXd e_k = Eigen::MatrixXd::Zero(static_cast<int>(touched.size()), 2);
    for (const auto& [index, value] : entries) {
      e_k.row(slot[index]) += value.transpose();
    }
    const Eigen::MatrixXd e_cinv = e_k * inverse;
    const Eigen::MatrixXd update = e_cinv * e_k.transpose();
    const Eigen::VectorXd rhs_update = e_cinv * gb;
    for (std::size_t a = 0; a < touched.size(); ++a) {
      gradient(touched[a]) -= rhs_update(static_cast<int>(a));
      for (std::size_t b = 0; b < touched.size(); ++b) {
        out->reduced(touched[a], touched[b]) -= update(static_cast<int>(a), static_cast<int>(b));
      }
    }
    out->coupling[k] = std::move(e_k);
    for (int index : touched) {
      slot[index] = -1;
    }
  }
  // The priors touch no position: they join after the elimination.
  out->cost += add_prior_terms(raw, layout, state, &gradient, &out->reduced);
  // The damping of the reduced unknowns is added after the elimination, on
  // the diagonal of the undamped information (Marquardt's scaling).
  out->rhs = -gradient;
  return true;
}

void apply_step(const Problem& raw, const Layout& layout, const Linearized& system,
                const Eigen::VectorXd& dx, State* state, RangeCalibration* calibration) {
  for (int t = 0; t < raw.num_transponders(); ++t) {
    for (int axis = 0; axis < 2; ++axis) {
      if (layout.coordinate[2 * t + axis] >= 0) {
        state->transponder[t](axis) += dx(layout.coordinate[2 * t + axis]);
      }
    }
  }
  for (const std::vector<int>& slots : layout.offset_slots) {
    const double step = dx(layout.offset[slots.front()]);
    for (int slot : slots) {
      calibration->offset_m[slot] += step;
    }
  }
  if (layout.scale >= 0) {
    calibration->scale += dx(layout.scale);
  }
  for (int k = 0; k < raw.num_cycles(); ++k) {
    if (state->position_active[k] == 0) {
      continue;
    }
    const std::vector<int>& touched = system.touched[k];
    Eigen::VectorXd local(static_cast<int>(touched.size()));
    for (std::size_t a = 0; a < touched.size(); ++a) {
      local(static_cast<int>(a)) = dx(touched[a]);
    }
    const Vec2 coupled =
        touched.empty() ? Vec2::Zero() : Vec2(system.coupling[k].transpose() * local);
    state->position[k] += system.position_inverse[k] * (-system.position_gradient[k] - coupled);
  }
}

}  // namespace

std::vector<std::array<double, 2>> freed_known_coordinate_sigmas(
    const Problem& raw, const Site& site, const std::vector<char>& allowed, const State& state,
    const RangeCalibration& calibration) {
  std::vector<std::array<double, 2>> sigmas(
      raw.num_transponders(),
      {std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::quiet_NaN()});
  std::vector<char> used_by;
  std::vector<char> used_by_drive;
  mark_used(raw, state, allowed, &used_by, &used_by_drive);
  Problem freed = raw;
  for (int t = 0; t < raw.num_transponders(); ++t) {
    for (int axis = 0; axis < 2; ++axis) {
      if (state.transponder_active[t] == 0 || !raw.fixed[t][axis] || raw.has_prior(t, axis)) {
        continue;
      }
      freed.fixed[t][axis] = false;
      const Layout layout = make_layout(freed, site, state, used_by, used_by_drive);
      freed.fixed[t][axis] = true;
      const int index = layout.coordinate[2 * t + axis];
      Linearized system;
      double sigma = std::numeric_limits<double>::infinity();
      if (index >= 0 && linearize(freed, layout, state, calibration, allowed,
                                  RobustLoss{Loss::kNone, 1.0}, 0.0, &system)) {
        // One factorisation and one column of the inverse, not an eigen
        // decomposition per known value: the reduced system of a port is
        // 1 200 unknowns. A pivot below 1e-12 of the largest is singular.
        const Eigen::LDLT<Eigen::MatrixXd> ldlt(system.reduced);
        const Eigen::VectorXd pivots = ldlt.vectorD();
        if (ldlt.info() == Eigen::Success && pivots.minCoeff() > 1e-12 * pivots.maxCoeff()) {
          const Eigen::VectorXd column = ldlt.solve(Eigen::VectorXd::Unit(layout.size, index));
          sigma = site.range_sigma_m * std::sqrt(std::max(column(index), 0.0));
        }
      }
      sigmas[t][axis] = sigma;
    }
  }
  return sigmas;
}

RangeCalibrationEstimate estimate_range_calibration(const Problem& raw, const Site& site,
                                                    const std::vector<char>& allowed,
                                                    const RobustLoss& loss, State* state,
                                                    RangeCalibration* calibration) {
  RangeCalibrationEstimate estimate;
  std::vector<char> used_by;
  std::vector<char> used_by_drive;
  mark_used(raw, *state, allowed, &used_by, &used_by_drive);
  const Layout layout = make_layout(raw, site, *state, used_by, used_by_drive);
  const int n = layout.size;

  double lambda = 1e-6;
  Linearized system;
  if (!linearize(raw, layout, *state, *calibration, allowed, loss, 0.0, &system)) {
    estimate.message = "a position of the drive has no information";
    return estimate;
  }
  double cost = system.cost;
  constexpr int kMaxIterations = 50;
  for (int iteration = 0; iteration < kMaxIterations; ++iteration) {
    estimate.iterations = iteration + 1;
    if (!linearize(raw, layout, *state, *calibration, allowed, loss, lambda, &system)) {
      lambda *= 10.0;
      continue;
    }
    Eigen::MatrixXd damped = system.reduced;
    for (int i = 0; i < n; ++i) {
      damped(i, i) += lambda * std::max(damped(i, i), 1e-6);
    }
    const Eigen::LDLT<Eigen::MatrixXd> ldlt(damped);
    const Eigen::VectorXd dx = ldlt.solve(system.rhs);
    if (ldlt.info() != Eigen::Success || !dx.allFinite()) {
      lambda *= 10.0;
      continue;
    }
    State trial = *state;
    RangeCalibration trial_calibration = *calibration;
    apply_step(raw, layout, system, dx, &trial, &trial_calibration);
    const double trial_cost = total_cost(raw, layout, trial, trial_calibration, allowed, loss);
    if (std::isfinite(trial_cost) && trial_cost <= cost) {
      const double decrease = cost - trial_cost;
      *state = std::move(trial);
      *calibration = std::move(trial_calibration);
      cost = trial_cost;
      lambda = std::max(lambda * 0.3, 1e-9);
      if (decrease <= 1e-12 * std::max(cost, 1e-30)) {
        break;
      }
    } else {
      lambda *= 10.0;
      if (lambda > 1e8) {
        break;
      }
    }
  }

  // Covariance from the undamped information of the plain least-squares
  // residuals (as fill_results does for the transponders).
  if (!linearize(raw, layout, *state, *calibration, allowed, RobustLoss{Loss::kNone, 1.0}, 0.0,
                 &system)) {
    estimate.message = "a position of the drive has no information";
    return estimate;
  }
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eigen(system.reduced);
  const double largest = eigen.eigenvalues().maxCoeff();
  const double smallest = eigen.eigenvalues().minCoeff();
  const auto field_of = [&](int index) {
    return index == layout.scale ? std::string("calibration.range_scale")
                                 : std::string("calibration.range_offset");
  };
  if (!(smallest > 1e-12 * largest)) {
    // Name the calibration unknown the weakest direction leans on most.
    const Eigen::VectorXd weakest = eigen.eigenvectors().col(0);
    int worst = -1;
    double share = 0.0;
    for (int i = 0; i < n; ++i) {
      const bool is_calibration =
          i == layout.scale ||
          std::find(layout.offset.begin(), layout.offset.end(), i) != layout.offset.end();
      if (is_calibration && std::abs(weakest(i)) > share) {
        share = std::abs(weakest(i));
        worst = i;
      }
    }
    estimate.field = worst >= 0 ? field_of(worst) : "calibration";
    estimate.message =
        "the drive cannot observe the range " +
        std::string(worst == layout.scale ? "scale" : "offset") +
        " together with the transponder coordinates (information matrix singular, condition " +
        std::to_string(largest / std::max(smallest, 1e-300)) +
        "): drive a richer track or remove it from [calibration]";
    return estimate;
  }
  const Eigen::MatrixXd covariance = eigen.eigenvectors() *
                                     eigen.eigenvalues().cwiseInverse().asDiagonal() *
                                     eigen.eigenvectors().transpose();
  const double sigma = site.range_sigma_m;
  // A calibration unknown this uncertain is not observed, whatever the matrix's condition.
  constexpr double kMaxOffsetSigma = 0.5;  // metres
  constexpr double kMaxScaleSigma = 0.01;  // 1 %
  auto add = [&](const std::string& name, const std::string& scope, int index, double value,
                 const char* unit, double limit) {
    const double s = sigma * std::sqrt(std::max(covariance(index, index), 0.0));
    if (!(s <= limit) && estimate.message.empty()) {
      char detail[240];
      std::snprintf(detail, sizeof detail,
                    "the drive cannot observe the %s of %s: its 1-sigma uncertainty would be "
                    "%.3g%s%s (limit %.3g%s%s); drive a richer track or remove it from "
                    "[calibration]",
                    name.c_str(), scope.c_str(), s, *unit != '\0' ? " " : "", unit, limit,
                    *unit != '\0' ? " " : "", unit);
      estimate.message = detail;
      estimate.field = field_of(index);
    }
    estimate.results.push_back({name, scope, value, s, unit});
  };
  for (std::size_t j = 0; j < layout.offset_slots.size(); ++j) {
    const int slot = layout.offset_slots[j].front();
    add("range offset", layout.offset_scope[j], layout.offset[slot], calibration->offset_m[slot],
        "m", kMaxOffsetSigma);
  }
  if (layout.scale >= 0) {
    add("range scale", "all transponders", layout.scale, calibration->scale, "", kMaxScaleSigma);
  }
  if (!estimate.message.empty()) {
    estimate.results.clear();
    return estimate;
  }
  estimate.transponder_covariance.assign(raw.num_transponders(), Mat2::Zero());
  for (int t = 0; t < raw.num_transponders(); ++t) {
    for (int a = 0; a < 2; ++a) {
      for (int b = 0; b < 2; ++b) {
        const int i = layout.coordinate[2 * t + a];
        const int j = layout.coordinate[2 * t + b];
        if (i >= 0 && j >= 0) {
          estimate.transponder_covariance[t](a, b) = covariance(i, j);
        }
      }
    }
  }
  estimate.ok = true;
  return estimate;
}

}  // namespace lprcal::internal
