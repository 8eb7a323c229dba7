#include "levenberg_marquardt.h"

#include <algorithm>
#include <array>
#include <cassert>
#include <cmath>
#include <limits>

namespace lprcal::internal {

namespace {

// Predicted decrease of the quadratic model: -(g.d + d'Hd / 2).
// The cycles are split over the solver's threads, each summing its own
// stretch (on one core this was 14 ms an iteration of the port's refinements).
double model_decrease(const Problem& problem, const ActiveSet& active, const BlockSystem& system,
                      const std::vector<Vec2>& dT, const std::vector<Vec2>& dB,
                      WorkerPool* workers) {
  double gd = 0.0;
  double dhd = 0.0;
  for (int t = 0; t < problem.num_transponders(); ++t) {
    gd += system.gt[t].dot(dT[t]);
    dhd += dT[t].dot(system.tt[t] * dT[t]);
  }
  const int chunks = workers != nullptr ? workers->size() : 1;
  // On the stack: called once or twice every iteration, where nothing is to
  // be allocated.
  std::array<std::array<double, 2>, kMaxThreads> partial{};
  assert(chunks <= kMaxThreads);  // the solver's pool is sized by thread_count()
  split_over(workers, problem.num_cycles(), [&](int worker, int begin, int end) {
    double cycle_gd = 0.0;
    double cycle_dhd = 0.0;
    for (int k = begin; k < end; ++k) {
      if (active.position_active[k] == 0) {
        continue;
      }
      cycle_gd += system.gb[k].dot(dB[k]);
      cycle_dhd += dB[k].dot(system.bb[k] * dB[k]);
      for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
        if (active.obs_used[o] != 0) {
          cycle_dhd += 2.0 * dT[problem.obs[o].transponder].dot(system.tb[o] * dB[k]);
        }
      }
    }
    partial[static_cast<std::size_t>(worker)] = {cycle_gd, cycle_dhd};
  });
  for (int worker = 0; worker < chunks; ++worker) {
    gd += partial[static_cast<std::size_t>(worker)][0];
    dhd += partial[static_cast<std::size_t>(worker)][1];
  }
  return -(gd + 0.5 * dhd);
}

void apply_step(const ActiveSet& active, const std::vector<Vec2>& dT, const std::vector<Vec2>& dB,
                State* state) {
  for (std::size_t t = 0; t < dT.size(); ++t) {
    state->transponder[t] += dT[t];
  }
  for (std::size_t k = 0; k < dB.size(); ++k) {
    if (active.position_active[k] != 0) {
      state->position[k] += dB[k];
    }
  }
}

double squared_norm(const std::vector<Vec2>& v) {
  double sum = 0.0;
  for (const Vec2& x : v) {
    sum += x.squaredNorm();
  }
  return sum;
}

double parameter_norm(const ActiveSet& active, const State& state) {
  double sum = 0.0;
  for (std::size_t t = 0; t < state.transponder.size(); ++t) {
    if (active.transponder_active(static_cast<int>(t))) {
      sum += state.transponder[t].squaredNorm();
    }
  }
  for (std::size_t k = 0; k < state.position.size(); ++k) {
    if (active.position_active[k] != 0) {
      sum += state.position[k].squaredNorm();
    }
  }
  return std::sqrt(sum);
}

// A step the model overstated can be the doing of a few cycles: three ranges
// nearly in line, or one transponder near, and the model sends the position
// metres along a curved valley. The full port's cycle 153565 was behind every
// step its screens rejected, three or four in a row each time, with steps of
// 1.5-2.3 m; the damping of the whole drive rose for it. Given the step's
// transponders each cycle's own cost depends on its own position alone, so a
// cycle whose step raised its own cost takes the longest of a half, a quarter
// and an eighth of it that does not, or stays where it was (in *dB and
// *candidate): the step held back so costs no more than the full one. The
// cycles held back, with their full steps, go to *cycles for undoing.
void hold_back_worse_cycles(const Objective& objective, const ActiveSet& active, const State& state,
                            State* candidate, std::vector<Vec2>* dB, std::vector<double>* moved,
                            std::vector<double>* unmoved,
                            std::vector<std::pair<int, Vec2>>* cycles) {
  cycles->clear();
  if (!objective.cycle_costs(*candidate, candidate->position, active, moved)) {
    return;
  }
  objective.cycle_costs(*candidate, state.position, active, unmoved);
  for (std::size_t k = 0; k < dB->size(); ++k) {
    if (active.position_active[k] == 0 || (*moved)[k] <= (*unmoved)[k]) {
      continue;
    }
    const Vec2 full = (*dB)[k];
    double fraction = 0.5;
    for (; fraction > 0.1; fraction *= 0.5) {
      if (objective.cycle_cost(*candidate, active, static_cast<int>(k),
                               state.position[k] + fraction * full) <= (*unmoved)[k]) {
        break;
      }
    }
    fraction = fraction > 0.1 ? fraction : 0.0;
    cycles->push_back({static_cast<int>(k), full});
    (*dB)[k] = fraction * full;
    candidate->position[k] = state.position[k] + (*dB)[k];
  }
}

// A screening's tail on the port was a handful of cycles in curved valleys
// (three or four transponders nearly in line, or one near): from its third
// iteration on, 2-20 cycles moved by more than a centimetre per step (up to
// 2 m) while no transponder moved by a tenth of a millimetre, and each whole
// drive iteration took them a little further along. Iterated alone, the
// transponders held, such a cycle reaches its own minimum in a few cheap
// steps. Returns the cost they gained (a cycle's share is all its position
// changes), 0 where none moved.
double settle_outlying_cycles(const Objective& objective, const ActiveSet& active,
                              const std::vector<Vec2>& dB, State* state) {
  constexpr double kOutlyingFactor = 10.0;
  double sum = 0.0;
  int count = 0;
  for (std::size_t k = 0; k < dB.size(); ++k) {
    if (active.position_active[k] != 0) {
      sum += dB[k].squaredNorm();
      ++count;
    }
  }
  if (count == 0 || !(sum > 0.0)) {
    return 0.0;
  }
  const double threshold = kOutlyingFactor * std::sqrt(sum / count);
  double gained = 0.0;
  for (std::size_t k = 0; k < dB.size(); ++k) {
    if (active.position_active[k] == 0 || !(dB[k].norm() > threshold)) {
      continue;
    }
    Vec2 position = state->position[k];
    const double gain = objective.settle_position(*state, active, static_cast<int>(k), &position);
    if (gain > 0.0) {
      gained += gain;
      state->position[k] = position;
    }
  }
  return gained;
}

}  // namespace

