#include "daemon/io/tunables.hpp"

#include <limits>

#include <gtest/gtest.h>

namespace stereoflow {
namespace {

// The one check every outside setter (SetParams, control.yaml) applies, kind by kind, in order.
TEST(Tunables, CheckNamesEachProblemInOrder) {
  const Tunable* t = find_tunable("pipeline.stereo.match_threshold");
  ASSERT_NE(t, nullptr);
  ASSERT_TRUE(t->integer && t->live);
  EXPECT_TRUE(check_tunable_value(*t, 24).ok());
  EXPECT_EQ(check_tunable_value(*t, 24).message, "");
  EXPECT_EQ(check_tunable_value(*t, std::numeric_limits<double>::quiet_NaN()).kind,
            TunableProblem::kNotFinite);
  EXPECT_EQ(check_tunable_value(*t, t->max + 1).kind, TunableProblem::kOutOfRange);
  EXPECT_EQ(check_tunable_value(*t, t->min - 1).kind, TunableProblem::kOutOfRange);
  EXPECT_EQ(check_tunable_value(*t, 20.5).kind, TunableProblem::kNotInteger);
  EXPECT_NE(check_tunable_value(*t, 20.5).message.find("pipeline.stereo.match_threshold"),
            std::string::npos);
  // Out of range is reported before "not a whole number".
  EXPECT_EQ(check_tunable_value(*t, t->max + 0.5).kind, TunableProblem::kOutOfRange);

  const Tunable* restart = find_tunable("pipeline.pairing.max_skew_ms");
  ASSERT_NE(restart, nullptr);
  ASSERT_FALSE(restart->live);
  EXPECT_EQ(check_tunable_value(*restart, 5).kind, TunableProblem::kNotLive);
  // A bad value is named before the need for a restart.
  EXPECT_EQ(check_tunable_value(*restart, -1).kind, TunableProblem::kOutOfRange);
  EXPECT_EQ(tunable_value_problem(*restart, 5), check_tunable_value(*restart, 5).message);
}

}  // namespace
}  // namespace stereoflow
