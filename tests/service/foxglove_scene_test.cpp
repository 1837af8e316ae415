// The Foxglove server's converters on their own: FoxgloveScene (the volumes in force, read from a
// real ServiceState, and a summary's markers as foxglove.SceneUpdate) and FoxgloveImages (the
// hand-over at the image rate, JPEG with the mask overlay, calibration and transforms).
#include <chrono>
#include <cmath>
#include <map>
#include <memory>
#include <thread>

#include <gtest/gtest.h>
#include <opencv2/core/quaternion.hpp>
#include <opencv2/imgcodecs.hpp>

#include "daemon/service/foxglove_images.hpp"
#include "daemon/service/foxglove_scene.hpp"
#include "daemon/service/service.hpp"
#include "foxglove/CameraCalibration.pb.h"
#include "foxglove/CompressedImage.pb.h"
#include "foxglove/FrameTransform.pb.h"
#include "wait_scale.hpp"

namespace stereoflow {
namespace {

using namespace std::chrono_literals;

cv::Matx44d translation(double x, double y, double z) {
  return {1, 0, 0, x, 0, 1, 0, y, 0, 0, 1, z, 0, 0, 0, 1};
}

std::map<std::string, foxglove::SceneEntity> entities(const std::string& bytes) {
  foxglove::SceneUpdate u;
  EXPECT_TRUE(u.ParseFromString(bytes));
  std::map<std::string, foxglove::SceneEntity> out;
  for (const auto& e : u.entities()) {
    EXPECT_EQ(e.frame_id(), "world");
    EXPECT_TRUE(out.emplace(e.id(), e).second) << "two entities " << e.id();
  }
  return out;
}

bool deletes(const std::string& bytes, const std::string& id) {
  foxglove::SceneUpdate u;
  EXPECT_TRUE(u.ParseFromString(bytes));
  for (const auto& d : u.deletions())
    if (d.type() == foxglove::SceneEntityDeletion::MATCHING_ID && d.id() == id) return true;
  return false;
}

void expect_at(const foxglove::Pose& p, double x, double y, double z) {
  EXPECT_NEAR(p.position().x(), x, 1e-9);
  EXPECT_NEAR(p.position().y(), y, 1e-9);
  EXPECT_NEAR(p.position().z(), z, 1e-9);
}

// The pose's +z axis in the world.
cv::Vec3d z_axis(const foxglove::Pose& p) {
  const cv::Quatd q(p.orientation().w(), p.orientation().x(), p.orientation().y(),
                    p.orientation().z());
  return q.toRotMat3x3() * cv::Vec3d(0, 0, 1);
}

class FoxgloveConverters : public ::testing::Test {
 protected:
  void SetUp() override {
    rect_ = std::make_shared<const Rectifier>(rig_calibration(config_));
    state_ = std::make_unique<ServiceState>(config_, rect_);
  }
  DaemonConfig config_;
  std::shared_ptr<const Rectifier> rect_;
  std::unique_ptr<ServiceState> state_;
};

TEST_F(FoxgloveConverters, SceneDrawsTheVolumesTheContainerTheOpeningAndTheMarkers) {
  Roi roi;
  RoiCone cone;
  cone.apex = {0, 0, 0.3};
  cone.axis = {0, 0, -1};
  cone.half_angle_deg = 30;
  cone.length_m = 0.2;
  roi.cones.push_back(cone);
  RoiCone sideways = cone;
  sideways.axis = {1, 0, 0};
  roi.cones.push_back(sideways);
  RoiBox box;
  box.min = {-0.1, -0.1, 0};
  box.max = {0.1, 0.1, 0.05};
  roi.boxes.push_back(box);
  RoiBox ex;
  ex.min = {0.2, 0, 0};
  ex.max = {0.3, 0.1, 0.1};
  roi.exclusions.push_back(ex);
  state_->set_roi(roi);
  auto container = std::make_shared<SourceContainerModel>();
  container->box_min = {-0.02, -0.02, 0};
  container->box_max = {0.02, 0.02, 0.1};
  container->spout = {0.02, 0, 0.1};
  state_->set_source_container(container);
  auto opening = std::make_shared<ServiceState::Opening>();
  opening->shape = OpeningShape::circle(0.05, 16);
  opening->fit.fitted = true;
  opening->fit.T_world_container = translation(0.1, 0, 0.05);
  opening->fit.scale = 1.2;
  state_->set_opening(opening);
  v1::FlowSummary s;
  s.set_n_points_avg(10);
  s.mutable_avg()->set_x(0.01);
  s.mutable_avg()->set_y(0.02);
  s.mutable_avg()->set_z(0.15);
  s.mutable_flow_dynamics()->set_landing_valid(true);
  s.mutable_flow_dynamics()->mutable_landing_point()->set_x(0.1);
  s.mutable_flow_dynamics()->mutable_landing_point()->set_z(0.05);

  FoxgloveScene scene(*state_);
  EXPECT_TRUE(scene.changed());
  std::string bytes;
  scene.update(1'123'456'789, &s, bytes);
  EXPECT_FALSE(scene.changed());
  auto e = entities(bytes);
  ASSERT_EQ(e.count("roi"), 1u);
  EXPECT_EQ(e["roi"].timestamp().seconds(), 1);
  EXPECT_EQ(e["roi"].timestamp().nanos(), 123'456'789);
  // The cones: the box spans the length below the apex, its +z towards the apex (scale 0).
  ASSERT_EQ(e["roi"].cylinders_size(), 2);
  const auto& c0 = e["roi"].cylinders(0);
  expect_at(c0.pose(), 0, 0, 0.2);
  const double d = 2 * 0.2 * std::tan(30 * CV_PI / 180);
  EXPECT_NEAR(c0.size().x(), d, 1e-9);
  EXPECT_NEAR(c0.size().y(), d, 1e-9);
  EXPECT_NEAR(c0.size().z(), 0.2, 1e-9);
  EXPECT_EQ(c0.top_scale(), 0.0);
  EXPECT_EQ(c0.bottom_scale(), 1.0);
  EXPECT_LT(cv::norm(z_axis(c0.pose()) - cv::Vec3d(0, 0, 1)), 1e-9);
  const auto& c1 = e["roi"].cylinders(1);
  expect_at(c1.pose(), 0.1, 0, 0.3);
  EXPECT_LT(cv::norm(z_axis(c1.pose()) - cv::Vec3d(-1, 0, 0)), 1e-9);
  ASSERT_EQ(e["roi"].cubes_size(), 1);
  expect_at(e["roi"].cubes(0).pose(), 0, 0, 0.025);
  EXPECT_NEAR(e["roi"].cubes(0).size().x(), 0.2, 1e-12);
  EXPECT_NEAR(e["roi"].cubes(0).size().z(), 0.05, 1e-12);
  ASSERT_EQ(e["exclusions"].cubes_size(), 1);
  expect_at(e["exclusions"].cubes(0).pose(), 0.25, 0.05, 0.05);
  // The container (at the world's origin: no pose streamed) and its spout.
  ASSERT_EQ(e["source_container"].cubes_size(), 1);
  expect_at(e["source_container"].cubes(0).pose(), 0, 0, 0.05);
  ASSERT_EQ(e["source_container"].spheres_size(), 1);
  expect_at(e["source_container"].spheres(0).pose(), 0.02, 0, 0.1);
  // The rim: 16 points, 1.2 x 5 cm about the fitted centre, in its plane.
  ASSERT_EQ(e["opening"].lines_size(), 1);
  const auto& rim = e["opening"].lines(0);
  EXPECT_EQ(rim.type(), foxglove::LinePrimitive::LINE_LOOP);
  ASSERT_EQ(rim.points_size(), 16);
  for (const auto& p : rim.points()) {
    EXPECT_NEAR(std::hypot(p.x() - 0.1, p.y()), 0.06, 1e-9);
    EXPECT_NEAR(p.z(), 0.05, 1e-9);
  }
  // The average flow position and the landing point.
  ASSERT_EQ(e["flow"].spheres_size(), 2);
  expect_at(e["flow"].spheres(0).pose(), 0.01, 0.02, 0.15);
  expect_at(e["flow"].spheres(1).pose(), 0.1, 0, 0.05);

  // No container, no opening: their entities are deleted; no average without points.
  state_->set_source_container(nullptr);
  state_->set_opening(nullptr);
  EXPECT_TRUE(scene.changed());
  s.set_n_points_avg(0);
  s.mutable_flow_dynamics()->set_landing_valid(false);
  scene.update(2'000'000'000, &s, bytes);
  e = entities(bytes);
  EXPECT_EQ(e.count("source_container"), 0u);
  EXPECT_EQ(e.count("opening"), 0u);
  EXPECT_TRUE(deletes(bytes, "source_container"));
  EXPECT_TRUE(deletes(bytes, "opening"));
  EXPECT_EQ(e["flow"].spheres_size(), 0);
  EXPECT_EQ(e["roi"].cylinders_size(), 2);

  // A cone in the container's frame goes where the container's pose stream puts it.
  Roi held;
  RoiCone in_container = cone;
  in_container.apex = {0, 0, 0};
  in_container.frame = RoiFrame::kContainer;
  held.cones.push_back(in_container);
  state_->set_roi(held);
  state_->add_container_pose(3'000'000'000, translation(0.5, 0, 0));
  scene.update(3'000'000'000, nullptr, bytes);
  e = entities(bytes);
  ASSERT_EQ(e["roi"].cylinders_size(), 1);
  expect_at(e["roi"].cylinders(0).pose(), 0.5, 0, -0.1);
}

TEST_F(FoxgloveConverters, ImagesComeAtTheRateAsJpegWithTheMaskTheirCalibrationAndTransforms) {
  FoxgloveConfig fc;
  fc.image_rate_hz = 10;
  fc.image_overlay = true;
  FoxgloveImages images(fc, rect_);
  const cv::Size size = rect_->size();
  cv::Mat left(size, CV_8UC1, cv::Scalar(100)), right(size, CV_8UC1, cv::Scalar(120));
  cv::Mat flow(size, CV_8UC1, cv::Scalar(0));
  flow(cv::Rect(40, 40, 64, 64)).setTo(255);
  const cv::Matx44d pose = translation(0.3, -0.2, 0.5);
  EXPECT_FALSE(images.offer(left, right, flow, flow, 1, 1, pose)) << "nobody wants them";
  images.set_wanted(true);

  // One second of pairs at 60 FPS, each taken pair encoded before the next is offered: 10.
  int taken = 0;
  FoxgloveImages::Encoded e;
  for (int k = 0; k < 60; ++k) {
    const int64_t t = 1'000'000'000 + k * 16'666'667LL;
    if (!images.offer(left, right, flow, flow, t, t + 1000, pose)) continue;
    ++taken;
    const auto until = std::chrono::steady_clock::now() + testing::scaled(5s);
    while (!images.take(e) && std::chrono::steady_clock::now() < until)
      std::this_thread::sleep_for(1ms);
    ASSERT_EQ(images.encoded(), static_cast<uint64_t>(taken));
    EXPECT_EQ(e.t_ns[0], t);
    EXPECT_EQ(e.t_ns[1], t + 1000);
  }
  EXPECT_EQ(taken, 10);
  EXPECT_EQ(images.skipped_busy(), 0u);

  // The left image: a JPEG of the frame, red where the mask is.
  foxglove::CompressedImage img;
  ASSERT_TRUE(img.ParseFromString(e.image[0]));
  EXPECT_EQ(img.format(), "jpeg");
  EXPECT_EQ(img.frame_id(), "rectified_left");
  const std::vector<uint8_t> jpeg(img.data().begin(), img.data().end());
  const cv::Mat bgr = cv::imdecode(jpeg, cv::IMREAD_COLOR);
  ASSERT_EQ(bgr.size(), size);
  const cv::Vec3b in = bgr.at<cv::Vec3b>(72, 72), out = bgr.at<cv::Vec3b>(200, 200);
  EXPECT_GT(in[2], 200);
  EXPECT_LT(in[1], 80);
  EXPECT_NEAR(out[2], 100, 6);
  EXPECT_NEAR(out[1], 100, 6);

  // Its calibration: the rectified camera, no distortion.
  foxglove::CameraCalibration cal;
  ASSERT_TRUE(cal.ParseFromString(e.calibration[1]));
  EXPECT_EQ(cal.frame_id(), "rectified_right");
  EXPECT_EQ(cal.width(), static_cast<uint32_t>(size.width));
  ASSERT_EQ(cal.k_size(), 9);
  ASSERT_EQ(cal.p_size(), 12);
  EXPECT_EQ(cal.k(0), rect_->P2()(0, 0));
  EXPECT_EQ(cal.k(2), rect_->P2()(0, 2));
  EXPECT_EQ(cal.p(3), 0.0);
  for (double v : cal.d()) EXPECT_EQ(v, 0.0);

  // The frames: world -> camera_left at the pose given, then the right camera at the baseline.
  foxglove::FrameTransform tf[4];
  for (int i = 0; i < 4; ++i) ASSERT_TRUE(tf[i].ParseFromString(e.transforms[i]));
  EXPECT_EQ(tf[0].parent_frame_id(), "world");
  EXPECT_EQ(tf[0].child_frame_id(), "camera_left");
  EXPECT_NEAR(tf[0].translation().x(), 0.3, 1e-12);
  EXPECT_NEAR(tf[0].translation().z(), 0.5, 1e-12);
  EXPECT_NEAR(tf[0].rotation().w(), 1.0, 1e-12);
  EXPECT_EQ(tf[1].child_frame_id(), "camera_right");
  const StereoCalibration& cal_rig = rect_->calibration();
  EXPECT_NEAR(std::hypot(tf[1].translation().x(), tf[1].translation().y(), tf[1].translation().z()),
              cv::norm(cal_rig.T), 1e-9);
  EXPECT_EQ(tf[2].child_frame_id(), "rectified_left");
  EXPECT_EQ(tf[3].parent_frame_id(), "camera_right");
  EXPECT_EQ(tf[3].child_frame_id(), "rectified_right");
}

}  // namespace
}  // namespace stereoflow
