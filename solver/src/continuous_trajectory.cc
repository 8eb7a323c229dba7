// The continuous-time survey (lprcal/trajectory.h): the antenna path as a
// chain of knots, each range predicted from the path interpolated at its own
// time, odometry or a motion prior between neighbouring knots, range scale and
// offset as optional unknowns, solved by sparse Levenberg-Marquardt with a
// Cauchy loss on the ranges. The normal matrix is banded (neighbouring knots)
// plus a few dense columns (transponders, corrections), which a sparse
// Cholesky with fill-reducing ordering factors in linear time.

#include "continuous_trajectory.h"

#include <Eigen/Dense>
#include <Eigen/SparseCholesky>
#include <Eigen/SparseCore>
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <map>
#include <numbers>
#include <string>
#include <vector>

#include "ambiguity.h"
#include "lprcal/error.h"
#include "lprcal/solve.h"
#include "lprcal/trajectory.h"
#include "second_place.h"
#include "uncertainty.h"

namespace lprcal {

std::string TrajectoryOptions::validate() const {
  auto non_negative = [](double v) { return std::isfinite(v) && v >= 0.0; };
  auto positive = [](double v) { return std::isfinite(v) && v > 0.0; };
  if (!non_negative(knot_spacing_s)) {
    return "knot_spacing_s: must be >= 0 (0: chosen from the data)";
  }
  if (!positive(odometry_distance_sigma_m) || !non_negative(odometry_distance_sigma_fraction)) {
    return "odometry_distance_sigma_m: must be > 0, and the fraction >= 0";
  }
  if (!positive(odometry_heading_sigma_rad) || !non_negative(odometry_heading_sigma_per_m)) {
    return "odometry_heading_sigma_rad: must be > 0, and the per-metre part >= 0";
  }
  if (!positive(acceleration_sigma)) {
    return "acceleration_sigma: must be a positive number";
  }
  return "";
}

namespace internal {
namespace {

using Vec2 = Eigen::Vector2d;
using Mat2 = Eigen::Matrix2d;
using SparseMatrix = Eigen::SparseMatrix<double>;
using Triplet = Eigen::Triplet<double>;

double seconds_since(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

double median(std::vector<double> values) {
  if (values.empty()) {
    return 0.0;
  }
  const auto middle = values.begin() + static_cast<std::ptrdiff_t>(values.size() / 2);
  std::nth_element(values.begin(), middle, values.end());
  return *middle;
}

Mat2 rotation(double angle) {
  Mat2 r;
  r << std::cos(angle), -std::sin(angle), std::sin(angle), std::cos(angle);
  return r;
}

// Relative motion between two knots in the frame of the first, composed from
// the odometry steps between them. A step moves along the mean of its start
// and end heading (the usual model of wheel encoders).
struct Relative {
  Vec2 translation = Vec2::Zero();
  double heading_change = 0.0;
  double distance = 0.0;
};

struct RangeObs {
  int drive_index = 0;
  int transponder = 0;  // dense
  double range_m = 0.0;
  double dz = 0.0;
  int knot = 0;  // interval [knot, knot + 1]
  double u = 0.0;
  bool allowed = true;
};

struct Model {
  std::vector<int> ids;                    // dense transponder -> id
  std::vector<std::array<bool, 2>> fixed;  // held coordinates (known or frame gauge)
  std::vector<Vec2> held;                  // values of held coordinates
  std::vector<char> known_fully;           // fully known from the site file
  // Per coordinate: the sigma of a prior (Site::priors) on it, 0: none. Its
  // value is in `held`; held like a known coordinate for the start, an
  // unknown with the residual (x - held) / sigma in the solve.
  std::vector<std::array<double, 2>> prior_sigma;
  std::vector<int> prior_row;  // index into Site::priors, -1: none
  std::vector<double> knot_time;
  std::vector<Relative> odometry;  // per interval; empty: motion prior
  bool with_heading = false;
  std::vector<RangeObs> obs;
  bool estimate_scale = false;
  RangeOffsetModel offset_model = RangeOffsetModel::kNone;
  double sigma = 0.03;
  double loss_scale = 0.09;
  TrajectoryOptions options;

  int knot_dof() const { return with_heading ? 3 : 2; }
  int num_knots() const { return static_cast<int>(knot_time.size()); }
  int num_offsets() const {
    switch (offset_model) {
      case RangeOffsetModel::kNone:
        return 0;
      case RangeOffsetModel::kGlobal:
      case RangeOffsetModel::kPerDrive:  // a continuous-time solve has one drive
        return 1;
      case RangeOffsetModel::kPerTransponder:
        return static_cast<int>(ids.size());
    }
    return 0;
  }
};

// Unknowns: knot states, free transponder coordinates, corrections.
struct Values {
  std::vector<Vec2> position;
  std::vector<double> heading;
  std::vector<Vec2> transponder;
  double scale = 1.0;
  std::vector<double> offset;
};

struct Layout {
  std::vector<std::array<int, 2>> transponder_column;  // -1: held
  int scale_column = -1;
  std::vector<int> offset_column;
  int size = 0;

  static Layout of(const Model& model) {
    Layout layout;
    int column = model.num_knots() * model.knot_dof();
    layout.transponder_column.resize(model.ids.size());
    for (std::size_t t = 0; t < model.ids.size(); ++t) {
      for (int c = 0; c < 2; ++c) {
        layout.transponder_column[t][c] = model.fixed[t][c] ? -1 : column++;
      }
    }
    if (model.estimate_scale) {
      layout.scale_column = column++;
    }
    for (int i = 0; i < model.num_offsets(); ++i) {
      layout.offset_column.push_back(column++);
    }
    layout.size = column;
    return layout;
  }
};

int offset_index(const Model& model, int transponder) {
  return model.offset_model == RangeOffsetModel::kPerTransponder ? transponder : 0;
}

Vec2 interpolated(const Values& values, const RangeObs& o) {
  return (1.0 - o.u) * values.position[o.knot] + o.u * values.position[o.knot + 1];
}

// Measured minus predicted range, metres.
double range_error(const Model& model, const Values& values, const RangeObs& o) {
  const Vec2 d = values.transponder[o.transponder] - interpolated(values, o);
  const double rho = std::sqrt(d.squaredNorm() + o.dz * o.dz);
  double predicted = values.scale * rho;
  if (!values.offset.empty()) {
    predicted += values.offset[offset_index(model, o.transponder)];
  }
  return o.range_m - predicted;
}

double cauchy(double e, double c) {
  return c * c * std::log1p((e / c) * (e / c));
}

// Linearised system: whitened residuals r and Jacobian J (rows weighted by
// the square root of the robust weight), so the normal matrix is J'J.
struct Linearization {
  std::vector<Triplet> jacobian;
  std::vector<double> residual;
  double cost = 0.0;
};

class Builder {
 public:
  Builder(const Model& model, const Layout& layout) : model_(model), layout_(layout) {}

  double cost(const Values& values) const { return evaluate(values, nullptr); }
  double linearize(const Values& values, Linearization* out) const { return evaluate(values, out); }

 private:
  int knot_column(int k, int c) const { return k * model_.knot_dof() + c; }

  double evaluate(const Values& values, Linearization* out) const {
    double cost = 0.0;
    int row = 0;
    auto add = [&](int column, double value) {
      if (out != nullptr && column >= 0 && value != 0.0) {
        out->jacobian.emplace_back(row, column, value);
      }
    };
    auto finish_row = [&](double r) {
      if (out != nullptr) {
        out->residual.push_back(r);
      }
      ++row;
    };
    if (out != nullptr) {
      out->jacobian.clear();
      out->residual.clear();
    }
    for (const RangeObs& o : model_.obs) {
      if (!o.allowed) {
        continue;
      }
      const Vec2 p = interpolated(values, o);
      const Vec2 d = values.transponder[o.transponder] - p;
      const double rho = std::sqrt(d.squaredNorm() + o.dz * o.dz);
      const double e = range_error(model_, values, o);  // measured - predicted
      const double c = model_.loss_scale;
      cost += cauchy(e, c) / (model_.sigma * model_.sigma);
      if (out == nullptr) {
        continue;
      }
      // IRLS: weight of the Cauchy loss at this residual.
      const double w = 1.0 / (1.0 + (e / c) * (e / c));
      const double f = std::sqrt(w) / model_.sigma;
      // r = f * (predicted - measured); d predicted / d transponder = scale * d / rho.
      const Vec2 g = rho > 0.0 ? Vec2(values.scale * d / rho) : Vec2::Zero();
      for (int a = 0; a < 2; ++a) {
        add(layout_.transponder_column[o.transponder][a], f * g(a));
        add(knot_column(o.knot, a), -f * g(a) * (1.0 - o.u));
        add(knot_column(o.knot + 1, a), -f * g(a) * o.u);
      }
      add(layout_.scale_column, f * rho);
      if (!layout_.offset_column.empty()) {
        add(layout_.offset_column[offset_index(model_, o.transponder)], f);
      }
      finish_row(-f * e);
    }
    // Priors: Gaussian, not robust (as in the per-cycle solve), so a wrong
    // prior pulls visibly instead of sliding into the loss's tail.
    for (std::size_t t = 0; t < model_.ids.size(); ++t) {
      for (int a = 0; a < 2; ++a) {
        const int column = layout_.transponder_column[t][a];
        const double s = model_.prior_sigma[t][a];
        if (column < 0 || !(s > 0.0)) {
          continue;
        }
        const double r = (values.transponder[t](a) - model_.held[t](a)) / s;
        cost += r * r;
        if (out != nullptr) {
          add(column, 1.0 / s);
          finish_row(r);
        }
      }
    }
    if (!model_.odometry.empty()) {
      for (int k = 0; k + 1 < model_.num_knots(); ++k) {
        const Relative& rel = model_.odometry[k];
        const double sd = model_.options.odometry_distance_sigma_m +
                          model_.options.odometry_distance_sigma_fraction * rel.distance;
        const double sh = model_.options.odometry_heading_sigma_rad +
                          model_.options.odometry_heading_sigma_per_m * rel.distance;
        const double th = values.heading[k];
        const Mat2 rt = rotation(th).transpose();
        Mat2 drt;  // d R(th)' / d th
        drt << -std::sin(th), std::cos(th), -std::cos(th), -std::sin(th);
        const Vec2 delta = values.position[k + 1] - values.position[k];
        const Vec2 e = rt * delta - rel.translation;
        const Vec2 de_dth = drt * delta;
        for (int a = 0; a < 2; ++a) {
          cost += (e(a) / sd) * (e(a) / sd);
          if (out != nullptr) {
            for (int b = 0; b < 2; ++b) {
              add(knot_column(k + 1, b), rt(a, b) / sd);
              add(knot_column(k, b), -rt(a, b) / sd);
            }
            add(knot_column(k, 2), de_dth(a) / sd);
            finish_row(e(a) / sd);
          }
        }
        const double eh = std::remainder(
            values.heading[k + 1] - values.heading[k] - rel.heading_change, 2.0 * std::numbers::pi);
        cost += (eh / sh) * (eh / sh);
        if (out != nullptr) {
          add(knot_column(k + 1, 2), 1.0 / sh);
          add(knot_column(k, 2), -1.0 / sh);
          finish_row(eh / sh);
        }
      }
    } else {
      // White-noise acceleration: the change of mean velocity between
      // neighbouring intervals has variance q^2 * (mean interval).
      const double q = model_.options.acceleration_sigma;
      for (int k = 1; k + 1 < model_.num_knots(); ++k) {
        const double dt0 = model_.knot_time[k] - model_.knot_time[k - 1];
        const double dt1 = model_.knot_time[k + 1] - model_.knot_time[k];
        const double s = q * std::sqrt(0.5 * (dt0 + dt1));
        const Vec2 e = (values.position[k + 1] - values.position[k]) / dt1 -
                       (values.position[k] - values.position[k - 1]) / dt0;
        for (int a = 0; a < 2; ++a) {
          cost += (e(a) / s) * (e(a) / s);
          if (out != nullptr) {
            add(knot_column(k + 1, a), 1.0 / (dt1 * s));
            add(knot_column(k, a), -(1.0 / dt1 + 1.0 / dt0) / s);
            add(knot_column(k - 1, a), 1.0 / (dt0 * s));
            finish_row(e(a) / s);
          }
        }
      }
    }
    if (out != nullptr) {
      out->cost = cost;
    }
    return cost;
  }

  const Model& model_;
  const Layout& layout_;
};

void apply_step(const Model& model, const Layout& layout, const Eigen::VectorXd& step,
                Values* values) {
  const int dof = model.knot_dof();
  for (int k = 0; k < model.num_knots(); ++k) {
    values->position[k] += step.segment<2>(k * dof);
    if (model.with_heading) {
      values->heading[k] += step(k * dof + 2);
    }
  }
  for (std::size_t t = 0; t < model.ids.size(); ++t) {
    for (int c = 0; c < 2; ++c) {
      if (layout.transponder_column[t][c] >= 0) {
        values->transponder[t](c) += step(layout.transponder_column[t][c]);
      }
    }
  }
  if (layout.scale_column >= 0) {
    values->scale += step(layout.scale_column);
  }
  for (std::size_t i = 0; i < layout.offset_column.size(); ++i) {
    values->offset[i] += step(layout.offset_column[i]);
  }
}

// Norm of the unknowns, for the relative step test.
double norm_of(const Values& values) {
  double sum = values.scale * values.scale;
  for (const Vec2& p : values.position) {
    sum += p.squaredNorm();
  }
  for (const Vec2& t : values.transponder) {
    sum += t.squaredNorm();
  }
  for (const double h : values.heading) {
    sum += h * h;
  }
  for (const double o : values.offset) {
    sum += o * o;
  }
  return std::sqrt(sum);
}

struct LmOutcome {
  TerminationType termination = TerminationType::kNoConvergence;
  std::string message;
  int iterations = 0;
  double initial_cost = 0.0;
  double final_cost = 0.0;
};

SparseMatrix normal_matrix(const Linearization& lin, int rows, int columns) {
  SparseMatrix j(rows, columns);
  j.setFromTriplets(lin.jacobian.begin(), lin.jacobian.end());
  return SparseMatrix(j.transpose() * j);
}

LmOutcome levenberg_marquardt(const Model& model, const Layout& layout, const SolveOptions& options,
                              Values* values) {
  const Builder builder(model, layout);
  LmOutcome outcome;
  Linearization lin;
  double cost = builder.linearize(*values, &lin);
  outcome.initial_cost = cost;
  double lambda = 1e-4;
  Eigen::SimplicialLDLT<SparseMatrix> solver;
  bool pattern_analyzed = false;
  for (int iteration = 0; iteration < options.max_iterations; ++iteration) {
    outcome.iterations = iteration + 1;
    const int rows = static_cast<int>(lin.residual.size());
    SparseMatrix j(rows, layout.size);
    j.setFromTriplets(lin.jacobian.begin(), lin.jacobian.end());
    const Eigen::Map<const Eigen::VectorXd> r(lin.residual.data(), rows);
    const Eigen::VectorXd gradient = j.transpose() * r;
    SparseMatrix h = j.transpose() * j;
    const Eigen::VectorXd diagonal = h.diagonal();
    bool accepted = false;
    for (int attempt = 0; attempt < 12 && !accepted; ++attempt) {
      SparseMatrix damped = h;
      for (int i = 0; i < layout.size; ++i) {
        damped.coeffRef(i, i) += lambda * std::max(diagonal(i), 1e-9);
      }
      if (!pattern_analyzed) {
        solver.analyzePattern(damped);
        pattern_analyzed = true;
      }
      solver.factorize(damped);
      if (solver.info() != Eigen::Success) {
        lambda *= 10.0;
        continue;
      }
      const Eigen::VectorXd step = -solver.solve(gradient);
      if (!step.allFinite()) {
        lambda *= 10.0;
        continue;
      }
      Values trial = *values;
      apply_step(model, layout, step, &trial);
      const double trial_cost = builder.cost(trial);
      if (std::isfinite(trial_cost) && trial_cost <= cost) {
        const double decrease = cost - trial_cost;
        *values = trial;
        const bool small_step = step.norm() <= options.parameter_tolerance *
                                                   (norm_of(*values) + options.parameter_tolerance);
        const bool small_decrease = decrease <= options.function_tolerance * cost + 1e-12;
        cost = builder.linearize(*values, &lin);
        lambda = std::max(lambda / 3.0, 1e-9);
        accepted = true;
        if (small_step || small_decrease) {
          outcome.termination = TerminationType::kConvergence;
          outcome.message = small_step ? "step below the parameter tolerance"
                                       : "cost decrease below the function tolerance";
          outcome.final_cost = cost;
          return outcome;
        }
      } else {
        lambda *= 10.0;
      }
    }
    if (!accepted) {
      // No damping finds a decrease: the gradient vanishes to rounding.
      outcome.termination = TerminationType::kConvergence;
      outcome.message = "no further decrease of the cost";
      outcome.final_cost = cost;
      return outcome;
    }
  }
  outcome.final_cost = cost;
  outcome.message = "iteration limit reached";
  return outcome;
}

// Least-squares point of one transponder from positions and ranges (scale 1,
// no offset): the linear solution of |p - t|^2 = r^2 - dz^2, then robust
// Gauss-Newton. Returns false when the positions do not determine it.
bool multilaterate(const std::vector<Vec2>& points, const std::vector<double>& ranges, double dz,
                   double loss_scale, Vec2* result) {
  const int n = static_cast<int>(points.size());
  if (n < 3) {
    return false;
  }
  Eigen::MatrixXd a(n, 3);
  Eigen::VectorXd b(n);
  for (int i = 0; i < n; ++i) {
    a(i, 0) = 2.0 * points[i].x();
    a(i, 1) = 2.0 * points[i].y();
    a(i, 2) = -1.0;
    b(i) = points[i].squaredNorm() - std::max(ranges[i] * ranges[i] - dz * dz, 0.0);
  }
  const Eigen::Vector3d x = a.colPivHouseholderQr().solve(b);
  if (!x.allFinite()) {
    return false;
  }
  Vec2 t = x.head<2>();
  for (int iteration = 0; iteration < 50; ++iteration) {
    Mat2 h = Mat2::Zero();
    Vec2 g = Vec2::Zero();
    for (int i = 0; i < n; ++i) {
      const Vec2 d = t - points[i];
      const double rho = std::sqrt(d.squaredNorm() + dz * dz);
      if (rho <= 0.0) {
        continue;
      }
      const double e = rho - ranges[i];
      const double w = 1.0 / (1.0 + (e / loss_scale) * (e / loss_scale));
      const Vec2 j = d / rho;
      h += w * j * j.transpose();
      g += w * j * e;
    }
    Eigen::SelfAdjointEigenSolver<Mat2> eigen(h);
    if (eigen.eigenvalues()(0) <= 1e-9 * std::max(eigen.eigenvalues()(1), 1e-12)) {
      return false;
    }
    Vec2 step;
    if (!solve_spd(h, -g, &step)) {
      return false;
    }
    t += step;
    if (step.norm() < 1e-6) {
      break;
    }
  }
  *result = t;
  return t.allFinite();
}

}  // namespace

bool use_continuous_solver(const Drive& drive, const Odometry* odometry) {
  return !drive.has_cycle || odometry != nullptr;
}

namespace {

std::string name_of(const std::string& source, const char* fallback) {
  return source.empty() ? std::string(fallback) : source;
}

// Knot times. With odometry, knots sit on odometry instants (at least
// `spacing` apart) so that no step is split; otherwise they are spaced evenly.
std::vector<double> choose_knots(const std::vector<double>& candidate_times, double begin,
                                 double end, double spacing) {
  std::vector<double> knots;
  if (!candidate_times.empty()) {
    for (const double t : candidate_times) {
      if (knots.empty() || t - knots.back() >= spacing * (1.0 - 1e-9)) {
        knots.push_back(t);
      }
    }
    if (knots.back() != candidate_times.back()) {
      knots.push_back(candidate_times.back());
    }
    return knots;
  }
  const int intervals = std::max(1, static_cast<int>(std::ceil((end - begin) / spacing)));
  for (int i = 0; i <= intervals; ++i) {
    knots.push_back(begin + (end - begin) * i / intervals);
  }
  return knots;
}

// Frame of a survey without known coordinates: transponder `gauge[0]` at the
// origin, `gauge[1]` on +x; where the handedness is free, `gauge[2]` at y > 0.
void move_to_stated_frame(const std::array<int, 3>& gauge, bool mirror_allowed, Values* values) {
  const Vec2 origin = values->transponder[gauge[0]];
  const Vec2 axis = values->transponder[gauge[1]] - origin;
  const double angle = std::atan2(axis.y(), axis.x());
  const Mat2 r = rotation(-angle);
  auto move = [&](const Vec2& p) -> Vec2 { return r * (p - origin); };
  for (Vec2& p : values->position) {
    p = move(p);
  }
  for (Vec2& t : values->transponder) {
    t = move(t);
  }
  for (double& h : values->heading) {
    h -= angle;
  }
  if (mirror_allowed && values->transponder[gauge[2]].y() < 0.0) {
    for (Vec2& p : values->position) {
      p.y() = -p.y();
    }
    for (Vec2& t : values->transponder) {
      t.y() = -t.y();
    }
    for (double& h : values->heading) {
      h = -h;
    }
  }
}

// Iterations of the refinement that screens each freed prior.
constexpr int kPriorScreenIterations = 4;

// A prior the ranges contradict (a transponder moved since the earlier
// survey) is held by its tight sigma and bends the path to it. Freed one at
// a time from the solution, each prior coordinate is placed by the ranges
// alone; one that lands more than max(tolerance, 10 sigma) from its prior is
// named with its table's file, line and field, as the per-cycle solve does.
void check_priors(const Model& model, const Layout& layout, const Site& site,
                  const SolveOptions& options, const Values& solved) {
  const double limit = std::max(site.tolerance_m, 10.0 * model.sigma);
  SolveOptions screen_options = options;
  screen_options.max_iterations = std::min(options.max_iterations, kPriorScreenIterations);
  // Over every range, with the robust loss: the residual test has thrown out
  // the ranges of a transponder held 1 m off, and without them the freed
  // coordinate would stay where it is held.
  Model freed = model;
  for (RangeObs& o : freed.obs) {
    o.allowed = true;
  }
  int worst_t = -1;
  int worst_c = 0;
  double worst_by = 0.0;
  for (std::size_t t = 0; t < model.ids.size(); ++t) {
    for (int c = 0; c < 2; ++c) {
      if (layout.transponder_column[t][c] < 0 || !(model.prior_sigma[t][c] > 0.0)) {
        continue;
      }
      freed.prior_sigma[t][c] = 0.0;
      Values values = solved;
      LmOutcome lm = levenberg_marquardt(freed, layout, screen_options, &values);
      // Unconverged within half the limit: refined on, so a borderline move is judged converged.
      if (lm.termination == TerminationType::kNoConvergence &&
          std::abs(values.transponder[t](c) - model.held[t](c)) > 0.5 * limit) {
        lm = levenberg_marquardt(freed, layout, options, &values);
      }
      freed.prior_sigma[t][c] = model.prior_sigma[t][c];
      if (lm.termination == TerminationType::kFailure || !values.transponder[t].allFinite()) {
        continue;
      }
      const double by = values.transponder[t](c) - model.held[t](c);
      if (std::abs(by) > limit && std::abs(by) > std::abs(worst_by)) {
        worst_t = static_cast<int>(t);
        worst_c = c;
        worst_by = by;
      }
    }
  }
  if (worst_t < 0) {
    return;
  }
  const TransponderPrior& prior = site.priors[static_cast<std::size_t>(model.prior_row[worst_t])];
  const char* axis = worst_c == 0 ? "x" : "y";
  char detail[320];
  std::snprintf(detail, sizeof detail,
                "transponder %d: the ranges put %s at %.3f m, %.3f m from the prior %.3f m (limit "
                "%.3f m): a wrong or moved transponder since the earlier survey",
                model.ids[worst_t], axis, model.held[worst_t](worst_c) + worst_by, worst_by,
                model.held[worst_t](worst_c), limit);
  throw InputError(name_of(prior.source, "prior"), prior.source_line, std::string(axis) + "_m",
                   detail);
}

// The antenna position of a range, interpolated at its instant, with the
// range corrections taken out so that the anchor carries a geometric range.
Anchor geometric_anchor(const Model& model, const Values& values, const RangeObs& o) {
  double range = o.range_m;
  if (!values.offset.empty()) {
    range -= values.offset[offset_index(model, o.transponder)];
  }
  range /= values.scale;
  return Anchor{interpolated(values, o), range, o.dz};
}

// The anchors of each transponder's used ranges, for the mirror test.
std::vector<TransponderGeometry> geometry_of(const Model& model, const Values& values) {
  std::vector<TransponderGeometry> geometry(model.ids.size());
  for (std::size_t t = 0; t < model.ids.size(); ++t) {
    geometry[t].solved = values.transponder[t];
    geometry[t].fixed = model.fixed[t];
    geometry[t].known = model.held[t];
  }
  for (const RangeObs& o : model.obs) {
    if (o.allowed) {
      geometry[o.transponder].anchors.push_back(geometric_anchor(model, values, o));
    }
  }
  return geometry;
}

// Transponders with a second place of which one of the two places is within
// `tolerance_m` of one of another's two (its solved place or its second).
std::vector<char> swapped_pairs(const std::vector<SecondPlace>& places, const Values& values,
                                double tolerance_m) {
  std::vector<char> swapped(places.size(), 0);
  for (std::size_t t = 0; t < places.size(); ++t) {
    for (std::size_t u = 0; u < places.size() && places[t].found; ++u) {
      if (u == t || !places[u].found) {
        continue;
      }
      for (const Vec2& a : {values.transponder[t], places[t].point}) {
        for (const Vec2& b : {values.transponder[u], places[u].point}) {
          if ((a - b).norm() <= tolerance_m) {
            swapped[t] = 1;
          }
        }
      }
    }
  }
  return swapped;
}

// Each transponder's ranges in time order with the residual test's verdict.
std::vector<TransponderRanges> ranges_of(const Model& model, const Values& values) {
  std::vector<TransponderRanges> ranges(model.ids.size());
  for (const RangeObs& o : model.obs) {
    ranges[o.transponder].anchors.push_back(geometric_anchor(model, values, o));
    ranges[o.transponder].rejected.push_back(o.allowed ? 0 : 1);
  }
  return ranges;
}

// Where each transponder's rejected ranges agree on a second place of their
// own (second_place.h); none for a fully known one or one not placed.
std::vector<SecondPlace> second_places_of(const Model& model, const Values& values,
                                          const std::vector<TransponderRanges>& ranges,
                                          const std::vector<char>& placed, const Site& site,
                                          double limit_m) {
  std::vector<SecondPlace> places(model.ids.size());
  for (std::size_t t = 0; t < model.ids.size(); ++t) {
    if (placed[t] != 0 && model.known_fully[t] == 0) {
      places[t] = find_second_place(ranges[t], values.transponder[t], site.range_sigma_m, limit_m,
                                    site.tolerance_m);
    }
  }
  return places;
}

// Iterations of the joint refinement from a mirror image: one the drive
// decides is far worse within a few, one it does not converges as fast as
// the solve did (as in the per-cycle solve).
constexpr int kMirrorRefinementIterations = 15;

// The knot chain bends to the transponder: the mirror image is judged after
// refining the whole path with it, over the ranges the solve kept.
RefinementFrom refinement_from(const Model& model, const Layout& layout,
                               const SolveOptions& options, const Values& solved) {
  SolveOptions mirror_options = options;
  mirror_options.max_iterations = std::min(options.max_iterations, kMirrorRefinementIterations);
  return [&model, &layout, mirror_options, &solved](int t, Vec2* position) {
    Values values = solved;
    if (t >= 0) {
      values.transponder[static_cast<std::size_t>(t)] = *position;
    }
    const LmOutcome lm = levenberg_marquardt(model, layout, mirror_options, &values);
    if (t >= 0) {
      *position = values.transponder[static_cast<std::size_t>(t)];
    }
    // The cost is in units of sigma^2 and not halved: 1/2 sum rho(e^2) in m^2.
    return lm.termination == TerminationType::kFailure
               ? kNotGiven
               : 0.5 * model.sigma * model.sigma * lm.final_cost;
  };
}

// Known transponders whose side the frame fit chooses (2^n fits).
constexpr std::size_t kMaxOpenSidesInFrameFit = 8;

// The mirror image of a transponder's start about the straight line of the
// dead-reckoned positions that ranged it, re-fitted there, where it fits the
// ranges as well as the start by the rule of the mirror test (at the start's
// own residual variance: the dead-reckoned path is metres off); NaN where the
// path decides the side.
Vec2 mirror_in_start(const std::vector<Vec2>& points, const std::vector<double>& ranges, double dz,
                     const Vec2& start) {
  std::vector<Anchor> anchors;
  anchors.reserve(points.size());
  double squares = 0.0;
  for (std::size_t i = 0; i < points.size(); ++i) {
    anchors.push_back(Anchor{points[i], ranges[i], dz});
    const double e = std::sqrt((start - points[i]).squaredNorm() + dz * dz) - ranges[i];
    squares += e * e;
  }
  const double variance = std::max(squares / static_cast<double>(points.size()), 1e-6);
  const MirrorTest test =
      test_mirror_with_anchors(anchors, start, {false, false}, Vec2::Zero(), variance, 1.0);
  if (!test.tested || !test.distinct || !mirror_fits_alike(test.cost_difference, anchors.size())) {
    return Vec2::Constant(kNotGiven);
  }
  return test.alternative;
}

struct RigidFit {
  double angle = 0.0;
  Vec2 shift = Vec2::Zero();
  double misfit = 0.0;  // sum of squared misfits of the known coordinates, m^2
};

// The rotation and shift taking the start values onto the known
// coordinates: a similarity by linear least squares, normalised to a
// rotation.
RigidFit fit_to_known(const Model& model, const std::vector<char>& placed,
                      const std::vector<Vec2>& starts) {
  std::vector<double> b;
  std::vector<Eigen::RowVector4d> rows;
  for (std::size_t t = 0; t < starts.size(); ++t) {
    // A transponder the start did not locate has no start value to fit
    // (a short drive with priors on transponders it barely ranges: their
    // zeros turned the fit and left the path 77 m off).
    if (placed[t] == 0) {
      continue;
    }
    const Vec2 s = starts[t];
    // x' = c*x - s*y + tx ; y' = s*x + c*y + ty
    if (model.fixed[t][0]) {
      rows.push_back(Eigen::RowVector4d(s.x(), -s.y(), 1.0, 0.0));
      b.push_back(model.held[t].x());
    }
    if (model.fixed[t][1]) {
      rows.push_back(Eigen::RowVector4d(s.y(), s.x(), 0.0, 1.0));
      b.push_back(model.held[t].y());
    }
  }
  Eigen::MatrixXd a(static_cast<int>(rows.size()), 4);
  Eigen::VectorXd bv(static_cast<int>(rows.size()));
  for (std::size_t i = 0; i < rows.size(); ++i) {
    a.row(static_cast<int>(i)) = rows[i];
    bv(static_cast<int>(i)) = b[i];
  }
  const Eigen::Vector4d x = a.colPivHouseholderQr().solve(bv);
  RigidFit fit;
  fit.angle = std::atan2(x(1), x(0));
  fit.shift = Vec2(x(2), x(3));
  // The misfit of the rotation itself: a start on the wrong side shows as a
  // similarity far from a unit scale.
  const double c = std::cos(fit.angle);
  const double s = std::sin(fit.angle);
  double sum[2] = {0.0, 0.0};
  int count[2] = {0, 0};
  for (std::size_t i = 0; i < rows.size(); ++i) {
    const int axis = rows[i](2) != 0.0 ? 0 : 1;
    sum[axis] += b[i] - (c * rows[i](0) + s * rows[i](1));
    ++count[axis];
  }
  for (std::size_t i = 0; i < rows.size(); ++i) {
    const int axis = rows[i](2) != 0.0 ? 0 : 1;
    const double e = c * rows[i](0) + s * rows[i](1) + sum[axis] / count[axis] - b[i];
    fit.misfit += e * e;
  }
  return fit;
}

}  // namespace

// Start values of a drive without odometry: its ranges gathered into short
// time bins that act as cycles, solved by the per-cycle pipeline; the knots
// are then spaced evenly and placed on the binned path. The site's known
// coordinates fix the frame (a free frame needs odometry).
void binned_start(const Drive& drive, const Site& site, const SolveOptions& options,
                  const std::vector<double>& gaps, Model* model, Values* values,
                  std::vector<Vec2>* transponders) {
  const std::string drive_name = name_of(drive.source, "drive");
  // A bin holds about as many ranges as a polling cycle of a few transponders.
  constexpr double kRangesPerBin = 5.0;
  constexpr double kStartSigmaM = 0.25;
  const double gap = std::max(median(gaps), 1e-6);
  const double bin = kRangesPerBin * gap;
  Drive binned;
  binned.source = drive.source;
  binned.has_time = true;
  binned.has_level = drive.has_level;
  binned.has_error_code = drive.has_error_code;
  binned.has_cycle = true;
  const double t0 = drive.ranges.front().time_s;
  std::map<std::pair<std::int64_t, int>, int> seen;
  for (const RangeMeasurement& r : drive.ranges) {
    RangeMeasurement m = r;
    m.cycle = static_cast<std::int64_t>(std::floor((r.time_s - t0) / bin));
    // A bin of one cycle: the first range of each transponder; the time of a
    // cycle is its first range's.
    if (!seen.try_emplace({m.cycle, m.transponder}, 1).second) {
      continue;
    }
    binned.ranges.push_back(m);
  }
  // The antenna moves within a bin, so its ranges disagree by more than their
  // noise; the per-cycle start is told so.
  Site start_site = site;
  start_site.range_sigma_m = std::max(site.range_sigma_m, kStartSigmaM);
  const Survey start = solve_per_cycle(binned, start_site, options, {}, false);
  if (!start.summary.usable()) {
    throw InputError(drive_name, 0, "time_s",
                     "no start values for the asynchronous drive: its ranges gathered in bins of " +
                         std::to_string(bin) + " s do not solve per cycle (" +
                         start.summary.message + "); give --odometry");
  }
  transponders->assign(model->ids.size(), Vec2::Constant(kNotGiven));
  for (const TransponderResult& row : start.transponders) {
    const auto it = std::lower_bound(model->ids.begin(), model->ids.end(), row.id);
    if (it != model->ids.end() && *it == row.id && std::isfinite(row.x_m)) {
      (*transponders)[static_cast<std::size_t>(it - model->ids.begin())] = Vec2(row.x_m, row.y_m);
    }
  }
  // Bin centres of the located cycles, and the speed along them.
  std::vector<double> times;
  std::vector<Vec2> points;
  for (const PositionResult& p : start.trajectory) {
    if (p.located) {
      times.push_back(t0 + (static_cast<double>(p.cycle) + 0.5) * bin);
      points.emplace_back(p.x_m, p.y_m);
    }
  }
  if (times.size() < 2) {
    throw InputError(drive_name, 0, "time_s",
                     "no start values for the asynchronous drive: too few bins located");
  }
  std::vector<double> speeds;
  for (std::size_t i = 1; i < times.size(); ++i) {
    speeds.push_back((points[i] - points[i - 1]).norm() / (times[i] - times[i - 1]));
  }
  double spacing = model->options.knot_spacing_s;
  if (spacing == 0.0) {
    // A quarter metre of travel between knots, but at least two ranges each.
    const double speed = median(speeds);
    spacing = speed > 0.0 ? 0.25 / speed : bin;
    spacing = std::max(spacing, 2.0 * gap);
  }
  model->knot_time =
      choose_knots({}, drive.ranges.front().time_s, drive.ranges.back().time_s, spacing);
  model->with_heading = false;
  values->position.clear();
  for (const double t : model->knot_time) {
    const auto it = std::lower_bound(times.begin(), times.end(), t);
    if (it == times.begin()) {
      values->position.push_back(points.front());
    } else if (it == times.end()) {
      values->position.push_back(points.back());
    } else {
      const auto i = static_cast<std::size_t>(it - times.begin());
      const double u = (t - times[i - 1]) / (times[i] - times[i - 1]);
      values->position.push_back((1.0 - u) * points[i - 1] + u * points[i]);
    }
  }
  values->heading.assign(model->knot_time.size(), 0.0);
}

Survey solve_continuous(const Drive& drive, const Site& site, const Odometry* odometry,
                        const SolveOptions& options, const ProgressCallback& progress) {
  const auto started = std::chrono::steady_clock::now();
  const std::string drive_name = name_of(drive.source, "drive");
  const std::string site_name = name_of(site.source, "site");
  const TrajectoryOptions& topt = options.trajectory;
  if (const std::string invalid = topt.validate(); !invalid.empty()) {
    throw InputError("options", 0, invalid.substr(0, invalid.find(':')),
                     invalid.substr(invalid.find(':') + 2));
  }
  if (!drive.has_time) {
    throw InputError(drive_name, 0, "time_s",
                     "a drive solved in continuous time (asynchronous or with odometry) needs "
                     "the time_s column");
  }
  auto report = [&](const char* stage, double fraction) {
    if (progress) {
      progress(stage, fraction);
    }
  };
  report("start values", 0.0);

  Model model;
  model.sigma = site.range_sigma_m;
  model.loss_scale = options.loss_scale_sigmas * site.range_sigma_m;
  model.estimate_scale = site.range_scale;
  // One drive: its own offset is the global one.
  model.offset_model = site.range_offset == RangeOffsetModel::kPerDrive ? RangeOffsetModel::kGlobal
                                                                        : site.range_offset;
  model.options = topt;

  // Transponders of the drive, dense by id.
  std::map<int, int> dense;
  for (const RangeMeasurement& r : drive.ranges) {
    if (!std::isfinite(r.time_s)) {
      throw InputError(drive_name, r.source_line, "time_s",
                       "missing value: every range of a continuous-time solve needs its time");
    }
    dense.try_emplace(r.transponder, 0);
  }
  for (auto& [id, index] : dense) {
    index = static_cast<int>(model.ids.size());
    model.ids.push_back(id);
  }
  const int num_t = static_cast<int>(model.ids.size());
  for (const TransponderSpec& spec : site.transponders) {
    if (dense.count(spec.id) == 0) {
      throw InputError(
          site_name, spec.source_line, "transponder.id",
          "transponder " + std::to_string(spec.id) + " is not in the drive " + drive_name);
    }
  }
  model.fixed.assign(num_t, {false, false});
  model.held.assign(num_t, Vec2::Zero());
  model.known_fully.assign(num_t, 0);
  int known_x = 0;
  int known_y = 0;
  int known_transponders = 0;
  for (int t = 0; t < num_t; ++t) {
    if (const TransponderSpec* spec = site.find(model.ids[t])) {
      if (spec->x_m) {
        model.fixed[t][0] = true;
        model.held[t].x() = *spec->x_m;
        ++known_x;
      }
      if (spec->y_m) {
        model.fixed[t][1] = true;
        model.held[t].y() = *spec->y_m;
        ++known_y;
      }
      known_transponders += (spec->x_m || spec->y_m) ? 1 : 0;
      model.known_fully[t] = (spec->x_m && spec->y_m) ? 1 : 0;
    }
  }
  // A prior fills the axes the site file leaves free and counts as known for
  // the frame and the start values; a sigma of 0 is held exactly.
  model.prior_sigma.assign(num_t, {0.0, 0.0});
  model.prior_row.assign(num_t, -1);
  for (std::size_t i = 0; i < site.priors.size(); ++i) {
    const TransponderPrior& prior = site.priors[i];
    const auto it = dense.find(prior.id);
    if (it == dense.end()) {
      continue;  // not in the drive: nothing to re-estimate
    }
    const int t = it->second;
    const bool had_known = model.fixed[t][0] || model.fixed[t][1];
    const double value[2] = {prior.x_m, prior.y_m};
    const double sigma[2] = {prior.sigma_x_m, prior.sigma_y_m};
    for (int c = 0; c < 2; ++c) {
      if (model.fixed[t][c]) {
        continue;
      }
      if (!std::isfinite(value[c]) || !(sigma[c] >= 0.0) || !std::isfinite(sigma[c])) {
        throw InputError(name_of(prior.source, "prior"), prior.source_line, c == 0 ? "x_m" : "y_m",
                         "a prior needs a finite position and a sigma >= 0 m");
      }
      model.fixed[t][c] = true;
      model.held[t](c) = value[c];
      model.prior_sigma[t][c] = sigma[c];
      model.prior_row[t] = static_cast<int>(i);
      ++(c == 0 ? known_x : known_y);
    }
    known_transponders += !had_known && model.prior_row[t] >= 0 ? 1 : 0;
    model.known_fully[t] = model.fixed[t][0] && model.fixed[t][1] &&
                                   !(model.prior_sigma[t][0] > 0.0) &&
                                   !(model.prior_sigma[t][1] > 0.0)
                               ? 1
                               : 0;
  }
  const bool free_frame = known_x == 0 && known_y == 0;
  if (!free_frame && !(known_x >= 2 && known_y >= 2 && known_transponders >= 3)) {
    throw InputError(site_name, 0, "transponder",
                     "too few known coordinates to fix the frame: x is known on " +
                         std::to_string(known_x) + " and y on " + std::to_string(known_y) +
                         "; give x on two, y on two, three transponders in all, or none at all "
                         "for a free frame (docs/solver.md)");
  }
  if (free_frame && num_t < 3) {
    throw InputError(
        drive_name, 0, "transponder",
        "a free frame needs three transponders in the drive, found " + std::to_string(num_t));
  }
  const bool use_odometry = odometry != nullptr && topt.odometry_residuals;
  if (free_frame && model.estimate_scale && !use_odometry) {
    throw InputError(site_name, 0, "range_scale",
                     "a range scale cannot be observed in a free frame without odometry (the "
                     "whole site scales with it): give odometry or known coordinates");
  }
  if (odometry == nullptr && free_frame) {
    throw InputError(site_name, 0, "transponder",
                     "an asynchronous drive without odometry needs known coordinates for its "
                     "start values: give them, or --odometry");
  }
  std::vector<double> gaps;
  {
    std::vector<double> times;
    for (const RangeMeasurement& r : drive.ranges) {
      if (r.error_code == 0) {
        times.push_back(r.time_s);
      }
    }
    std::sort(times.begin(), times.end());
    for (std::size_t i = 1; i < times.size(); ++i) {
      gaps.push_back(times[i] - times[i - 1]);
    }
  }
  Values values;
  // Transponders the start could not place (no odometry: the binned start
  // left them unlocated); they stay out of the solve.
  std::vector<char> placed(num_t, 1);
  std::vector<Vec2> binned_transponders;
  // Knots on the odometry instants.
  if (odometry != nullptr) {
    const std::vector<OdometryStep>& steps = odometry->steps;
    if (steps.size() < 2) {
      throw InputError(odometry->source, 0, "", "odometry needs at least two rows");
    }
    std::vector<double> odometry_times;
    std::vector<double> odometry_gaps;
    double travelled = 0.0;
    for (std::size_t i = 0; i < steps.size(); ++i) {
      odometry_times.push_back(steps[i].time_s);
      if (i > 0) {
        odometry_gaps.push_back(steps[i].time_s - steps[i - 1].time_s);
        travelled += steps[i].distance_m;
      }
    }
    const double duration = steps.back().time_s - steps.front().time_s;
    const double mean_speed = duration > 0.0 ? travelled / duration : 0.0;
    double spacing = topt.knot_spacing_s;
    if (spacing == 0.0) {
      // One knot per range on average, but no knot interval longer than half a
      // metre of travel, and no finer than the odometry itself.
      spacing = median(gaps);
      if (mean_speed > 0.0) {
        spacing = std::min(spacing, 0.5 / mean_speed);
      }
      spacing = std::max(spacing, median(odometry_gaps));
    }
    model.knot_time = choose_knots(odometry_times, 0.0, 0.0, spacing);
    model.with_heading = true;
    const int num_k = model.num_knots();

    // Odometry composed per knot interval; dead reckoning for the start.
    values.position.assign(num_k, Vec2::Zero());
    values.heading.assign(num_k, 0.0);
    {
      model.odometry.assign(num_k - 1, Relative{});
      Vec2 p = Vec2::Zero();
      double heading = 0.0;
      int k = 0;
      Vec2 knot_p = p;
      double knot_heading = heading;
      for (std::size_t i = 1; i < steps.size(); ++i) {
        const OdometryStep& s = steps[i];
        const double mid = heading + 0.5 * s.heading_change_rad;
        p += s.distance_m * Vec2(std::cos(mid), std::sin(mid));
        heading += s.heading_change_rad;
        Relative& rel = model.odometry[k];
        rel.distance += s.distance_m;
        if (s.time_s >= model.knot_time[k + 1]) {
          rel.translation = rotation(knot_heading).transpose() * (p - knot_p);
          rel.heading_change = heading - knot_heading;
          ++k;
          values.position[k] = p;
          values.heading[k] = heading;
          knot_p = p;
          knot_heading = heading;
          if (k + 1 >= num_k) {
            break;
          }
        }
      }
    }
  } else {
    binned_start(drive, site, options, gaps, &model, &values, &binned_transponders);
    for (int t = 0; t < num_t; ++t) {
      placed[t] = binned_transponders[t].allFinite() ? 1 : 0;
    }
  }
  const int num_k = model.num_knots();
  if (!use_odometry) {
    model.odometry.clear();  // the motion prior takes its place
    model.with_heading = false;
  }

  // Ranges onto knot intervals.
  std::vector<int> used_count(num_t, 0);
  std::vector<int> rejected_count(num_t, 0);
  std::vector<RangeUse> use(drive.ranges.size(), RangeUse::kNotLocated);
  for (std::size_t i = 0; i < drive.ranges.size(); ++i) {
    const RangeMeasurement& r = drive.ranges[i];
    const int t = dense[r.transponder];
    if (r.error_code != 0) {
      use[i] = RangeUse::kUnitError;
      continue;
    }
    if (placed[t] == 0 || r.time_s < model.knot_time.front() || r.time_s > model.knot_time.back()) {
      continue;  // outside the odometry: no position to predict it from
    }
    const auto it = std::upper_bound(model.knot_time.begin(), model.knot_time.end(), r.time_s);
    int k = static_cast<int>(it - model.knot_time.begin()) - 1;
    k = std::clamp(k, 0, num_k - 2);
    RangeObs o;
    o.drive_index = static_cast<int>(i);
    o.transponder = t;
    o.range_m = r.range_m;
    o.dz = site.height_of(r.transponder) - site.antenna_height_m;
    o.knot = k;
    o.u = (r.time_s - model.knot_time[k]) / (model.knot_time[k + 1] - model.knot_time[k]);
    model.obs.push_back(o);
  }

  // Start values of the transponders from the dead-reckoned path.
  values.transponder.assign(num_t, Vec2::Zero());
  values.offset.assign(model.num_offsets(), 0.0);
  std::vector<Vec2> start_mirror(num_t, Vec2::Constant(kNotGiven));
  {
    std::vector<std::vector<Vec2>> points(num_t);
    std::vector<std::vector<double>> ranges(num_t);
    for (const RangeObs& o : model.obs) {
      points[o.transponder].push_back(interpolated(values, o));
      ranges[o.transponder].push_back(o.range_m);
    }
    for (int t = 0; t < num_t; ++t) {
      const double dz = site.height_of(model.ids[t]) - site.antenna_height_m;
      if (odometry == nullptr) {
        values.transponder[t] = placed[t] != 0 ? binned_transponders[t] : Vec2::Zero();
        continue;
      }
      // Too few ranges, or all from one line: not located, and its ranges
      // stay out of the solve.
      if (!multilaterate(points[t], ranges[t], dz, std::max(model.loss_scale, 0.5),
                         &values.transponder[t])) {
        placed[t] = 0;
        values.transponder[t] = Vec2::Zero();
        continue;
      }
      if (model.fixed[t][0] || model.fixed[t][1]) {
        start_mirror[t] = mirror_in_start(points[t], ranges[t], dz, values.transponder[t]);
      }
    }
    model.obs.erase(std::remove_if(model.obs.begin(), model.obs.end(),
                                   [&](const RangeObs& o) { return placed[o.transponder] == 0; }),
                    model.obs.end());
  }
  std::string frame_statement;
  if (free_frame) {
    // Gauge: the first located transponder (by id) at the origin, the second on +x.
    std::array<int, 3> gauge{};
    int found = 0;
    for (int t = 0; t < num_t && found < 3; ++t) {
      if (placed[t] != 0) {
        gauge[static_cast<std::size_t>(found++)] = t;
      }
    }
    if (found < 3) {
      throw InputError(drive_name, 0, "transponder",
                       "a free frame needs three located transponders, the drive locates " +
                           std::to_string(found));
    }
    move_to_stated_frame(gauge, /*mirror_allowed=*/!use_odometry, &values);
    model.fixed[gauge[0]] = {true, true};
    model.held[gauge[0]] = Vec2::Zero();
    model.fixed[gauge[1]][1] = true;
    model.held[gauge[1]].y() = 0.0;
    frame_statement = "free frame: transponder " + std::to_string(model.ids[gauge[0]]) +
                      " at the origin, transponder " + std::to_string(model.ids[gauge[1]]) +
                      " on the +x axis, ";
    frame_statement += use_odometry
                           ? "handedness from the odometry (counter-clockwise turns positive)"
                           : "transponder " + std::to_string(model.ids[gauge[2]]) + " at y > 0";
  } else {
    // Into the site frame: the rigid motion that best fits the known
    // coordinates (fully known transponders, and single known values on the
    // others through their start values). A known transponder seen only from
    // a straight stretch of the dead-reckoned path may have been placed on
    // the wrong side of it, which turns the whole frame: each such side is
    // chosen by the misfit of the rigid motion.
    std::vector<int> open_sides;
    for (int t = 0; t < num_t; ++t) {
      if (placed[t] != 0 && (model.fixed[t][0] || model.fixed[t][1]) &&
          start_mirror[t].allFinite() && open_sides.size() < kMaxOpenSidesInFrameFit) {
        open_sides.push_back(t);
      }
    }
    RigidFit fit;
    std::uint32_t best_flips = 0;
    for (std::uint32_t flips = 0; flips < (1U << open_sides.size()); ++flips) {
      std::vector<Vec2> starts = values.transponder;
      for (std::size_t i = 0; i < open_sides.size(); ++i) {
        if ((flips >> i) & 1U) {
          starts[open_sides[i]] = start_mirror[open_sides[i]];
        }
      }
      const RigidFit candidate = fit_to_known(model, placed, starts);
      if (flips == 0 || candidate.misfit < fit.misfit) {
        fit = candidate;
        best_flips = flips;
      }
    }
    for (std::size_t i = 0; i < open_sides.size(); ++i) {
      if ((best_flips >> i) & 1U) {
        values.transponder[open_sides[i]] = start_mirror[open_sides[i]];
      }
    }
    const double angle = fit.angle;
    const Mat2 r = rotation(angle);
    const Vec2 shift = fit.shift;
    for (Vec2& p : values.position) {
      p = r * p + shift;
    }
    for (Vec2& t : values.transponder) {
      t = r * t + shift;
    }
    for (double& h : values.heading) {
      h += angle;
    }
  }
  for (int t = 0; t < num_t; ++t) {
    if (placed[t] == 0) {
      model.fixed[t] = {true, true};
      model.held[t] = values.transponder[t];
    }
    for (int c = 0; c < 2; ++c) {
      if (model.fixed[t][c]) {
        values.transponder[t](c) = model.held[t](c);
      }
      // From its prior value on, a prior coordinate is an unknown with its residual.
      if (placed[t] != 0 && model.prior_sigma[t][c] > 0.0) {
        model.fixed[t][c] = false;
      }
    }
  }
  const double start_seconds = seconds_since(started);

  // Robust refinement, residual test, final refinement.
  report("refine", 0.3);
  const auto refine_started = std::chrono::steady_clock::now();
  const Layout layout = Layout::of(model);
  LmOutcome lm = levenberg_marquardt(model, layout, options, &values);
  const double initial_cost = lm.initial_cost;
  report("residual test", 0.6);
  for (int pass = 0; pass < 2 && lm.termination != TerminationType::kFailure; ++pass) {
    std::vector<double> magnitudes;
    for (const RangeObs& o : model.obs) {
      magnitudes.push_back(std::abs(range_error(model, values, o)));
    }
    const double robust_sigma = 1.4826 * median(magnitudes);
    const double limit = options.reject_sigmas * std::max(model.sigma, robust_sigma);
    int changed = 0;
    for (RangeObs& o : model.obs) {
      const bool allowed = std::abs(range_error(model, values, o)) <= limit;
      changed += allowed != o.allowed ? 1 : 0;
      o.allowed = allowed;
    }
    if (changed == 0) {
      break;
    }
    lm = levenberg_marquardt(model, layout, options, &values);
  }
  if (lm.termination == TerminationType::kConvergence) {
    check_priors(model, layout, site, options, values);
  }
  const double refine_seconds = seconds_since(refine_started);
  report("covariance", 0.9);

  // Covariance of the transponders and corrections: columns of the inverse
  // normal matrix (no robust down-weighting: the kept ranges are inliers).
  Survey survey;
  Summary& summary = survey.summary;
  Model plain = model;
  plain.loss_scale = 1e12;  // quadratic: the Cauchy weights are all 1
  const Builder plain_builder(plain, layout);
  Linearization lin;
  plain_builder.linearize(values, &lin);
  const SparseMatrix h = normal_matrix(lin, static_cast<int>(lin.residual.size()), layout.size);
  Eigen::SimplicialLDLT<SparseMatrix> factor(h);
  std::vector<int> wanted;
  for (int t = 0; t < num_t; ++t) {
    for (int c = 0; c < 2; ++c) {
      if (layout.transponder_column[t][c] >= 0) {
        wanted.push_back(layout.transponder_column[t][c]);
      }
    }
  }
  if (layout.scale_column >= 0) {
    wanted.push_back(layout.scale_column);
  }
  for (const int column : layout.offset_column) {
    wanted.push_back(column);
  }
  std::map<int, int> wanted_index;
  Eigen::MatrixXd inverse_columns;
  bool covariance_ok = factor.info() == Eigen::Success;
  if (covariance_ok && !wanted.empty()) {
    Eigen::MatrixXd unit = Eigen::MatrixXd::Zero(layout.size, static_cast<int>(wanted.size()));
    for (std::size_t i = 0; i < wanted.size(); ++i) {
      unit(wanted[i], static_cast<int>(i)) = 1.0;
      wanted_index[wanted[i]] = static_cast<int>(i);
    }
    inverse_columns = factor.solve(unit);
    covariance_ok = inverse_columns.allFinite();
  }
  auto covariance = [&](int a, int b) -> double {
    if (a < 0 || b < 0 || !covariance_ok) {
      return 0.0;
    }
    return inverse_columns(a, wanted_index.at(b));
  };

  // Residual statistics.
  std::vector<double> sum_squares(num_t, 0.0);
  double total_squares = 0.0;
  int total_used = 0;
  std::vector<double> residual(drive.ranges.size(), kNotGiven);
  for (const RangeObs& o : model.obs) {
    const double e = range_error(model, values, o);
    residual[o.drive_index] = e;
    if (o.allowed) {
      use[o.drive_index] = RangeUse::kUsed;
      sum_squares[o.transponder] += e * e;
      total_squares += e * e;
      ++total_used;
      ++used_count[o.transponder];
    } else {
      use[o.drive_index] = RangeUse::kOutlier;
      ++rejected_count[o.transponder];
    }
  }
  // Multipath takes a few per cent of a transponder's ranges; one that lost a
  // quarter of them in the residual test sits where its ranges do not put it,
  // or the path is wrong around it (the per-cycle solve places such a
  // transponder afresh, kMisplacedShare there). Straight seed 3 with odometry:
  // the path kinked by metres, transponder 7 lost 48 % and the known 4 35 %,
  // three transponders ok 15-20 m off; the right straight surveys with odometry
  // (seeds 1, 2) lost at most 14 % of any transponder's ranges.
  // Two transponders whose ids were exchanged during the drive each have two
  // places, and one of them in common: the path is right, they are marked
  // conflicting below instead of the survey refused. A second place alone
  // does not excuse a transponder: a path kinked by metres leaves one too
  // (straight seed 3 with odometry: transponder 7's rejected ranges agree on
  // a place 4.4 m off, 42 of 282 shorter, just under the fifth).
  const std::vector<TransponderRanges> transponder_ranges = ranges_of(model, values);
  const double limit = options.reject_sigmas * model.sigma;
  check_known_at_one_place(transponder_ranges, values.transponder, model.known_fully, model.ids,
                           site, limit);
  const std::vector<SecondPlace> second_places =
      second_places_of(model, values, transponder_ranges, placed, site, limit);
  const std::vector<char> swapped = swapped_pairs(second_places, values, site.tolerance_m);
  std::string refusal;
  {
    constexpr double kMisplacedShare = 0.25;
    constexpr int kMinRanges = 20;  // fewer say little about a share
    double worst_share = 0.0;
    int worst = -1;
    // rejected_count holds the residual test's outliers only until the unit's
    // own rejections are added below.
    for (int t = 0; t < num_t; ++t) {
      const int ranges = used_count[t] + rejected_count[t];
      const double share = ranges >= kMinRanges && swapped[t] == 0
                               ? static_cast<double>(rejected_count[t]) / ranges
                               : 0.0;
      if (share > worst_share) {
        worst_share = share;
        worst = t;
      }
    }
    if (worst >= 0 && worst_share > kMisplacedShare) {
      char detail[240];
      std::snprintf(detail, sizeof detail,
                    "transponder %d lost %.0f %% of its ranges in the residual test (limit "
                    "%.0f %%): it or the path around it is misplaced; not a consistent survey "
                    "of this drive",
                    model.ids[worst], 100.0 * worst_share, 100.0 * kMisplacedShare);
      refusal = detail;
    }
  }
  for (std::size_t i = 0; i < drive.ranges.size(); ++i) {
    if (use[i] == RangeUse::kUnitError) {
      ++rejected_count[dense[drive.ranges[i].transponder]];
    }
  }
  // Redundancy of the ranges alone is not defined with odometry in the solve;
  // the variance factor is taken from the range residuals against the unknowns
  // they bring (transponders and corrections), a conservative count.
  const int range_unknowns = static_cast<int>(wanted.size());
  // Each prior coordinate estimated is one more observation, in metres of range.
  int prior_residuals = 0;
  double prior_squares = 0.0;
  for (int t = 0; t < num_t; ++t) {
    for (int c = 0; c < 2; ++c) {
      if (layout.transponder_column[t][c] >= 0 && model.prior_sigma[t][c] > 0.0) {
        const double e =
            model.sigma * (values.transponder[t](c) - model.held[t](c)) / model.prior_sigma[t][c];
        ++prior_residuals;
        prior_squares += e * e;
      }
    }
  }
  const int redundancy = total_used + prior_residuals - range_unknowns;
  const double sigma0_squared =
      redundancy > 0 ? (total_squares + prior_squares) / redundancy : model.sigma * model.sigma;
  summary.variance_factor = sigma0_squared / (model.sigma * model.sigma);
  const double inflation = std::max(1.0, summary.variance_factor);

  for (int t = 0; t < num_t; ++t) {
    TransponderResult row;
    row.id = model.ids[t];
    row.z_m = site.height_of(row.id);
    row.ranges_used = used_count[t];
    row.ranges_rejected = rejected_count[t];
    if (used_count[t] > 0) {
      row.rms_residual_m = std::sqrt(sum_squares[t] / used_count[t]);
    }
    row.x_m = values.transponder[t].x();
    row.y_m = values.transponder[t].y();
    if (placed[t] == 0 && model.known_fully[t] == 0) {
      row.status = TransponderStatus::kUnobservable;
      row.x_m = row.y_m = kNotGiven;
    } else if (model.known_fully[t] != 0) {
      row.status = TransponderStatus::kKnown;
      row.sigma_x_m = row.sigma_y_m = row.cov_xy_m2 = row.error_radius95_m = 0.0;
    } else if (covariance_ok && refusal.empty()) {
      const int cx = layout.transponder_column[t][0];
      const int cy = layout.transponder_column[t][1];
      Mat2 c;
      c << covariance(cx, cx), covariance(cx, cy), covariance(cy, cx), covariance(cy, cy);
      c *= inflation;
      row.sigma_x_m = std::sqrt(std::max(c(0, 0), 0.0));
      row.sigma_y_m = std::sqrt(std::max(c(1, 1), 0.0));
      row.cov_xy_m2 = c(0, 1);
      row.error_radius95_m = error_radius(c, 0.95);
      row.status = row.error_radius95_m <= site.tolerance_m ? TransponderStatus::kOk
                                                            : TransponderStatus::kPoor;
      if (!std::isfinite(row.error_radius95_m) || row.error_radius95_m > 1e3 || used_count[t] < 3) {
        row.x_m = row.y_m = row.sigma_x_m = row.sigma_y_m = row.cov_xy_m2 = kNotGiven;
        row.error_radius95_m = kNotGiven;
        row.status = TransponderStatus::kUnobservable;
      }
    } else {
      row.status = TransponderStatus::kUnobservable;
      row.x_m = row.y_m = kNotGiven;
    }
    count_status(row.status, &summary);
    summary.ranges_rejected += row.ranges_rejected;
    survey.transponders.push_back(row);
  }

  // The trajectory at the drive's own instants (each range of an asynchronous
  // drive, each cycle otherwise, at its first time), so that every consumer
  // of a Survey finds the position of a range by its cycle. The knots are the
  // model's, not the drive's.
  {
    std::map<std::int64_t, double> cycle_time;
    for (const RangeMeasurement& r : drive.ranges) {
      cycle_time.try_emplace(r.cycle, r.time_s);
    }
    for (const auto& [cycle, time] : cycle_time) {
      PositionResult p;
      p.cycle = cycle;
      p.time_s = time;
      if (time >= model.knot_time.front() && time <= model.knot_time.back()) {
        const auto it = std::upper_bound(model.knot_time.begin(), model.knot_time.end(), time);
        const int k = std::clamp(static_cast<int>(it - model.knot_time.begin()) - 1, 0, num_k - 2);
        const double u =
            (time - model.knot_time[k]) / (model.knot_time[k + 1] - model.knot_time[k]);
        const Vec2 at = (1.0 - u) * values.position[k] + u * values.position[k + 1];
        p.x_m = at.x();
        p.y_m = at.y();
        p.located = true;
        ++summary.cycles_located;
      }
      survey.trajectory.push_back(p);
    }
    summary.cycles_total = static_cast<int>(cycle_time.size());
  }
  for (std::size_t i = 0; i < drive.ranges.size(); ++i) {
    RangeResult r;
    r.drive_index = static_cast<int>(i);
    r.cycle = drive.ranges[i].cycle;
    r.transponder = drive.ranges[i].transponder;
    r.residual_m = residual[i];
    r.use = use[i];
    survey.ranges.push_back(r);
  }
  if (layout.scale_column >= 0) {
    survey.range_calibration.push_back(
        {"range scale", "all transponders", values.scale,
         std::sqrt(std::max(inflation * covariance(layout.scale_column, layout.scale_column), 0.0)),
         ""});
  }
  for (std::size_t i = 0; i < layout.offset_column.size(); ++i) {
    const int column = layout.offset_column[i];
    survey.range_calibration.push_back(
        {"range offset",
         model.offset_model == RangeOffsetModel::kGlobal
             ? std::string("all transponders")
             : "transponder " + std::to_string(model.ids[i]),
         values.offset[i], std::sqrt(std::max(inflation * covariance(column, column), 0.0)), "m"});
  }
  survey.free_frame = frame_statement;

  summary.termination = covariance_ok ? lm.termination : TerminationType::kFailure;
  summary.message = covariance_ok ? lm.message : "the normal matrix is singular";
  if (covariance_ok && !refusal.empty() && summary.termination == TerminationType::kConvergence) {
    summary.termination = TerminationType::kNoConvergence;
    summary.message = refusal;
  }
  summary.objective = "range, continuous time";
  summary.linear_solver = "eigen sparse LDLT";
  summary.iterations = lm.iterations;
  summary.initial_cost = initial_cost;
  summary.final_cost = lm.final_cost;
  summary.start_seconds = start_seconds;
  summary.refine_seconds = refine_seconds;
  summary.ranges_total = static_cast<int>(drive.ranges.size());
  summary.ranges_used = total_used;
  summary.residual_rms_m = total_used > 0 ? std::sqrt(total_squares / total_used) : 0.0;
  if (summary.termination == TerminationType::kConvergence) {
    report("mirror test", 0.95);
    classify_degenerate_geometry(geometry_of(model, values), site,
                                 refinement_from(model, layout, options, values), &survey,
                                 options.threads);
    mark_conflicting(second_places, &survey);
  }
  summary.total_seconds = seconds_since(started);
  report("done", 1.0);
  return survey;
}

}  // namespace internal
}  // namespace lprcal
