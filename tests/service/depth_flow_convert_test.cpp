// depth_flow_convert: odometry validation (errors name the field) and the packed grid.
#include "daemon/service/depth_flow_convert.hpp"

#include <cmath>
#include <cstring>
#include <limits>

#include <gtest/gtest.h>

#include "daemon/service/proto_convert.hpp"

namespace stereoflow {
namespace {

v1::OdometrySample* twist(v1::StreamOdometry& m, int64_t t, double vx, double wz) {
  v1::OdometrySample* s = m.add_samples();
  s->set_t_ns(t);
  s->mutable_twist()->mutable_linear_mps()->set_x(vx);
  s->mutable_twist()->mutable_angular_radps()->set_z(wz);
  return s;
}

void expect_error(const v1::StreamOdometry& m, int64_t last, const std::string& field,
                  v1::Error::Code code) {
  try {
    odometry_from_proto(m, last, 5'000);
    ADD_FAILURE() << "accepted; expected an error on " << field;
  } catch (const RequestError& e) {
    EXPECT_EQ(e.field(), field) << e.what();
    EXPECT_EQ(e.code(), code) << e.what();
  }
}

TEST(OdometryFromProto, AcceptsPosesAndTwistsInTimeOrder) {
  v1::StreamOdometry m;
  twist(m, 100, 0.5, 0.06);
  v1::OdometrySample* p = m.add_samples();
  p->set_t_ns(200);
  const cv::Matx44d T(1, 0, 0, 2000.0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0,
                      1);  // 2 km: odometry may drive far
  matx_to_proto(T, *p->mutable_pose()->mutable_m());
  twist(m, 0, 0.1, 0);  // 0 = now
  const auto out = odometry_from_proto(m, 50, 5'000);
  ASSERT_EQ(out.size(), 3u);
  EXPECT_FALSE(out[0].is_pose);
  EXPECT_DOUBLE_EQ(out[0].v_mps[0], 0.5);
  EXPECT_DOUBLE_EQ(out[0].omega_radps[2], 0.06);
  EXPECT_TRUE(out[1].is_pose);
  EXPECT_DOUBLE_EQ(out[1].T_odom_base(0, 3), 2000.0);
  EXPECT_EQ(out[2].t_ns, 5'000);
}

TEST(OdometryFromProto, RejectsBadSamplesNamingTheField) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  {
    v1::StreamOdometry m;
    expect_error(m, 0, "stream_odometry.samples", v1::Error::INVALID_ARGUMENT);
  }
  {
    v1::StreamOdometry m;
    twist(m, 100, 0.5, 0);
    twist(m, 200, nan, 0);
    expect_error(m, 0, "stream_odometry.samples[1].twist.linear_mps.x",
                 v1::Error::INVALID_ARGUMENT);
  }
  {
    v1::StreamOdometry m;
    twist(m, 100, 0.5, inf);
    expect_error(m, 0, "stream_odometry.samples[0].twist.angular_radps.z",
                 v1::Error::INVALID_ARGUMENT);
  }
  {
    v1::StreamOdometry m;  // not later than the one before in the request
    twist(m, 300, 0.5, 0);
    twist(m, 300, 0.5, 0);
    expect_error(m, 0, "stream_odometry.samples[1].t_ns", v1::Error::OUT_OF_RANGE);
  }
  {
    v1::StreamOdometry m;  // not later than what was accepted before
    twist(m, 100, 0.5, 0);
    expect_error(m, 100, "stream_odometry.samples[0].t_ns", v1::Error::OUT_OF_RANGE);
  }
  {
    v1::StreamOdometry m;
    twist(m, -5, 0.5, 0);
    expect_error(m, 0, "stream_odometry.samples[0].t_ns", v1::Error::OUT_OF_RANGE);
  }
  {
    v1::StreamOdometry m;
    twist(m, 100, 500.0, 0);
    expect_error(m, 0, "stream_odometry.samples[0].twist.linear_mps", v1::Error::OUT_OF_RANGE);
  }
  {
    v1::StreamOdometry m;
    m.add_samples()->set_t_ns(100);
    expect_error(m, 0, "stream_odometry.samples[0]", v1::Error::INVALID_ARGUMENT);
  }
  {
    v1::StreamOdometry m;
    v1::OdometrySample* p = m.add_samples();
    p->set_t_ns(100);
    for (int i = 0; i < 16; ++i) p->mutable_pose()->add_m(i % 5 == 0 ? 1.0 : 0.0);
    p->mutable_pose()->set_m(5, nan);
    expect_error(m, 0, "stream_odometry.samples[0].pose.m[5]", v1::Error::INVALID_ARGUMENT);
  }
}

TEST(DepthFlowGrid, PacksTheValidSamplesWithDeclaredFields) {
  DepthFlowFrame f;
  f.has_flow = true;
  const cv::Size size(32, 16);
  f.field.valid = cv::Mat::zeros(size, CV_8UC1);
  f.field.position_m = cv::Mat(size, CV_32FC3, cv::Scalar(1, 2, 3));
  f.field.motion_px = cv::Mat(size, CV_32FC3, cv::Scalar(0.5, -0.25, 0));
  f.relative.velocity_mps = cv::Mat(size, CV_32FC3, cv::Scalar(1.2, 0, -0.1));
  f.field.valid.at<uint8_t>(4, 4) = 255;    // on the grid (step 8 starts at 4)
  f.field.valid.at<uint8_t>(12, 20) = 255;  // on the grid
  f.field.valid.at<uint8_t>(5, 5) = 255;    // off the grid
  v1::PointCloud pc;
  depth_flow_grid_to_proto(f, 8, pc);
  ASSERT_EQ(pc.count(), 2u);
  ASSERT_EQ(pc.point_stride(), 40u);
  ASSERT_EQ(pc.fields_size(), kGridFields);
  EXPECT_EQ(pc.fields(8).name(), "du");
  EXPECT_EQ(pc.fields(8).offset(), 32u);
  ASSERT_EQ(pc.data().size(), 80u);
  float rec[kGridFields];
  std::memcpy(rec, pc.data().data() + 40, sizeof rec);
  EXPECT_FLOAT_EQ(rec[0], 20.f);    // u
  EXPECT_FLOAT_EQ(rec[1], 12.f);    // v
  EXPECT_FLOAT_EQ(rec[4], 3.f);     // z
  EXPECT_FLOAT_EQ(rec[5], 1.2f);    // vx
  EXPECT_FLOAT_EQ(rec[9], -0.25f);  // dv
  f.has_flow = false;               // the first frame has no flow: no samples
  depth_flow_grid_to_proto(f, 8, pc);
  EXPECT_EQ(pc.count(), 0u);
  EXPECT_TRUE(pc.data().empty());
}

TEST(DepthFlowFrameProto, ReportsOdometryAndTheRefinedEgoMotion) {
  DepthFlowFrame f;
  f.has_flow = true;
  f.disparity_px = cv::Mat(16, 32, CV_32F, cv::Scalar(1));
  f.relative.has_motion = true;
  f.relative.has_odometry = true;
  f.relative.refined = true;
  f.relative.odometry_motion.t = {0.0, 0.0, -0.017};
  f.relative.motion.t = {0.001, 0.0, -0.018};
  f.relative.correction_m = std::sqrt(2e-6);
  f.relative.correction_deg = 0.05;
  v1::DepthFlowFrame out;
  depth_flow_to_proto(f, 8, cv::Matx44d::eye(), false, out);
  const v1::EgoMotion& e = out.ego_motion();
  EXPECT_EQ(e.source(), "odometry");
  EXPECT_TRUE(e.has_odometry());
  EXPECT_TRUE(e.refined());
  EXPECT_DOUBLE_EQ(e.translation().x(), 0.001);
  EXPECT_DOUBLE_EQ(e.odometry_translation().z(), -0.017);
  ASSERT_EQ(e.odometry_rotation_size(), 9);
  EXPECT_DOUBLE_EQ(e.odometry_rotation(0), 1.0);
  EXPECT_DOUBLE_EQ(e.correction_m(), std::sqrt(2e-6));
  EXPECT_DOUBLE_EQ(e.correction_deg(), 0.05);
  // Estimated without odometry: no odometry fields.
  f.relative.has_odometry = false;
  f.relative.refined = false;
  f.relative.estimated = true;
  depth_flow_to_proto(f, 8, cv::Matx44d::eye(), false, out);
  EXPECT_EQ(out.ego_motion().source(), "estimated");
  EXPECT_FALSE(out.ego_motion().has_odometry());
  EXPECT_FALSE(out.ego_motion().refined());
  EXPECT_EQ(out.ego_motion().correction_deg(), 0.0);
}

// The objects topic carries what the tracker reports, as the evaluation scores it: confirmed
// and tentative tracks, each flagged.
TEST(ObjectsFrameProto, CarriesConfirmedAndTentativeTracksFlagged) {
  DepthFlowFrame f;
  TrackedObject confirmed, tentative;
  confirmed.id = 3;
  confirmed.confirmed = true;
  confirmed.age_frames = 7;
  confirmed.position_m = {0.5f, 0.1f, 4.0f};
  tentative.id = 9;
  tentative.confirmed = false;
  tentative.age_frames = 2;
  tentative.bbox_px = {100, 80, 30, 90};
  f.objects = {confirmed, tentative};
  f.detections.resize(2);
  v1::ObjectsFrame out;
  objects_to_proto(f, out);
  ASSERT_EQ(out.objects_size(), 2);
  EXPECT_EQ(out.objects(0).id(), 3u);
  EXPECT_TRUE(out.objects(0).confirmed());
  EXPECT_EQ(out.objects(0).age_frames(), 7u);
  EXPECT_FLOAT_EQ(static_cast<float>(out.objects(0).centroid().z()), 4.0f);
  EXPECT_EQ(out.objects(1).id(), 9u);
  EXPECT_FALSE(out.objects(1).confirmed());
  EXPECT_EQ(out.objects(1).bbox().height(), 90);
  EXPECT_EQ(out.detections(), 2u);
}

}  // namespace
}  // namespace stereoflow
