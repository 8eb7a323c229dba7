// The transponder table read back (lprcal solve/report --previous): what
// format_table_csv writes reads to the same rows, and bad tables are refused
// with file, line and field.

#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "lprcal/error.h"
#include "lprcal/io.h"

namespace lprcal {
namespace {

std::string ErrorOf(const std::string& text) {
  try {
    parse_table_csv(text, "prev.csv");
  } catch (const InputError& e) {
    return e.what();
  }
  return "accepted";
}

TEST(TableCsv, ReadsWhatTheSolverWrites) {
  Survey survey;
  TransponderResult known;
  known.id = 1;
  known.x_m = 0.0;
  known.y_m = 0.0;
  known.z_m = 11.2;
  known.sigma_x_m = known.sigma_y_m = known.error_radius95_m = 0.0;
  known.ranges_used = 212;
  known.rms_residual_m = 0.0291;
  known.status = TransponderStatus::kKnown;
  TransponderResult ok = known;
  ok.id = 3;
  ok.x_m = 14.98765;
  ok.y_m = -12.0334;
  ok.sigma_x_m = 0.0121;
  ok.error_radius95_m = 0.0402;
  ok.ranges_rejected = 2;
  ok.status = TransponderStatus::kOk;
  TransponderResult unobservable;
  unobservable.id = 4;
  unobservable.z_m = 11.0;
  unobservable.ranges_used = 3;
  survey.transponders = {known, ok, unobservable};

  const std::vector<TransponderResult> rows =
      parse_table_csv(format_table_csv(survey), "table.csv");
  ASSERT_EQ(rows.size(), 3U);
  EXPECT_EQ(rows[0].status, TransponderStatus::kKnown);
  EXPECT_EQ(rows[1].id, 3);
  EXPECT_DOUBLE_EQ(rows[1].x_m, 14.9877);  // the table's 4 decimals
  EXPECT_DOUBLE_EQ(rows[1].y_m, -12.0334);
  EXPECT_DOUBLE_EQ(rows[1].error_radius95_m, 0.0402);
  EXPECT_EQ(rows[1].ranges_rejected, 2);
  EXPECT_EQ(rows[1].status, TransponderStatus::kOk);
  EXPECT_TRUE(std::isnan(rows[2].x_m));
  EXPECT_TRUE(std::isnan(rows[2].rms_residual_m));
  EXPECT_EQ(rows[2].status, TransponderStatus::kUnobservable);
}

TEST(TableCsv, OnlyIdAndPositionAreRequired) {
  const std::vector<TransponderResult> rows =
      parse_table_csv("# from the installation plan\ntransponder,y_m,x_m\n7,2.5,1.5\n8,,\n", "p");
  ASSERT_EQ(rows.size(), 2U);
  EXPECT_EQ(rows[0].x_m, 1.5);
  EXPECT_EQ(rows[0].y_m, 2.5);
  EXPECT_EQ(rows[0].status, TransponderStatus::kOk);
  EXPECT_EQ(rows[1].status, TransponderStatus::kUnobservable);
}

TEST(TableCsv, BadTablesAreNamed) {
  EXPECT_EQ(ErrorOf(""), "prev.csv: table has no transponders");
  EXPECT_EQ(ErrorOf("transponder,x_m,y_m\n"), "prev.csv: table has no transponders");
  EXPECT_EQ(ErrorOf("transponder,x_m\n1,2\n"),
            "prev.csv:1: field 'y_m': required column is missing from the header");
  EXPECT_EQ(ErrorOf("transponder,x_m,y_m\n1,2,\n"),
            "prev.csv:2: field 'y_m': missing value (x_m and y_m are given together)");
  EXPECT_EQ(ErrorOf("transponder,x_m,y_m,status\n1,2,3,fine\n"),
            "prev.csv:2: field 'status': expected known, ok, poor, unobservable, ambiguous or "
            "conflicting, got "
            "'fine'");
  EXPECT_EQ(ErrorOf("transponder,x_m,y_m\n1,2,3\n1,4,5\n"),
            "prev.csv:3: field 'transponder': transponder 1 appears twice (first on line 2)");
  EXPECT_EQ(ErrorOf("transponder,x_m,y_m\n1,2m,3\n"),
            "prev.csv:2: field 'x_m': expected a number, got '2m'");
}

}  // namespace
}  // namespace lprcal
