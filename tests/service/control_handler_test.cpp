#include "daemon/service/control_handler.hpp"

#include <filesystem>
#include <functional>
#include <limits>
#include <random>

#include <gtest/gtest.h>

#include "daemon/io/sequence.hpp"
#include "daemon/service/proto_convert.hpp"
#include "daemon/service/service.hpp"

namespace stereoflow {
namespace {

namespace fs = std::filesystem;

// A real ServiceState for the synthetic rig (no threads: requests act on the shared state the
// loop reads).
class ControlHandlerTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    DaemonConfig c;
    calib_ = new StereoCalibration(rig_calibration(c));
  }
  static void TearDownTestSuite() { delete calib_; }

  void SetUp() override {
    root_ = fs::temp_directory_path() / ("sf_control_" + std::to_string(::getpid()));
    fs::remove_all(root_);
    fs::create_directories(root_);
    DaemonConfig c;
    c.service.recordings_dir = root_.string();
    c.service.snapshot_timeout_s = 0.01;
    state_ = std::make_unique<ServiceState>(c, std::make_shared<const Rectifier>(*calib_));
    handler_ = std::make_unique<ControlHandler>(*state_);
  }
  void TearDown() override {
    state_->recorder().stop();
    fs::remove_all(root_);
  }

  v1::Reply call(const v1::Request& req) {
    std::string bytes, reply_bytes;
    req.SerializeToString(&bytes);
    handler_->handle(bytes.data(), bytes.size(), reply_bytes);
    v1::Reply r;
    EXPECT_TRUE(r.ParseFromString(reply_bytes));
    return r;
  }

  static v1::Request roi_request() {
    v1::Request req;
    req.set_request_id(7);
    v1::RoiCone* c = req.mutable_set_roi()->add_cones();
    c->mutable_apex()->set_z(0.2);
    c->mutable_axis()->set_z(-1);
    c->set_half_angle_deg(20);
    c->set_length_m(0.25);
    return req;
  }

  static StereoCalibration* calib_;
  fs::path root_;
  std::unique_ptr<ServiceState> state_;
  std::unique_ptr<ControlHandler> handler_;
};
StereoCalibration* ControlHandlerTest::calib_ = nullptr;

TEST_F(ControlHandlerTest, GarbageGetsAnErrorAndChangesNothing) {
  std::mt19937 rng(3);
  std::string reply_bytes;
  int errors = 0, valid = 0;
  for (int i = 0; i < 300; ++i) {
    std::string junk(static_cast<size_t>(rng() % 64), '\0');
    for (char& ch : junk) ch = static_cast<char>(rng());
    handler_->handle(junk.data(), junk.size(), reply_bytes);
    v1::Reply r;
    ASSERT_TRUE(r.ParseFromString(reply_bytes));
    // Random bytes can, rarely, spell a real request; everything else must be refused.
    v1::Request as_request;
    const bool is_request =
        as_request.ParseFromString(junk) && as_request.kind_case() != v1::Request::KIND_NOT_SET;
    if (!is_request) {
      ASSERT_TRUE(r.has_error()) << i;
      EXPECT_FALSE(r.error().message().empty());
    }
    errors += r.has_error();
    valid += is_request;
  }
  EXPECT_GE(errors, 300 - valid);
  EXPECT_GT(errors, 250);
  EXPECT_EQ(state_->control_requests.load(), 300u);
  EXPECT_EQ(state_->control_errors.load(), static_cast<uint64_t>(errors));
}

TEST_F(ControlHandlerTest, EmptyAndUnknownKinds) {
  v1::Request empty;
  EXPECT_EQ(call(empty).error().code(), v1::Error::UNKNOWN_REQUEST);
  // Field 99 of Request: a kind from a newer client.
  const std::string future = std::string("\x9a\x06\x00", 3);
  std::string reply_bytes;
  handler_->handle(future.data(), future.size(), reply_bytes);
  v1::Reply r;
  ASSERT_TRUE(r.ParseFromString(reply_bytes));
  EXPECT_EQ(r.error().code(), v1::Error::UNKNOWN_REQUEST);
  EXPECT_NE(r.error().message().find("newer"), std::string::npos) << r.error().message();
}

