#pragma once
// For tests of what solve() must refuse rather than absorb.

#include <gtest/gtest.h>

#include <cstdio>
#include <optional>
#include <string>

#include "lprcal/error.h"
#include "lprcal/simulate.h"
#include "lprcal/site.h"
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

// The refusal of a site whose known coordinate of `moved` is off (move_known_x):
// an InputError on site.toml that calls it a wrong or moved known coordinate
// and names the moved transponder, first or among the others (one redundant
// known value cannot tell which is wrong). Returns its message, or "" where
// the survey absorbed it.
inline std::string wrong_known_coordinate_refusal(const Simulation& simulation,
                                                  const TransponderSpec& moved,
                                                  const std::string& what_was_absorbed) {
  const std::optional<InputError> refusal = solve_refusal(simulation, what_was_absorbed);
  if (!refusal.has_value()) {
    return "";
  }
  const std::string what = refusal->what();
  EXPECT_EQ(refusal->file(), "site.toml");
  EXPECT_NE(what.find("wrong or moved known coordinate"), std::string::npos) << what;
  const std::string named = "transponder " + std::to_string(moved.id);
  EXPECT_TRUE(what.find(named + ":") != std::string::npos ||
              what.find(named + " (") != std::string::npos)
      << what;
  return what;
}

}  // namespace lprcal::testing
