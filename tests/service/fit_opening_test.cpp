// FitOpening through the real daemon: the synthetic scene's receiver rim is fitted
// from the next pair, and the flow summaries then carry the position relative to it.
#include <cmath>

#include <gtest/gtest.h>

#include "daemon/sim/pouring_scene.hpp"
#include "daemon_harness.hpp"

namespace stereoflow {
namespace {

using stereoflow::testing::Daemon;
using stereoflow::testing::Subscriber;

v1::Request fit_request(double dx, double dy, double dz) {
  const PouringLayout L;  // the daemon's synthetic source uses the default layout
  v1::Request req;
  v1::FitOpening* m = req.mutable_fit_opening();
  m->set_circle_radius_m(L.receiver_radius_m);
  const double c = std::cos(4.0 * CV_PI / 180), s = std::sin(4.0 * CV_PI / 180);  // 4° tilt about x
  const double T[16] = {1, 0, 0,  L.receiver_centre_m[0] + dx,
                        0, c, -s, L.receiver_centre_m[1] + dy,
                        0, s, c,  L.receiver_centre_m[2] + L.rim_height_m + dz,
                        0, 0, 0,  1};
  for (double v : T) m->add_t_world_container(v);
  return req;
}

TEST(FitOpening, FitsTheSceneRimAndSummariesReportRelativePositions) {
  Daemon d("", "fitopening");
  ASSERT_TRUE(d.wait_ready()) << d.log();
  const PouringLayout L;
  v1::Reply r;
  v1::Request two_pairs = fit_request(0.015, -0.01, 0.008);
  two_pairs.mutable_fit_opening()->set_pairs(2);
  ASSERT_TRUE(d.request(two_pairs, r, std::chrono::milliseconds(20000))) << d.log();
  ASSERT_TRUE(r.has_fit_opening()) << r.error().message();
  const v1::FitOpeningReply& f = r.fit_opening();
  EXPECT_TRUE(f.fitted()) << f.reason();
  const double ex = f.centre().x() - L.receiver_centre_m[0],
               ey = f.centre().y() - L.receiver_centre_m[1],
               ez = f.centre().z() - (L.receiver_centre_m[2] + L.rim_height_m);
  // The live frames carry the stream and the moving container: a little looser than 2 mm.
  EXPECT_LT(std::sqrt(ex * ex + ey * ey + ez * ez), 0.003) << ex << " " << ey << " " << ez;
  EXPECT_GT(f.axis().z(), std::cos(1.5 * CV_PI / 180));
  EXPECT_EQ(f.t_world_container_size(), 16);
  EXPECT_GT(f.evaluations(), 0u);
  // Two pairs combined, with their spread and the trust measures of the fit.
  EXPECT_EQ(f.pairs(), 2u);
  EXPECT_LT(f.spread_centre_m(), 0.002);
  EXPECT_GT(f.margin(), 0.08);
  EXPECT_GT(f.stereo_support(), 0.5);
  EXPECT_GE(f.modes(), 1u);

  Subscriber sub(d.ctx(), d.pub_endpoint(), "flow");
  v1::FlowFrame frame;
  bool relative = false;
  for (int i = 0; i < 300 && !relative; ++i) {
    ASSERT_TRUE(sub.next_flow(frame)) << d.log();
    ASSERT_TRUE(frame.summary().opening_fitted());
    if (frame.summary().n_points_avg() > 0) {
      relative = true;
      EXPECT_NEAR(frame.summary().avg_rel_opening().x(), frame.summary().avg().x() - f.centre().x(),
                  1e-9);
      EXPECT_NEAR(frame.summary().avg_rel_opening().z(), frame.summary().avg().z() - f.centre().z(),
                  1e-9);
    }
  }
  EXPECT_TRUE(relative) << "no summary with an average flow position";

  // The snapshot draws the fitted rim: a closed polyline at the fitted size about the centre.
  v1::Request snap;
  snap.mutable_get_snapshot();
  v1::Reply snap_reply;  // r still holds the fit
  ASSERT_TRUE(d.request(snap, snap_reply, std::chrono::milliseconds(20000))) << d.log();
  ASSERT_TRUE(snap_reply.has_snapshot()) << snap_reply.error().message();
  const auto& rim = snap_reply.snapshot().opening();
  ASSERT_GE(rim.size(), 3 * 16);
  ASSERT_EQ(rim.size() % 3, 0);
  for (int i = 0; i < rim.size(); i += 3) {
    const double dx = rim[i] - f.centre().x(), dy = rim[i + 1] - f.centre().y(),
                 dz = rim[i + 2] - f.centre().z();
    EXPECT_NEAR(std::sqrt(dx * dx + dy * dy + dz * dz), L.receiver_radius_m * f.scale(), 1e-6);
  }

  // A bad polyline is rejected with the field named.
  v1::Request bad = fit_request(0, 0, 0);
  for (double v : {0.0, 0.0, 0.0, 0.1, 0.0, 0.0}) bad.mutable_fit_opening()->add_polyline(v);
  ASSERT_TRUE(d.request(bad, r));
  ASSERT_TRUE(r.has_error());
  EXPECT_EQ(r.error().field(), "fit_opening.polyline");
  v1::Request many = fit_request(0, 0, 0);
  many.mutable_fit_opening()->set_pairs(11);
  ASSERT_TRUE(d.request(many, r));
  ASSERT_TRUE(r.has_error());
  EXPECT_EQ(r.error().field(), "fit_opening.pairs");
  EXPECT_EQ(d.stop(), 0) << d.log();
}

}  // namespace
}  // namespace stereoflow