TEST_F(ControlHandlerTest, SetRoiReturnsAVersionAndRejectsBadOnesWithoutChange) {
  v1::Reply r = call(roi_request());
  ASSERT_TRUE(r.has_set_roi()) << r.error().message();
  EXPECT_EQ(r.request_id(), 7u);
  EXPECT_EQ(r.set_roi().roi_version(), 1u);
  EXPECT_EQ(state_->roi().cones.size(), 1u);

  v1::Request bad = roi_request();
  bad.mutable_set_roi()->mutable_cones(0)->set_half_angle_deg(
      std::numeric_limits<double>::quiet_NaN());
  r = call(bad);
  ASSERT_TRUE(r.has_error());
  EXPECT_EQ(r.error().code(), v1::Error::INVALID_ARGUMENT);
  EXPECT_EQ(r.error().field(), "set_roi.cones[0].half_angle_deg");
  EXPECT_EQ(state_->roi_version(), 1u);

  v1::Request clear;
  clear.mutable_clear_roi();
  r = call(clear);
  EXPECT_EQ(r.clear_roi().roi_version(), 2u);
  EXPECT_TRUE(state_->roi().empty());
}

TEST_F(ControlHandlerTest, SetParamsIsCheckedAndAllOrNothing) {
  v1::Request req;
  auto* p = req.mutable_set_params()->add_params();
  p->set_name("pipeline.stereo.match_treshold");
  p->set_value(20);
  v1::Reply r = call(req);
  EXPECT_EQ(r.error().code(), v1::Error::NOT_FOUND);
  EXPECT_NE(r.error().message().find("did you mean 'pipeline.stereo.match_threshold'"),
            std::string::npos)
      << r.error().message();

  p->set_name("pipeline.stereo.match_threshold");
  p->set_value(20.5);
  EXPECT_EQ(call(req).error().code(), v1::Error::INVALID_ARGUMENT);
  p->set_value(std::numeric_limits<double>::infinity());
  EXPECT_EQ(call(req).error().code(), v1::Error::INVALID_ARGUMENT);
  p->set_value(-3);
  r = call(req);
  EXPECT_EQ(r.error().code(), v1::Error::OUT_OF_RANGE);
  EXPECT_EQ(r.error().field(), "set_params.params[0].value");

  // A good value next to a bad one: nothing changes.
  const uint64_t v0 = state_->params_version();
  p->set_value(24);
  auto* q = req.mutable_set_params()->add_params();
  q->set_name("pipeline.pairing.max_skew_ms");
  q->set_value(5);
  r = call(req);
  EXPECT_EQ(r.error().code(), v1::Error::FAILED_PRECONDITION);
  EXPECT_EQ(r.error().field(),
            "set_params.params[1].name");  // a restart key: its name is the problem
  EXPECT_EQ(state_->params_version(), v0);
  EXPECT_NE(state_->params().pipeline.stereo.match_threshold, 24);

  req.mutable_set_params()->mutable_params()->RemoveLast();
  r = call(req);
  ASSERT_TRUE(r.has_set_params()) << r.error().message();
  EXPECT_EQ(state_->params().pipeline.stereo.match_threshold, 24);
  EXPECT_GT(state_->params_version(), v0);

  // A combination the rig cannot use.
  v1::Request both;
  auto* a = both.mutable_set_params()->add_params();
  a->set_name("pipeline.stereo.min_depth_m");
  a->set_value(2.0);
  auto* b = both.mutable_set_params()->add_params();
  b->set_name("pipeline.stereo.max_depth_m");
  b->set_value(1.0);
  EXPECT_EQ(call(both).error().code(), v1::Error::OUT_OF_RANGE);
}