double max_abs_gradient(const BlockSystem& system, const ActiveSet& active) {
  double g = 0.0;
  for (std::size_t t = 0; t < system.gt.size(); ++t) {
    for (int c = 0; c < 2; ++c) {
      if (active.transponder_free[2 * t + c] != 0) {
        g = std::max(g, std::abs(system.gt[t](c)));
      }
    }
  }
  for (std::size_t k = 0; k < system.gb.size(); ++k) {
    if (active.position_active[k] != 0) {
      g = std::max(g, system.gb[k].cwiseAbs().maxCoeff());
    }
  }
  return g;
}

LmResult levenberg_marquardt(const Problem& problem, const ActiveSet& active,
                             const Objective& objective, SchurSolver& solver,
                             const LmOptions& options, State* state, const Objective* fallback) {
  const Objective* model = &objective;
  LmResult result;
  double cost = objective.cost(*state, active);
  result.initial_cost = cost;
  result.final_cost = cost;
  if (!std::isfinite(cost)) {
    result.message = "the objective is not finite at the start values";
    return result;
  }
  BlockSystem system;
  model->linearize(*state, active, &system);
  const double initial_gradient = max_abs_gradient(system, active);
  // A decrease below the rounding of the cost's own sum (up to one epsilon
  // per term) is not known to be one: the relative tolerance is floored
  // there. Without the floor the full port's last refinement ran 26
  // iterations to 1e-12 where from the 12th on each changed the cost by less
  // than 1e-9 of itself (steps of micrometres), ending by luck.
  long long terms = 0;
  for (int k = 0; k < problem.num_cycles(); ++k) {
    if (active.position_active[k] == 0) {
      continue;
    }
    for (int o = problem.cycle_begin[k]; o < problem.cycle_begin[k + 1]; ++o) {
      terms += active.obs_used[o] != 0 ? 1 : 0;
    }
  }
  const double function_tolerance =
      std::max(options.function_tolerance,
               std::numeric_limits<double>::epsilon() * static_cast<double>(terms));
  double lambda = options.initial_lambda;
  double nu = 2.0;
  std::vector<Vec2> dT;
  std::vector<Vec2> dB;
  State candidate = *state;
  // Kept between iterations, so that holding back cycles allocates nothing.
  std::vector<double> per_cycle_moved;
  std::vector<double> per_cycle_unmoved;
  std::vector<std::pair<int, Vec2>> held;
  for (int iteration = 1; iteration <= options.max_iterations; ++iteration) {
    result.iterations = iteration;
    if (max_abs_gradient(system, active) <= options.gradient_tolerance * initial_gradient) {
      result.termination = TerminationType::kConvergence;
      result.message = "gradient tolerance reached";
      return result;
    }
    bool stepped = false;
    while (!stepped) {
      if (lambda > 1e16) {
        result.termination = TerminationType::kFailure;
        result.message = "no step decreases the objective (damping exhausted)";
        return result;
      }
      if (!solver.solve(system, lambda, &dT, &dB)) {
        lambda *= nu;
        nu *= 2.0;
        continue;
      }
      double predicted = model_decrease(problem, active, system, dT, dB, solver.workers());
      candidate.transponder = state->transponder;
      candidate.position = state->position;
      apply_step(active, dT, dB, &candidate);
      double new_cost = objective.cost(candidate, active);
      const double step_norm = std::sqrt(squared_norm(dT) + squared_norm(dB));
      const double x_norm = parameter_norm(active, *state);
      if (step_norm <= options.parameter_tolerance * (x_norm + options.parameter_tolerance)) {
        if (std::isfinite(new_cost) && new_cost <= cost) {
          std::swap(state->transponder, candidate.transponder);
          std::swap(state->position, candidate.position);
          cost = new_cost;
        }
        result.termination = TerminationType::kConvergence;
        result.message = "parameter tolerance reached";
        result.final_cost = cost;
        return result;
      }
      double gain = (cost - new_cost) / std::max(predicted, 1e-300);
      bool accepted = std::isfinite(new_cost) && predicted > 0.0 && gain > 0.0;
      // A rejected step, or one that would hand the run over to the fallback,
      // is judged again with the cycles it made worse held back.
      const bool short_of_model =
          fallback != nullptr && model != fallback && gain < options.fallback_gain;
      if (options.hold_back_worse_cycles && (!accepted || short_of_model)) {
        const double full_cost = new_cost;
        const double full_predicted = predicted;
        hold_back_worse_cycles(objective, active, *state, &candidate, &dB, &per_cycle_moved,
                               &per_cycle_unmoved, &held);
        if (!held.empty()) {
          const double held_predicted =
              model_decrease(problem, active, system, dT, dB, solver.workers());
          const double held_cost = objective.cost(candidate, active);
          const double held_gain = (cost - held_cost) / std::max(held_predicted, 1e-300);
          if (std::isfinite(held_cost) && held_predicted > 0.0 && held_gain > 0.0 &&
              (!accepted || held_gain > gain)) {
            new_cost = held_cost;
            predicted = held_predicted;
            gain = held_gain;
            accepted = true;
            ++result.held_back_steps;
          } else {
            for (const auto& [k, step] : held) {
              dB[static_cast<std::size_t>(k)] = step;
              candidate.position[static_cast<std::size_t>(k)] =
                  state->position[static_cast<std::size_t>(k)] + step;
            }
            new_cost = full_cost;
            predicted = full_predicted;
          }
        }
      }
      // A model whose step failed (or gained less than fallback_gain of what it
      // predicted), its worse cycles held back, is not trusted again.
      bool relinearize = false;
      if (fallback != nullptr && model != fallback &&
          !(accepted && gain >= options.fallback_gain)) {
        model = fallback;
        relinearize = true;
        result.fallback_iteration = iteration;
      }
      if (accepted) {
        std::swap(state->transponder, candidate.transponder);
        std::swap(state->position, candidate.position);
        if (options.settle_outlying_cycles) {
          new_cost -= settle_outlying_cycles(objective, active, dB, state);
        }
        const double decrease = cost - new_cost;
        cost = new_cost;
        result.final_cost = cost;
        lambda *= std::max(1.0 / 3.0, 1.0 - std::pow(2.0 * gain - 1.0, 3));
        lambda = std::max(lambda, 1e-15);
        nu = 2.0;
        stepped = true;
        if (decrease <= function_tolerance * cost) {
          result.termination = TerminationType::kConvergence;
          result.message = "function tolerance reached";
          return result;
        }
        // The last iteration's linearisation would feed no step (the
        // known-coordinate check's first looks are single iterations).
        if (iteration < options.max_iterations) {
          model->linearize(*state, active, &system);
        }
      } else {
        lambda *= nu;
        nu *= 2.0;
        if (relinearize) {
          model->linearize(*state, active, &system);
        }
      }
    }
  }
  result.termination = TerminationType::kNoConvergence;
  result.message = "iteration limit of " + std::to_string(options.max_iterations) + " reached";
  return result;
}

}  // namespace lprcal::internal
