#pragma once
// For tests of what solve() must refuse rather than absorb.

#include <gtest/gtest.h>

#include <cstdio>
#include <optional>
#include <string>

#include "lprcal/error.h"
#include "lprcal/simulate.h"
#include "lprcal/solve.h"

namespace lprcal::testing {

// The InputError solve() refuses `simulation` with, its message printed as
// "[message] ..."; a test failure naming `what_was_absorbed`, and nullopt,
// where it returns a survey instead.
inline std::optional<InputError> solve_refusal(const Simulation& simulation,
                                               const std::string& what_was_absorbed) {
  try {
    const Survey survey = solve(simulation.drive, simulation.site, SolveOptions{});
    ADD_FAILURE() << what_was_absorbed << " was absorbed: " << survey.summary.one_line();
  } catch (const InputError& e) {
    std::printf("[message] %s\n", e.what());
    return e;
  }
  return std::nullopt;
}

}  // namespace lprcal::testing
