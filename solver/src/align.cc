// Fit of a free-frame survey to surveyed points (lprcal/trajectory.h): the
// least-squares rigid or similarity (Helmert) transform of Umeyama, with the
// mirror image tried too where the survey's handedness is free.

#include <Eigen/Dense>
#include <Eigen/Geometry>
#include <cmath>
#include <cstdio>
#include <map>
#include <string>
#include <vector>

#include "lprcal/error.h"
#include "lprcal/trajectory.h"
#include "uncertainty.h"

namespace lprcal {

namespace {

struct Fit {
  Eigen::Matrix2d linear = Eigen::Matrix2d::Identity();  // scale * rotation (* mirror)
  Eigen::Vector2d shift = Eigen::Vector2d::Zero();
  double scale = 1.0;
  double rms = 0.0;
};

Fit fit(const Eigen::Matrix2Xd& from, const Eigen::Matrix2Xd& to, bool with_scale) {
  // Umeyama's least-squares rotation (and scale) in closed form for 2-D:
  // Eigen::umeyama does the same through an SVD, but GCC 12 reports a false
  // -Wstringop-overread inside its fixed/dynamic block copies.
  Fit result;
  const double n = static_cast<double>(from.cols());
  const Eigen::Vector2d from_mean = from.rowwise().mean();
  const Eigen::Vector2d to_mean = to.rowwise().mean();
  const Eigen::Matrix2Xd from_centred = from.colwise() - from_mean;
  const Eigen::Matrix2Xd to_centred = to.colwise() - to_mean;
  const Eigen::Matrix2d cov = to_centred * from_centred.transpose() / n;
  const double cos_part = cov(0, 0) + cov(1, 1);
  const double sin_part = cov(1, 0) - cov(0, 1);
  const double angle = std::atan2(sin_part, cos_part);
  Eigen::Matrix2d rotation;
  rotation << std::cos(angle), -std::sin(angle), std::sin(angle), std::cos(angle);
  const double from_variance = from_centred.squaredNorm() / n;
  result.scale =
      with_scale && from_variance > 0.0 ? std::hypot(cos_part, sin_part) / from_variance : 1.0;
  result.linear = result.scale * rotation;
  result.shift = to_mean - result.linear * from_mean;
  const Eigen::Matrix2Xd moved = (result.linear * from).colwise() + result.shift;
  result.rms = std::sqrt((moved - to).squaredNorm() / static_cast<double>(from.cols()));
  return result;
}

}  // namespace

AlignmentResult align_survey(const std::vector<AlignmentPoint>& points, AlignmentModel model,
                             bool handedness_free, const std::string& source, Survey* survey) {
  std::map<int, const TransponderResult*> located;
  for (const TransponderResult& row : survey->transponders) {
    if (std::isfinite(row.x_m) && std::isfinite(row.y_m)) {
      located[row.id] = &row;
    }
  }
  std::vector<int> ids;
  std::vector<const AlignmentPoint*> matched;
  for (const AlignmentPoint& p : points) {
    if (located.count(p.id) != 0) {
      ids.push_back(p.id);
      matched.push_back(&p);
    }
  }
  const std::size_t needed = model == AlignmentModel::kRigid ? 2 : 3;
  if (matched.size() < needed) {
    throw InputError(source, 0, "transponder",
                     std::to_string(matched.size()) +
                         " of the points are located transponders of the survey; a " +
                         (model == AlignmentModel::kRigid ? "rigid" : "Helmert") +
                         " alignment needs " + std::to_string(needed));
  }
  const auto n = static_cast<Eigen::Index>(matched.size());
  Eigen::Matrix2Xd from(2, n);
  Eigen::Matrix2Xd to(2, n);
  for (Eigen::Index i = 0; i < n; ++i) {
    const TransponderResult& row = *located[ids[static_cast<std::size_t>(i)]];
    from.col(i) << row.x_m, row.y_m;
    to.col(i) << matched[static_cast<std::size_t>(i)]->x_m,
        matched[static_cast<std::size_t>(i)]->y_m;
  }
  const bool with_scale = model == AlignmentModel::kHelmert;
  Fit best = fit(from, to, with_scale);
  bool mirrored = false;
  if (handedness_free && n >= 3) {
    Eigen::Matrix2d flip = Eigen::Matrix2d::Identity();
    flip(1, 1) = -1.0;
    Fit other = fit(flip * from, to, with_scale);
    if (other.rms < best.rms) {
      other.linear = other.linear * flip;
      best = other;
      mirrored = true;
    }
  }

  AlignmentResult result;
  result.model = model;
  result.scale = best.scale;
  result.mirrored = mirrored;
  // linear = scale * R (* diag(1, -1) when mirrored): the rotation is what remains.
  Eigen::Matrix2d rotation = best.linear / best.scale;
  if (mirrored) {
    rotation.col(1) = -rotation.col(1);
  }
  result.rotation_rad = std::atan2(rotation(1, 0), rotation(0, 0));
  result.tx_m = best.shift.x();
  result.ty_m = best.shift.y();

  for (TransponderResult& row : survey->transponders) {
    if (!std::isfinite(row.x_m) || !std::isfinite(row.y_m)) {
      continue;
    }
    const Eigen::Vector2d moved = best.linear * Eigen::Vector2d(row.x_m, row.y_m) + best.shift;
    row.x_m = moved.x();
    row.y_m = moved.y();
    if (std::isfinite(row.sigma_x_m) && std::isfinite(row.cov_xy_m2)) {
      Eigen::Matrix2d c;
      c << row.sigma_x_m * row.sigma_x_m, row.cov_xy_m2, row.cov_xy_m2,
          row.sigma_y_m * row.sigma_y_m;
      c = best.linear * c * best.linear.transpose();
      row.sigma_x_m = std::sqrt(std::max(c(0, 0), 0.0));
      row.sigma_y_m = std::sqrt(std::max(c(1, 1), 0.0));
      row.cov_xy_m2 = c(0, 1);
      row.error_radius95_m = internal::error_radius(c, 0.95);
    }
  }
  for (PositionResult& p : survey->trajectory) {
    if (std::isfinite(p.x_m) && std::isfinite(p.y_m)) {
      const Eigen::Vector2d moved = best.linear * Eigen::Vector2d(p.x_m, p.y_m) + best.shift;
      p.x_m = moved.x();
      p.y_m = moved.y();
    }
  }
  double sum = 0.0;
  for (Eigen::Index i = 0; i < n; ++i) {
    const Eigen::Vector2d moved = best.linear * from.col(i) + best.shift;
    AlignmentResidual residual;
    residual.id = ids[static_cast<std::size_t>(i)];
    residual.dx_m = moved.x() - to(0, i);
    residual.dy_m = moved.y() - to(1, i);
    sum += residual.dx_m * residual.dx_m + residual.dy_m * residual.dy_m;
    result.residuals.push_back(residual);
  }
  result.rms_m = std::sqrt(sum / static_cast<double>(n));
  char frame[160];
  std::snprintf(frame, sizeof frame, "aligned to %s (%s%s, rms %.3f m over %d points)",
                source.c_str(), with_scale ? "Helmert" : "rigid", mirrored ? ", mirrored" : "",
                result.rms_m, static_cast<int>(n));
  survey->free_frame = frame;
  return result;
}

}  // namespace lprcal