TEST_F(ControlHandlerTest, GetConfigListsTheTunables) {
  v1::Request req;
  req.mutable_get_config();
  const v1::Reply r = call(req);
  ASSERT_TRUE(r.has_config());
  EXPECT_NE(r.config().yaml().find("pub_endpoint"), std::string::npos);
  bool found = false;
  for (const auto& p : r.config().params())
    found = found || p.name() == "pipeline.stereo_decimation";
  EXPECT_TRUE(found);
}

TEST_F(ControlHandlerTest, CameraPoseIsValidatedAndHeld) {
  v1::Request req;
  auto* m = req.mutable_set_camera_pose();
  m->set_t_ns(1000);
  matx_to_proto(cv::Matx44d::eye(), *m->mutable_t_world_camera());
  EXPECT_EQ(call(req).set_camera_pose().poses_held(), 1u);
  EXPECT_TRUE(state_->pose_streamed());
  m->set_t_world_camera(0, 2.0);  // not a rotation
  EXPECT_EQ(call(req).error().code(), v1::Error::OUT_OF_RANGE);
  m->set_t_ns(-5);
  EXPECT_EQ(call(req).error().field(), "set_camera_pose.t_ns");
}

// Each invalid field of a SetSourceContainer gets its own error (code and field path) and
// changes nothing; a valid one and a clear bump the version; the pose stream is held.
TEST_F(ControlHandlerTest, SourceContainerIsValidatedFieldByField) {
  v1::Request ok;
  auto* m = ok.mutable_set_source_container();
  m->mutable_box()->mutable_min()->set_x(-0.04);
  m->mutable_box()->mutable_min()->set_y(-0.03);
  m->mutable_box()->mutable_min()->set_z(-0.06);
  m->mutable_box()->mutable_max()->set_x(0.04);
  m->mutable_box()->mutable_max()->set_y(0.03);
  m->mutable_box()->mutable_max()->set_z(0.06);
  m->mutable_spout()->set_x(0.04);
  m->mutable_spout()->set_z(0.06);
  v1::Reply r = call(ok);
  ASSERT_TRUE(r.has_set_source_container()) << r.error().message();
  EXPECT_EQ(r.set_source_container().container_version(), 1u);
  std::shared_ptr<const SourceContainerModel> held;
  uint64_t v = 0;
  ASSERT_TRUE(state_->source_container_if_changed(0, held, v));
  ASSERT_TRUE(held);
  EXPECT_EQ(held->margin_px,
            SourceContainerModel::kDefaultMarginPx);  // absent: the documented defaults
  EXPECT_EQ(held->keep_radius_m, SourceContainerModel::kDefaultKeepRadiusM);
  EXPECT_EQ(held->keep_length_m, SourceContainerModel::kDefaultKeepLengthM);
  EXPECT_EQ(held->exit_velocity, cv::Vec3d(0, 0, 0));
  const auto expect_error = [&](const std::function<void(v1::SetSourceContainer&)>& edit,
                                v1::Error::Code code, const std::string& field) {
    v1::Request req = ok;
    edit(*req.mutable_set_source_container());
    const v1::Reply e = call(req);
    EXPECT_EQ(e.error().code(), code) << field << ": " << e.error().message();
    EXPECT_EQ(e.error().field(), field) << e.error().message();
  };
  using C = v1::SetSourceContainer;
  const auto INVALID = v1::Error::INVALID_ARGUMENT;
  const auto RANGE = v1::Error::OUT_OF_RANGE;
  expect_error([](C& c) { c.clear_box(); }, INVALID, "set_source_container.shape");
  expect_error([](C& c) { c.clear_spout(); }, INVALID, "set_source_container.spout");
  expect_error([](C& c) { c.mutable_box()->mutable_min()->set_y(NAN); }, INVALID,
               "set_source_container.box.min.y");
  expect_error([](C& c) { c.mutable_box()->clear_max(); }, INVALID, "set_source_container.box.max");
  expect_error([](C& c) { c.mutable_box()->mutable_max()->set_z(-0.06); }, RANGE,
               "set_source_container.box");
  expect_error([](C& c) { c.set_margin_px(-1); }, RANGE, "set_source_container.margin_px");
  expect_error([](C& c) { c.set_margin_m(INFINITY); }, INVALID, "set_source_container.margin_m");
  expect_error([](C& c) { c.set_keep_radius_m(0); }, RANGE, "set_source_container.keep_radius_m");
  expect_error([](C& c) { c.set_keep_length_m(2); }, RANGE, "set_source_container.keep_length_m");
  expect_error([](C& c) { c.mutable_exit_velocity()->set_y(20); }, RANGE,
               "set_source_container.exit_velocity");
  expect_error([](C& c) { c.mutable_exit_velocity()->set_x(NAN); }, INVALID,
               "set_source_container.exit_velocity.x");
  expect_error([](C& c) { c.mutable_spout()->set_x(50); }, RANGE, "set_source_container.spout");
  expect_error([](C& c) { c.mutable_cylinder()->set_z_max_m(0.1); }, RANGE,
               "set_source_container.cylinder.radius_m");
  expect_error(
      [](C& c) {
        c.mutable_cylinder()->set_radius_m(0.03);
        c.mutable_cylinder()->set_z_min_m(0.1);
      },
      RANGE, "set_source_container.cylinder");
  expect_error(
      [](C& c) {
        for (double x : {0.0, 0.0, 0.1, 0.0, 0.1}) c.mutable_prism()->add_polygon(x);
      },
      INVALID, "set_source_container.prism.polygon");
  expect_error(
      [](C& c) {
        for (double x : {0.0, 0.0, 0.1, 0.0, 0.02, 0.01, 0.0, 0.1})
          c.mutable_prism()->add_polygon(x);
        c.mutable_prism()->set_z_max_m(0.1);
      },
      RANGE, "set_source_container.prism.polygon");
  EXPECT_EQ(state_->container_version(), 1u) << "a rejected request changed the container";
  v1::Request clear;
  clear.mutable_clear_source_container();
  EXPECT_EQ(call(clear).clear_source_container().container_version(), 2u);
  ASSERT_TRUE(state_->source_container_if_changed(1, held, v));
  EXPECT_FALSE(held);

  v1::Request pose;
  auto* p = pose.mutable_set_container_pose();
  p->set_t_ns(1000);
  cv::Matx44d T = cv::Matx44d::eye();
  T(0, 3) = 0.1;
  matx_to_proto(T, *p->mutable_t_world_container());
  EXPECT_EQ(call(pose).set_container_pose().poses_held(), 1u);
  T(0, 3) = 0.3;
  p->set_t_ns(3000);
  matx_to_proto(T, *p->mutable_t_world_container());
  EXPECT_EQ(call(pose).set_container_pose().poses_held(), 2u);
  EXPECT_NEAR(state_->container_pose_at(1500)(0, 3), 0.15, 1e-12);
  EXPECT_FALSE(state_->pose_streamed()) << "the container's poses are not the camera's";
  p->set_t_world_container(0, 2.0);
  EXPECT_EQ(call(pose).error().field(), "set_container_pose.t_world_container");
  p->set_t_ns(-5);
  EXPECT_EQ(call(pose).error().field(), "set_container_pose.t_ns");
  // A cone in the container frame; an unknown frame value is refused.
  v1::Request roi = roi_request();
  roi.mutable_set_roi()->mutable_cones(0)->set_frame(v1::ROI_FRAME_CONTAINER);
  EXPECT_TRUE(call(roi).has_set_roi());
  EXPECT_EQ(state_->roi().cones[0].frame, RoiFrame::kContainer);
  roi.mutable_set_roi()->mutable_cones(0)->set_frame(static_cast<v1::RoiFrame>(7));
  EXPECT_EQ(call(roi).error().field(), "set_roi.cones[0].frame");
}

