#include "daemon/core/avoidance.hpp"

#include <gtest/gtest.h>

#include "daemon/core/input_error.hpp"

namespace stereoflow {
namespace {

FlowCell cell(cv::Vec3f p, cv::Vec3f v = {0, 0, 0}, int count = 64) {
  FlowCell c;
  c.count = count;
  c.position_m = p;
  c.velocity_mps = v;
  return c;
}

TEST(Avoidance, PushesAwayFromAnObstacleInTheGroundPlane) {
  Avoidance av;
  AvoidanceResult r;
  // Obstacle ahead and to the right (x > 0), slightly below the camera.
  av.process({cell({1.0f, 0.5f, 2.0f})}, 1000, 1.0 / 30.0, r);
  EXPECT_GT(r.potential, 0.f);
  EXPECT_LT(r.direction[0], 0.f);           // go left
  EXPECT_LT(r.direction[2], 0.f);           // and back
  EXPECT_NEAR(r.direction[1], 0.f, 1e-6f);  // stays in the ground plane
  EXPECT_NEAR(cv::norm(r.direction), 1.0, 1e-5);
  // The paper's potential: count/area / (1 + dist).
  EXPECT_NEAR(r.potential, 64.f / 1000.f / (1.f + std::sqrt(1.f + 0.25f + 4.f)), 1e-6f);
}

TEST(Avoidance, ApproachingObstacleWeighsMoreThanReceding) {
  Avoidance::Params p;
  p.horizon_s = 1.0f;
  Avoidance av(p);
  AvoidanceResult coming, going;
  av.process({cell({0.f, 0.f, 3.f}, {0.f, 0.f, -1.5f})}, 1000, 0.033, coming);
  av.process({cell({0.f, 0.f, 3.f}, {0.f, 0.f, 1.5f})}, 1000, 0.033, going);
  EXPECT_GT(coming.potential, going.potential);
  EXPECT_GT(coming.magnitude, going.magnitude);
}

TEST(Avoidance, WeightsShapeTheDistance) {
  // With gamma = 0 depth does not count: near and far obstacles straight ahead are equal.
  Avoidance::Params p;
  p.gamma = 0.f;
  Avoidance av(p);
  AvoidanceResult a, b;
  av.process({cell({0.5f, 0.f, 1.f})}, 100, 0.033, a);
  av.process({cell({0.5f, 0.f, 8.f})}, 100, 0.033, b);
  EXPECT_NEAR(a.potential, b.potential, 1e-6f);
  Avoidance::Params bad;
  bad.alpha = bad.beta = bad.gamma = 0.f;
  EXPECT_THROW(Avoidance{bad}, InputError);
}

TEST(Avoidance, SymmetricSceneHasNoSidewaysPush) {
  Avoidance av;
  AvoidanceResult r;
  av.process({cell({-1.f, 0.f, 2.f}), cell({1.f, 0.f, 2.f}), FlowCell{}}, 1000, 0.033, r);
  EXPECT_NEAR(r.direction[0], 0.f, 1e-6f);
  EXPECT_LT(r.direction[2], 0.f);
  EXPECT_EQ(r.points, 128);
}

}  // namespace
}  // namespace stereoflow
