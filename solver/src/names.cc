// Names of the public enums, as they appear in files, on the command line and in summaries.

#include <cstdio>
#include <string>

#include "lprcal/simulate.h"
#include "lprcal/solve.h"
#include "lprcal/survey.h"

namespace lprcal {

const char* to_string(TransponderStatus status) {
  switch (status) {
    case TransponderStatus::kKnown:
      return "known";
    case TransponderStatus::kOk:
      return "ok";
    case TransponderStatus::kPoor:
      return "poor";
    case TransponderStatus::kUnobservable:
      return "unobservable";
    case TransponderStatus::kAmbiguous:
      return "ambiguous";
    case TransponderStatus::kConflicting:
      return "conflicting";
  }
  return "?";
}

const char* to_string(RangeUse use) {
  switch (use) {
    case RangeUse::kUsed:
      return "used";
    case RangeUse::kUnitError:
      return "unit_error";
    case RangeUse::kOutlier:
      return "outlier";
    case RangeUse::kNotLocated:
      return "not_located";
    case RangeUse::kMultipath:
      return "multipath";
  }
  return "?";
}

const char* to_string(TerminationType type) {
  switch (type) {
    case TerminationType::kConvergence:
      return "converged";
    case TerminationType::kNoConvergence:
      return "no_convergence";
    case TerminationType::kFailure:
      return "failure";
  }
  return "?";
}

const char* to_string(Objective objective) {
  return objective == Objective::kRange ? "range" : "seed";
}

const char* to_string(Loss loss) {
  switch (loss) {
    case Loss::kCauchy:
      return "cauchy";
    case Loss::kHuber:
      return "huber";
    case Loss::kNone:
      return "none";
  }
  return "?";
}

const char* to_string(LinearSolverType type) {
  switch (type) {
    case LinearSolverType::kAutomatic:
      return "automatic";
    case LinearSolverType::kDense:
      return "dense";
    case LinearSolverType::kCholmod:
      return "cholmod";
  }
  return "?";
}

const char* to_string(SiteKind kind) {
  switch (kind) {
    case SiteKind::kHall:
      return "hall";
    case SiteKind::kLoop:
      return "loop";
    case SiteKind::kSeed:
      return "seed";
    case SiteKind::kStraight:
      return "straight";
    case SiteKind::kPort:
      return "port";
    case SiteKind::kTerminal:
      return "terminal";
  }
  return "?";
}

bool parse_site_kind(const std::string& text, SiteKind* kind) {
  for (SiteKind k : {SiteKind::kHall, SiteKind::kLoop, SiteKind::kSeed, SiteKind::kStraight,
                     SiteKind::kPort, SiteKind::kTerminal}) {
    if (text == to_string(k)) {
      *kind = k;
      return true;
    }
  }
  return false;
}

std::string Summary::one_line() const {
  // Written only where there are any, so summaries of other drives read as before.
  const std::string ambiguous = transponders_ambiguous > 0
                                    ? ", " + std::to_string(transponders_ambiguous) + " ambiguous"
                                    : "";
  const std::string conflicting =
      transponders_conflicting > 0
          ? ", " + std::to_string(transponders_conflicting) + " conflicting"
          : "";
  char buffer[512];
  std::snprintf(
      buffer, sizeof buffer,
      "%s: objective %s, %d iterations, cost %.6g -> %.6g, rms residual %.4f m, "
      "%.3f s (start %.3f s); transponders %d ok, %d poor, %d unobservable%s%s, %d known; "
      "ranges %d used, %d rejected",
      to_string(termination), objective.c_str(), iterations, initial_cost, final_cost,
      residual_rms_m, total_seconds, start_seconds, transponders_ok, transponders_poor,
      transponders_unobservable, ambiguous.c_str(), conflicting.c_str(), transponders_known,
      ranges_used, ranges_rejected);
  std::string line = buffer;
  if (ranges_multipath > 0) {
    line += " (" + std::to_string(ranges_multipath) + " as multipath before the solve)";
  }
  if (!calibration.empty()) {
    line += "; " + calibration;
  }
  if (attempts > 1) {
    line += "; " + std::to_string(attempts) + " start attempts";
  }
  if (termination != TerminationType::kConvergence && !message.empty()) {
    line += " (" + message + ")";
  }
  return line;
}

}  // namespace lprcal