TEST_F(ControlHandlerTest, LatestFlowAnswersAtOnceEvenBeforeAnyResult) {
  v1::Request req;
  req.mutable_get_latest_flow();
  v1::Reply r = call(req);
  ASSERT_TRUE(r.has_latest_flow());
  EXPECT_FALSE(r.latest_flow().available());

  v1::FlowFrame f;
  f.mutable_header()->set_sequence(12);
  f.mutable_points()->set_data(std::string(24, 'x'));
  f.mutable_points()->set_count(2);
  f.mutable_points()->set_point_stride(12);
  f.mutable_summary()->set_n_points(2);
  state_->set_latest_flow(f.SerializeAsString());
  r = call(req);
  EXPECT_TRUE(r.latest_flow().available());
  EXPECT_EQ(r.latest_flow().frame().header().sequence(), 12u);
  // Without points the cloud is consistently empty: count 0 with no data (not count 2 and an
  // empty blob); the summary still says how many points there were.
  EXPECT_TRUE(r.latest_flow().frame().points().data().empty());
  EXPECT_EQ(r.latest_flow().frame().points().count(), 0u);
  EXPECT_EQ(r.latest_flow().frame().summary().n_points(), 2u);
  req.mutable_get_latest_flow()->set_include_points(true);
  r = call(req);
  EXPECT_EQ(r.latest_flow().frame().points().data().size(), 24u);
  EXPECT_EQ(r.latest_flow().frame().points().count(), 2u);
}

