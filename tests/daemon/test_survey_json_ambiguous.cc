// The statuses with two places in the daemon, ambiguous (mirror images) and
// conflicting (ranges from two places): stored with both, never written to
// the unit, not taken for a moved transponder.

#include <gtest/gtest.h>

#include <cmath>
#include <nlohmann/json.hpp>
#include <string>

#include "survey_json.h"
#include "table_formats.h"

namespace lprcal {
namespace {

Survey survey_with_two_places(TransponderStatus status) {
  Survey survey;
  TransponderResult ok;
  ok.id = 1;
  ok.x_m = 10.0;
  ok.y_m = 20.0;
  ok.z_m = 5.0;
  ok.status = TransponderStatus::kOk;
  TransponderResult ambiguous;
  ambiguous.id = 2;
  ambiguous.x_m = 30.0;
  ambiguous.y_m = 8.0;
  ambiguous.z_m = 5.0;
  ambiguous.x_alt_m = 31.0;
  ambiguous.y_alt_m = -8.5;
  ambiguous.status = status;
  survey.transponders = {ok, ambiguous};
  survey.summary.termination = TerminationType::kConvergence;
  survey.summary.transponders_ok = 1;
  (status == TransponderStatus::kAmbiguous ? survey.summary.transponders_ambiguous
                                           : survey.summary.transponders_conflicting) = 1;
  return survey;
}

class SurveyJsonTwoPlaces : public ::testing::TestWithParam<TransponderStatus> {};

TEST_P(SurveyJsonTwoPlaces, BothPlacesRoundTrip) {
  const Survey survey = survey_with_two_places(GetParam());
  const std::string text = survey_to_json(survey);
  const nlohmann::json json = nlohmann::json::parse(text);
  EXPECT_EQ(json["transponders"][1]["status"], to_string(GetParam()));
  EXPECT_EQ(json["transponders"][1]["y_alt_m"], -8.5);
  // Rows with one place are stored as before the statuses existed.
  EXPECT_FALSE(json["transponders"][0].contains("x_alt_m"));
  const Survey back = survey_from_json(text);
  ASSERT_EQ(back.transponders.size(), 2U);
  EXPECT_EQ(back.transponders[1].status, GetParam());
  EXPECT_DOUBLE_EQ(back.transponders[1].x_alt_m, 31.0);
  EXPECT_DOUBLE_EQ(back.transponders[1].y_alt_m, -8.5);
  EXPECT_TRUE(std::isnan(back.transponders[0].x_alt_m));
  EXPECT_EQ(back.summary.transponders_ambiguous, survey.summary.transponders_ambiguous);
  EXPECT_EQ(back.summary.transponders_conflicting, survey.summary.transponders_conflicting);
  EXPECT_EQ(back.summary.one_line(), survey.summary.one_line());
}

TEST_P(SurveyJsonTwoPlaces, NeverWrittenToTheUnitNorTakenForAMove) {
  const Survey survey = survey_with_two_places(GetParam());
  for (const bool force : {false, true}) {
    const TransponderTable table = table_from_survey(survey, force);
    ASSERT_EQ(table.size(), 1U);
    EXPECT_EQ(table[0].transponder, 1);
  }
  EXPECT_EQ(format_table_lpr2db(survey, 1).find("T2="), std::string::npos);
  // The unit holds transponder 2 at its other place: no move to report.
  TransponderTable unit;
  TableEntry entry;
  entry.transponder = 2;
  entry.x_mm = 31000;
  entry.y_mm = -8500;
  unit.push_back(entry);
  EXPECT_TRUE(moved_transponders(survey, unit, 0.15).empty());
}

INSTANTIATE_TEST_SUITE_P(Statuses, SurveyJsonTwoPlaces,
                         ::testing::Values(TransponderStatus::kAmbiguous,
                                           TransponderStatus::kConflicting),
                         [](const ::testing::TestParamInfo<TransponderStatus>& param) {
                           return std::string(to_string(param.param));
                         });

}  // namespace
}  // namespace lprcal
