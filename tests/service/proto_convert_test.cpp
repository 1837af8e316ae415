#include "daemon/service/proto_convert.hpp"

#include <cmath>
#include <cstring>
#include <limits>

#include <gtest/gtest.h>

namespace stereoflow {
namespace {

v1::SetRoi one_cone() {
  v1::SetRoi m;
  v1::RoiCone* c = m.add_cones();
  c->mutable_apex()->set_z(0.17);
  c->mutable_axis()->set_z(-1);
  c->set_half_angle_deg(30);
  c->set_length_m(0.3);
  v1::RoiBox* b = m.add_exclusions();
  b->mutable_min()->set_x(0.2);
  b->mutable_max()->set_x(0.4);
  b->mutable_max()->set_y(0.1);
  b->mutable_max()->set_z(0.3);
  b->set_apply(v1::ROI_APPLY_POINTS);
  return m;
}

RequestError error_of(const v1::SetRoi& m) {
  try {
    roi_from_proto(m, "set_roi");
  } catch (const RequestError& e) {
    return e;
  }
  ADD_FAILURE() << "no error";
  return RequestError(v1::Error::UNSPECIFIED, "", "");
}

TEST(RoiFromProto, ConvertsAndInheritsTheRequestApply) {
  v1::SetRoi m = one_cone();
  m.set_apply(v1::ROI_APPLY_IMAGE);
  const Roi roi = roi_from_proto(m, "set_roi");
  ASSERT_EQ(roi.cones.size(), 1u);
  EXPECT_EQ(roi.cones[0].apply, RoiApply::kImage);
  EXPECT_DOUBLE_EQ(roi.cones[0].apex[2], 0.17);
  ASSERT_EQ(roi.exclusions.size(), 1u);
  EXPECT_EQ(roi.exclusions[0].apply, RoiApply::kPoints);
}

TEST(RoiFromProto, RoundTripsThroughTheWire) {
  const Roi a = roi_from_proto(one_cone(), "set_roi");
  v1::SetRoi m;
  roi_to_proto(a, m);
  const Roi b = roi_from_proto(m, "set_roi");
  ASSERT_EQ(b.cones.size(), 1u);
  EXPECT_EQ(b.cones[0].axis, a.cones[0].axis);
  EXPECT_EQ(b.exclusions[0].max, a.exclusions[0].max);
  EXPECT_EQ(b.exclusions[0].apply, a.exclusions[0].apply);
}

TEST(RoiFromProto, MissingVectorNamesTheField) {
  v1::SetRoi m = one_cone();
  m.mutable_cones(0)->clear_apex();
  const RequestError e = error_of(m);
  EXPECT_EQ(e.code(), v1::Error::INVALID_ARGUMENT);
  EXPECT_EQ(e.field(), "set_roi.cones[0].apex");
}

TEST(RoiFromProto, NanIsRejectedWithItsPath) {
  v1::SetRoi m = one_cone();
  m.mutable_exclusions(0)->mutable_max()->set_y(std::numeric_limits<double>::quiet_NaN());
  const RequestError e = error_of(m);
  EXPECT_EQ(e.code(), v1::Error::INVALID_ARGUMENT);
  EXPECT_EQ(e.field(), "set_roi.exclusions[0].max.y");
  m = one_cone();
  m.mutable_cones(0)->set_length_m(std::numeric_limits<double>::infinity());
  EXPECT_EQ(error_of(m).field(), "set_roi.cones[0].length_m");
}

TEST(RoiFromProto, OutOfRangeAngleIsReportedByRoiValidate) {
  v1::SetRoi m = one_cone();
  m.mutable_cones(0)->set_half_angle_deg(95);
  const RequestError e = error_of(m);
  EXPECT_EQ(e.code(), v1::Error::OUT_OF_RANGE);
  EXPECT_EQ(e.field(), "set_roi.cones[0].half_angle_deg");
}

TEST(RoiFromProto, UnknownEnumValueAndTooManyVolumes) {
  v1::SetRoi m = one_cone();
  m.set_apply(static_cast<v1::RoiApply>(7));
  EXPECT_EQ(error_of(m).field(), "set_roi.apply");
  m = one_cone();
  for (int i = 0; i < kMaxRoiVolumes; ++i) *m.add_cones() = m.cones(0);
  EXPECT_EQ(error_of(m).code(), v1::Error::OUT_OF_RANGE);
}

google::protobuf::RepeatedField<double> field_of(const cv::Matx44d& T) {
  google::protobuf::RepeatedField<double> f;
  matx_to_proto(T, f);
  return f;
}

TEST(PoseFromProto, AcceptsARigidTransformAndRejectsOthers) {
  cv::Matx44d T = cv::Matx44d::eye();
  T(0, 0) = T(1, 1) = 0;
  T(0, 1) = -1;
  T(1, 0) = 1;  // 90 deg about z
  T(2, 3) = 0.5;
  EXPECT_EQ(pose_from_proto(field_of(T), "p"), T);

  cv::Matx44d scaled = T;
  scaled(0, 1) = -2;
  EXPECT_THROW(pose_from_proto(field_of(scaled), "p"), RequestError);
  cv::Matx44d mirrored = cv::Matx44d::eye();
  mirrored(2, 2) = -1;
  EXPECT_THROW(pose_from_proto(field_of(mirrored), "p"), RequestError);
  cv::Matx44d projective = cv::Matx44d::eye();
  projective(3, 0) = 0.1;
  EXPECT_THROW(pose_from_proto(field_of(projective), "p"), RequestError);

  google::protobuf::RepeatedField<double> short_one;
  short_one.Add(1);
  try {
    pose_from_proto(short_one, "set_camera_pose.t_world_camera");
    FAIL();
  } catch (const RequestError& e) {
    EXPECT_EQ(e.code(), v1::Error::INVALID_ARGUMENT);
    EXPECT_EQ(e.field(), "set_camera_pose.t_world_camera");
  }
  auto nan = field_of(T);
  nan.Set(5, std::nan(""));
  try {
    pose_from_proto(nan, "q");
    FAIL();
  } catch (const RequestError& e) {
    EXPECT_EQ(e.field(), "q[5]");
  }
}

TEST(PointsToProto, PacksXyzFloat32WithDeclaredLayout) {
  std::vector<cv::Point3f> pts = {{1, 2, 3}, {-0.5f, 0.25f, 4}};
  v1::PointCloud pc;
  points_to_proto(pts, pc);
  EXPECT_EQ(pc.count(), 2u);
  EXPECT_EQ(pc.point_stride(), 12u);
  ASSERT_EQ(pc.fields_size(), 3);
  EXPECT_EQ(pc.fields(2).name(), "z");
  EXPECT_EQ(pc.fields(2).offset(), 8u);
  EXPECT_EQ(pc.fields(2).type(), v1::PackedField::FLOAT32);
  ASSERT_EQ(pc.data().size(), 24u);
  float y1 = 0;
  std::memcpy(&y1, pc.data().data() + 12 + 4, 4);
  EXPECT_EQ(y1, 0.25f);
  pts.clear();
  points_to_proto(pts, pc);
  EXPECT_EQ(pc.count(), 0u);
  EXPECT_TRUE(pc.data().empty());
}

TEST(SummaryToProto, CopiesEveryField) {
  FlowSummary s;
  s.flow = true;
  s.n_points = 42;
  s.n_points_avg = 40;
  s.avg = {0.01, -0.02, 0.15};
  s.covariance(1, 2) = 3e-4;
  s.principal_axis = {0, 0, -1};
  s.width_m = 0.01;
  s.length_m = 0.1;
  s.image_extent_left = cv::Rect(10, 20, 30, 40);
  v1::FlowSummary m;
  summary_to_proto(s, m);
  EXPECT_TRUE(m.flow());
  EXPECT_EQ(m.n_points(), 42u);
  EXPECT_DOUBLE_EQ(m.avg().y(), -0.02);
  ASSERT_EQ(m.covariance_size(), 9);
  EXPECT_DOUBLE_EQ(m.covariance(5), 3e-4);
  EXPECT_EQ(m.image_extent_left().height(), 40);
  summary_to_proto(s, m);  // reused message: no growth
  EXPECT_EQ(m.covariance_size(), 9);
}

}  // namespace
}  // namespace stereoflow