TEST_F(ControlHandlerTest, PauseResumeAndSnapshotWhilePaused) {
  v1::Request req;
  req.mutable_pause();
  EXPECT_TRUE(call(req).pause().paused());
  EXPECT_TRUE(state_->paused.load());
  v1::Request snap;
  snap.mutable_get_snapshot();
  EXPECT_EQ(call(snap).error().code(), v1::Error::FAILED_PRECONDITION);
  req.mutable_resume();
  EXPECT_FALSE(call(req).resume().paused());
  EXPECT_FALSE(state_->paused.load());
  // Nothing processes pairs here, so the snapshot times out.
  EXPECT_EQ(call(snap).error().code(), v1::Error::UNAVAILABLE);
}

TEST_F(ControlHandlerTest, RecordingStartsStopsAndStaysInsideTheRecordingsDir) {
  v1::Request start;
  start.mutable_start_recording()->set_dir("take1");
  v1::Reply r = call(start);
  ASSERT_TRUE(r.has_start_recording()) << r.error().message();
  EXPECT_EQ(fs::path(r.start_recording().dir()), root_ / "take1");
  EXPECT_EQ(call(start).error().code(), v1::Error::FAILED_PRECONDITION);  // already recording
  v1::Request stop;
  stop.mutable_stop_recording();
  r = call(stop);
  ASSERT_TRUE(r.has_stop_recording()) << r.error().message();
  EXPECT_TRUE(fs::exists(root_ / "take1" / "calib.yaml"));
  EXPECT_TRUE(fs::exists(root_ / "take1" / "control.yaml"));
  EXPECT_EQ(call(stop).error().code(), v1::Error::FAILED_PRECONDITION);

  for (const char* bad : {"../escape", "/etc/x", "a/../../b"}) {
    start.mutable_start_recording()->set_dir(bad);
    EXPECT_EQ(call(start).error().code(), v1::Error::OUT_OF_RANGE) << bad;
  }
  start.mutable_start_recording()->set_dir("take1");  // exists
  EXPECT_EQ(call(start).error().code(), v1::Error::FAILED_PRECONDITION);
  start.mutable_start_recording()->set_dir("take2");
  start.mutable_start_recording()->set_image_format("bmp");
  EXPECT_EQ(call(start).error().field(), "start_recording.image_format");
}

TEST(RecordingDirFor, ResolvesUnderTheRoot) {
  EXPECT_EQ(recording_dir_for("a/b", "/r"), "/r/a/b");
  EXPECT_EQ(recording_dir_for("/r/x", "/r"), "/r/x");
  EXPECT_NE(recording_dir_for("", "/r").find("/r/rec-"), std::string::npos);
  EXPECT_THROW(recording_dir_for("/r", "/r"), RequestError);
  EXPECT_THROW(recording_dir_for("/rx/y", "/r"), RequestError);
}

}  // namespace
}  // namespace stereoflow
