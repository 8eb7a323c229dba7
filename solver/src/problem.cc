#include "problem.h"

#include <algorithm>
#include <cmath>
#include <iterator>
#include <map>
#include <string>
#include <unordered_set>

#include "lprcal/error.h"

namespace lprcal::internal {

namespace {

std::string source_name(const std::string& source, const char* fallback) {
  return source.empty() ? std::string(fallback) : source;
}

// The survey frame has three continuous degrees of freedom (translation,
// rotation) and a mirror image. Every reflection that keeps the known values
// must be ruled out: with a single transponder of known x, the reflection
// about the vertical line through it keeps every y value (the paper's example
// "one transponder fully, two more by y" fixes the frame only locally);
// likewise for y; and two fully known transponders keep the reflection about
// the line through them. Hence: x known on two transponders, y known on two,
// three transponders in all. Degenerate values (equal x, points on one line)
// are caught when the solution is aligned to the known coordinates.
void check_frame_is_fixed(const Problem& problem, const Site& site) {
  int known_x = 0;
  int known_y = 0;
  int known_transponders = 0;
  for (int t = 0; t < problem.num_transponders(); ++t) {
    known_x += problem.fixed[t][0] ? 1 : 0;
    known_y += problem.fixed[t][1] ? 1 : 0;
    known_transponders += (problem.fixed[t][0] || problem.fixed[t][1]) ? 1 : 0;
  }
  if (known_x >= 2 && known_y >= 2 && known_transponders >= 3) {
    return;
  }
  throw InputError(source_name(site.source, "site"), 0, "transponder",
                   "too few known coordinates to fix the frame: x is known on " +
                       std::to_string(known_x) + " and y on " + std::to_string(known_y) +
                       " of the " + std::to_string(known_transponders) +
                       " transponders with known coordinates in the drive; need x on two, y on "
                       "two, three transponders in all, not on one line (e.g. one fully, one "
                       "more by x, one more by y)");
}

}  // namespace

Problem build_problem(const Drive& drive, const Site& site) {
  const std::string drive_name = source_name(drive.source, "drive");
  const std::string site_name = source_name(site.source, "site");
  Problem problem;

  // A cycle's ranges follow one another in a drive, in cycle order as a rule:
  // each cycle is looked up once per run of its ranges and inserted at the end
  // of the map when it is the largest so far (on the port, 1.2 M ranges with
  // std::map lookups per range were half a second on one core).
  // The ids by hash, sorted once at the end: a std::set insert per range was
  // a tree walk per range (45 ms of the port's 1.2 M).
  std::unordered_set<int> id_set;
  std::map<std::int64_t, double> cycle_time;
  auto last_cycle = cycle_time.end();
  int last_id = 0;
  for (const RangeMeasurement& r : drive.ranges) {
    if (id_set.empty() || r.transponder != last_id) {
      id_set.insert(r.transponder);
      last_id = r.transponder;
    }
    if (last_cycle == cycle_time.end() || last_cycle->first != r.cycle) {
      const bool largest = cycle_time.empty() || std::prev(cycle_time.end())->first < r.cycle;
      last_cycle = largest ? cycle_time.emplace_hint(cycle_time.end(), r.cycle, r.time_s)
                           : cycle_time.emplace(r.cycle, r.time_s).first;
    }
    if (std::isnan(last_cycle->second)) {
      last_cycle->second = r.time_s;
    }
  }
  if (drive.ranges.empty()) {
    throw InputError(drive_name, 0, "", "drive has no ranges");
  }
  std::vector<int> ids(id_set.begin(), id_set.end());
  std::sort(ids.begin(), ids.end());
  // The start values pack four transponder indices into one 64-bit key.
  constexpr std::size_t kMaxTransponders = 65535;
  if (ids.size() > kMaxTransponders) {
    throw InputError(drive_name, 0, "transponder",
                     std::to_string(ids.size()) + " distinct transponders; at most " +
                         std::to_string(kMaxTransponders) + " in one drive");
  }
  for (const TransponderSpec& spec : site.transponders) {
    if (!std::binary_search(ids.begin(), ids.end(), spec.id)) {
      throw InputError(
          site_name, spec.source_line, "transponder.id",
          "transponder " + std::to_string(spec.id) + " is not in the drive " + drive_name);
    }
  }

  problem.transponder_ids = std::move(ids);
  std::map<int, int> transponder_index;
  for (int t = 0; t < problem.num_transponders(); ++t) {
    const int id = problem.transponder_ids[t];
    transponder_index[id] = t;
    problem.height_difference.push_back(site.height_of(id) - site.antenna_height_m);
    const TransponderSpec* spec = site.find(id);
    std::array<bool, 2> fixed{false, false};
    Vec2 known = Vec2::Zero();
    if (spec != nullptr) {
      if (spec->x_m) {
        fixed[0] = true;
        known.x() = *spec->x_m;
      }
      if (spec->y_m) {
        fixed[1] = true;
        known.y() = *spec->y_m;
      }
    }
    problem.fixed.push_back(fixed);
    problem.known.push_back(known);
    problem.prior_weight.push_back({0.0, 0.0});
  }
  // Priors: a site-file known coordinate stays held exactly (it defines the
  // frame the site was surveyed in); a prior fills only the axes it leaves free.
  for (const TransponderPrior& prior : site.priors) {
    const auto it = transponder_index.find(prior.id);
    if (it == transponder_index.end()) {
      continue;  // not in this drive: nothing to re-estimate (docs/solver.md)
    }
    const int t = it->second;
    const double values[2] = {prior.x_m, prior.y_m};
    const double sigmas[2] = {prior.sigma_x_m, prior.sigma_y_m};
    for (int c = 0; c < 2; ++c) {
      if (problem.fixed[t][c]) {
        continue;
      }
      if (!(sigmas[c] >= 0.0) || !std::isfinite(sigmas[c]) || !std::isfinite(values[c])) {
        throw InputError(prior.source.empty() ? "prior" : prior.source, prior.source_line,
                         c == 0 ? "sigma_x_m" : "sigma_y_m",
                         "a prior needs a finite position and a sigma >= 0 m");
      }
      problem.fixed[t][c] = true;
      problem.known[t](c) = values[c];
      // Sigma 0: held exactly, as the earlier survey held it.
      problem.prior_weight[t][c] = sigmas[c] > 0.0 ? site.range_sigma_m / sigmas[c] : 0.0;
    }
  }
  check_frame_is_fixed(problem, site);

  for (const auto& [cycle, time] : cycle_time) {
    problem.cycle_ids.push_back(cycle);
    problem.cycle_time.push_back(time);
  }
  // Both id lists are sorted: a range's cycle is the last one's or found by
  // bisection, its transponder by bisection.
  int last_index = 0;
  auto cycle_index = [&](std::int64_t cycle) {
    if (problem.cycle_ids[static_cast<std::size_t>(last_index)] != cycle) {
      last_index = static_cast<int>(
          std::lower_bound(problem.cycle_ids.begin(), problem.cycle_ids.end(), cycle) -
          problem.cycle_ids.begin());
    }
    return last_index;
  };
  // By a table over the ids' span where it is small (ids are a unit's
  // numbers, a few thousand at most as a rule), else by bisection: two
  // bisections per range were 40 ms of the port's build.
  const int first_id = problem.transponder_ids.front();
  const long long id_span = static_cast<long long>(problem.transponder_ids.back()) - first_id + 1;
  std::vector<int> index_of_id;
  if (id_span <= 1 << 20) {
    index_of_id.assign(static_cast<std::size_t>(id_span), -1);
    for (int t = 0; t < problem.num_transponders(); ++t) {
      index_of_id[static_cast<std::size_t>(problem.transponder_ids[t] - first_id)] = t;
    }
  }
  auto transponder_of = [&](int id) {
    if (!index_of_id.empty()) {
      return index_of_id[static_cast<std::size_t>(static_cast<long long>(id) - first_id)];
    }
    return static_cast<int>(
        std::lower_bound(problem.transponder_ids.begin(), problem.transponder_ids.end(), id) -
        problem.transponder_ids.begin());
  };
  problem.drive_names.clear();
  problem.cycle_drive.assign(problem.num_cycles(), 0);
  if (drive.parts.empty()) {
    problem.drive_names.push_back(drive_name);
  } else {
    for (const DrivePart& part : drive.parts) {
      problem.drive_names.push_back(part.source);
    }
    for (int k = 0; k < problem.num_cycles(); ++k) {
      const std::int64_t cycle = problem.cycle_ids[k];
      for (std::size_t d = 0; d < drive.parts.size(); ++d) {
        if (cycle >= drive.parts[d].first_cycle && cycle <= drive.parts[d].last_cycle) {
          problem.cycle_drive[k] = static_cast<int>(d);
          break;
        }
      }
    }
  }

  // Counting sort of the usable ranges by cycle, keeping drive order within a cycle.
  std::vector<int> count(problem.num_cycles() + 1, 0);
  problem.flagged_by_unit.assign(problem.num_transponders(), 0);
  for (const RangeMeasurement& r : drive.ranges) {
    if (r.error_code != 0) {
      ++problem.flagged_by_unit[transponder_of(r.transponder)];
      continue;
    }
    ++count[cycle_index(r.cycle) + 1];
  }
  for (int k = 0; k < problem.num_cycles(); ++k) {
    count[k + 1] += count[k];
  }
  problem.cycle_begin = count;
  problem.obs.resize(count.back());
  problem.obs_cycle.resize(count.back());
  for (int i = 0; i < static_cast<int>(drive.ranges.size()); ++i) {
    const RangeMeasurement& r = drive.ranges[i];
    if (r.error_code != 0) {
      continue;
    }
    const int k = cycle_index(r.cycle);
    const int slot = count[k]++;
    problem.obs[slot] = Observation{transponder_of(r.transponder), r.range_m, i};
    problem.obs_cycle[slot] = k;
  }
  problem.multipath.assign(problem.obs.size(), 0);
  if (problem.obs.empty()) {
    throw InputError(drive_name, 0, "error_code",
                     "every range of the drive is flagged by the unit (error_code != 0)");
  }
  return problem;
}

NeighbourLine fit_neighbour_line(const Problem& problem, const State& state, int k) {
  return fit_neighbour_line_through(problem, k, nullptr, [&state](int j) -> const Vec2* {
    return state.position_active[j] != 0 ? &state.position[j] : nullptr;
  });
}

}  // namespace lprcal::internal
