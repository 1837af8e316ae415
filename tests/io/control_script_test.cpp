#include "daemon/io/control_script.hpp"

#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <utility>

#include <gtest/gtest.h>

#include "daemon/core/input_error.hpp"

namespace stereoflow {
namespace {
namespace fs = std::filesystem;

fs::path write(const std::string& name, const std::string& text) {
  const fs::path d = fs::temp_directory_path() / ("sf_ctl_" + std::to_string(::getpid()));
  fs::create_directories(d);
  std::ofstream(d / name) << text;
  return d / name;
}

std::string error_of(const fs::path& p) {
  try {
    load_control_script(p);
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

TEST(ControlScript, ParsesTheDesignExample) {
  const auto p = write("design.yaml", R"(
- t_ns: 1200000000
  set_roi:
    cones: [{apex: [0.01, -0.02, 0.17], axis: [0, 0, -2], half_angle_deg: 30, length_m: 0.30}]
    boxes: [{min: [-0.15, -0.15, -0.02], max: [0.15, 0.15, 0.20]}]
    exclusions: [{min: [0.20, -0.05, 0.0], max: [0.40, 0.05, 0.30]}]
    apply: image
- t_ns: 1216666667
  set_camera_pose: {T_world_camera: [1,0,0,0, 0,1,0,0, 0,0,1,0.5, 0,0,0,1]}
- t_ns: 1300000000
  clear_roi: {}
)");
  const auto e = load_control_script(p);
  ASSERT_EQ(e.size(), 3u);
  EXPECT_EQ(e[0].kind, ControlEntry::Kind::kSetRoi);
  ASSERT_EQ(e[0].roi.cones.size(), 1u);
  EXPECT_NEAR(e[0].roi.cones[0].axis[2], -1.0, 1e-12) << "axis is normalised";
  EXPECT_EQ(e[0].roi.cones[0].apply, RoiApply::kImage) << "volumes inherit the request's apply";
  EXPECT_EQ(e[0].roi.exclusions.size(), 1u);
  EXPECT_EQ(e[1].kind, ControlEntry::Kind::kSetCameraPose);
  EXPECT_DOUBLE_EQ(e[1].T_world_camera(2, 3), 0.5);
  EXPECT_EQ(e[2].kind, ControlEntry::Kind::kClearRoi);
}

TEST(ControlScript, PerVolumeApplyOverridesTheRequest) {
  const auto p = write("pervol.yaml", R"(
- t_ns: 0
  set_roi:
    cones:
      - {apex: [0, 0, 0.25], axis: [0, 0, -1], half_angle_deg: 15, length_m: 0.3, apply: image}
      - {apex: [0, 0, 0.25], axis: [0, 0.3, -1], half_angle_deg: 30, length_m: 0.35, apply: points}
    apply: both
)");
  const auto e = load_control_script(p);
  EXPECT_EQ(e[0].roi.cones[0].apply, RoiApply::kImage);
  EXPECT_EQ(e[0].roi.cones[1].apply, RoiApply::kPoints);
}

TEST(ControlScript, RoundTrip) {
  std::vector<ControlEntry> in(3);
  in[0].t_ns = 5;
  in[0].kind = ControlEntry::Kind::kSetRoi;
  in[0].roi.cones.push_back({{0.1, 0.2, 0.3}, {0, 0, -1}, 12.5, 0.25, RoiApply::kPoints});
  in[0].roi.boxes.push_back({{-1, -1, 0}, {1, 1, 2}, RoiApply::kImage});
  in[1].t_ns = 6;
  in[1].kind = ControlEntry::Kind::kSetCameraPose;
  in[1].T_world_camera(0, 3) = 0.25;
  in[2].t_ns = 7;
  in[2].kind = ControlEntry::Kind::kClearRoi;
  const auto p = write("rt.yaml", "");
  save_control_script(p, in);
  const auto out = load_control_script(p);
  ASSERT_EQ(out.size(), 3u);
  EXPECT_EQ(out[0].roi.cones[0].apply, RoiApply::kPoints);
  EXPECT_DOUBLE_EQ(out[0].roi.cones[0].half_angle_deg, 12.5);
  EXPECT_EQ(out[0].roi.boxes[0].apply, RoiApply::kImage);
  EXPECT_DOUBLE_EQ(out[1].T_world_camera(0, 3), 0.25);
  EXPECT_EQ(out[2].t_ns, 7);
}

TEST(ControlScript, ErrorsNameLineAndField) {
  EXPECT_NE(error_of(write("a.yaml",
                           "- t_ns: 0\n  set_roi:\n    cones: [{apex: [0, 0], axis: [0,0,-1], "
                           "half_angle_deg: 10, length_m: 1}]\n"))
                .find("cones[0].apex"),
            std::string::npos);
  EXPECT_NE(error_of(write("b.yaml",
                           "- t_ns: 0\n  set_roi:\n    cones: [{apex: [0, 0, 0], axis: [0,0,0], "
                           "half_angle_deg: 10, length_m: 1}]\n"))
                .find("axis"),
            std::string::npos);
  EXPECT_NE(error_of(write("c.yaml", "- t_ns: 10\n  clear_roi: {}\n- t_ns: 5\n  clear_roi: {}\n"))
                .find("time order"),
            std::string::npos);
  EXPECT_NE(error_of(write("d.yaml",
                           "- t_ns: 0\n  set_camera_pose: {T_world_camera: [2,0,0,0, 0,1,0,0, "
                           "0,0,1,0, 0,0,0,1]}\n"))
                .find("rigid"),
            std::string::npos);
  EXPECT_NE(
      error_of(write("e.yaml", "- t_ns: 0\n  set_roi: {boxes: [{min: [1,0,0], max: [0,1,1]}]}\n"))
          .find("min must be <= max"),
      std::string::npos);
  EXPECT_NE(error_of(write("f.yaml", "- t_ns: 0\n  set_roii: {}\n")).find("did you mean 'set_roi'"),
            std::string::npos);
  EXPECT_NE(error_of(write("g.yaml", "- t_ns: 0\n  set_roi: {apply: sideways}\n")).find("g.yaml:2"),
            std::string::npos);
  EXPECT_NE(error_of(write("h.yaml", "- t_ns: 0\n  set_roi: [1\n")).find("h.yaml"),
            std::string::npos);
}

TEST(ControlScript, ParamsAndRestartsRoundTripBitForBit) {
  std::vector<ControlEntry> in(3);
  in[0].t_ns = 0;
  in[0].kind = ControlEntry::Kind::kSetParams;  // stage all
  in[0].params = {{"pipeline.mask.change.change_sigma", 3.1f}, {"summary.min_points", 12}};
  in[1].t_ns = 16'666'667;
  in[1].kind = ControlEntry::Kind::kRestartFlow;
  in[1].stage = ControlEntry::Stage::kRight;
  in[2].t_ns = 16'666'667;
  in[2].kind = ControlEntry::Kind::kSetParams;
  in[2].stage = ControlEntry::Stage::kStereo;
  in[2].params = {{"pipeline.stereo.exist_threshold", 0.1 + 0.2}};  // not a short decimal
  const auto p = write("params.yaml", "");
  save_control_script(p, in);
  const auto out = load_control_script(p);
  ASSERT_EQ(out.size(), 3u);
  EXPECT_EQ(out[0].kind, ControlEntry::Kind::kSetParams);
  EXPECT_EQ(out[0].stage, ControlEntry::Stage::kAll);
  ASSERT_EQ(out[0].params.size(), 2u);
  EXPECT_EQ(out[0].params[0].first, "pipeline.mask.change.change_sigma");
  EXPECT_EQ(static_cast<float>(out[0].params[0].second), 3.1f);  // a float field, exactly
  EXPECT_EQ(out[0].params[1].second, 12.0);
  EXPECT_EQ(out[1].kind, ControlEntry::Kind::kRestartFlow);
  EXPECT_EQ(out[1].stage, ControlEntry::Stage::kRight);
  EXPECT_EQ(out[2].stage, ControlEntry::Stage::kStereo);
  EXPECT_EQ(out[2].params[0].second, 0.1 + 0.2);  // every bit: a replay sets what the live run set
}

TEST(ControlScript, PoseTrackSamplesArePosesForAllOrStereo) {
  // The runner's stereo stage and the evaluator take these poses as the pose track; a pose for
  // one camera is only that flow stage's falling direction. Each `stage` as a file spells it
  // (none: the default, all), and whether that pose is a sample.
  const std::pair<const char*, bool> stages[] = {
      {"", true}, {"all", true}, {"left", false}, {"right", false}, {"stereo", true}};
  std::string yaml;
  for (const auto& st : stages)
    yaml += std::string("- t_ns: 0\n") +
            (*st.first ? std::string("  stage: ") + st.first + "\n" : "") +
            "  set_camera_pose: {T_world_camera: [1,0,0,0, 0,1,0,0, 0,0,1,0.5, 0,0,0,1]}\n";
  const auto e = load_control_script(write("pose_stages.yaml", yaml));
  ASSERT_EQ(e.size(), std::size(stages));
  for (size_t i = 0; i < e.size(); ++i)
    EXPECT_EQ(e[i].is_pose_track_sample(), stages[i].second)
        << "stage '" << stages[i].first << "' (read as " << control_stage_name(e[i].stage) << ")";
  // No other kind is a pose sample, whatever its stage.
  for (const auto kind : {ControlEntry::Kind::kSetRoi, ControlEntry::Kind::kClearRoi,
                          ControlEntry::Kind::kSetParams, ControlEntry::Kind::kRestartFlow})
    for (const auto stage : {ControlEntry::Stage::kAll, ControlEntry::Stage::kLeft,
                             ControlEntry::Stage::kRight, ControlEntry::Stage::kStereo}) {
      ControlEntry c;
      c.kind = kind;
      c.stage = stage;
      EXPECT_FALSE(c.is_pose_track_sample())
          << "kind " << static_cast<int>(kind) << ", stage " << control_stage_name(stage);
    }
}

TEST(ControlScript, ParamEntriesAreValidated) {
  EXPECT_NE(
      error_of(write("p1.yaml", "- t_ns: 0\n  set_params: {pipeline.stereo.match_treshold: 3}\n"))
          .find("did you mean 'pipeline.stereo.match_threshold'"),
      std::string::npos);
  EXPECT_NE(error_of(write("p2.yaml", "- t_ns: 0\n  set_params: {pipeline.stereo.row_step: 0}\n"))
                .find("set_params.pipeline.stereo.row_step"),
            std::string::npos);
  EXPECT_NE(error_of(write("p3.yaml", "- t_ns: 0\n  set_params: {pipeline.stereo.row_step: 2.5}\n"))
                .find("whole number"),
            std::string::npos);
  EXPECT_NE(error_of(write("p4.yaml", "- t_ns: 0\n  set_params: {pipeline.rectify.alpha: 0.5}\n"))
                .find("restart"),
            std::string::npos);
  EXPECT_NE(error_of(write("p5.yaml", "- t_ns: 0\n  set_params: {summary.min_points: .nan}\n"))
                .find("finite"),
            std::string::npos);
  EXPECT_NE(
      error_of(write("p6.yaml", "- t_ns: 0\n  set_params: {}\n")).find("map of parameter names"),
      std::string::npos);
  EXPECT_NE(error_of(write("p7.yaml", "- t_ns: 0\n  stage: left\n  clear_roi: {}\n"))
                .find("only set_params, restart_flow and set_camera_pose take a stage"),
            std::string::npos);
  EXPECT_NE(error_of(write("p8.yaml", "- t_ns: 0\n  stage: stereo\n  restart_flow: {}\n"))
                .find("for a flow stage"),
            std::string::npos);
  EXPECT_NE(error_of(write("p9.yaml", "- t_ns: 0\n  stage: middle\n  restart_flow: {}\n"))
                .find("expected all, left, right or stereo"),
            std::string::npos);
}

TEST(ControlScript, PlayerAppliesEachEntryOnceInOrder) {
  std::vector<ControlEntry> e(3);
  e[0].t_ns = 10;
  e[1].t_ns = 20;
  e[2].t_ns = 20;
  ControlScriptPlayer p(e);
  std::vector<int64_t> seen;
  p.apply_due(5, [&](const ControlEntry& x) { seen.push_back(x.t_ns); });
  EXPECT_TRUE(seen.empty());
  p.apply_due(20, [&](const ControlEntry& x) { seen.push_back(x.t_ns); });
  p.apply_due(30, [&](const ControlEntry& x) { seen.push_back(x.t_ns); });
  EXPECT_EQ(seen, (std::vector<int64_t>{10, 20, 20}));
}

// The source container entries and container-frame volumes are written and read back bit for
// bit, for each shape.
TEST(ControlScript, SourceContainerEntriesRoundTripBitForBit) {
  std::vector<ControlEntry> in(6);
  in[0].kind = ControlEntry::Kind::kSetSourceContainer;
  in[0].container.shape = SourceContainerModel::Shape::kBox;
  in[0].container.box_min = {-0.041, -0.03, -0.1 / 3};
  in[0].container.box_max = {0.04, 0.03, 0.07};
  in[0].container.spout = {0.04, 0.001, 0.07};
  in[0].container.margin_px = 2.5;
  in[1].t_ns = 10;
  in[1].kind = ControlEntry::Kind::kSetContainerPose;
  in[1].T_world_container = cv::Matx44d(0, -1, 0, 0.1 / 3, 1, 0, 0, 0.2, 0, 0, 1, 0.3, 0, 0, 0, 1);
  in[2].t_ns = 11;
  in[2].kind = ControlEntry::Kind::kSetSourceContainer;
  in[2].container.shape = SourceContainerModel::Shape::kCylinder;
  in[2].container.radius_m = 0.035;
  in[2].container.z_min_m = -0.05;
  in[2].container.z_max_m = 0.07;
  in[2].container.keep_radius_m = 0.025;
  in[2].container.keep_length_m = 0.04;
  in[2].container.exit_velocity = {0.3, -0.1 / 3, -0.05};
  in[3].t_ns = 12;
  in[3].kind = ControlEntry::Kind::kSetSourceContainer;
  in[3].container.shape = SourceContainerModel::Shape::kPrism;
  in[3].container.polygon = {{0, 0}, {0.05, 0}, {0.0, 0.05 / 3}};
  in[3].container.z_min_m = 0;
  in[3].container.z_max_m = 0.1;
  in[3].container.margin_m = 0.0;
  in[4].t_ns = 13;
  in[4].kind = ControlEntry::Kind::kSetRoi;
  in[4].roi.cones.push_back(
      {{0.04, 0, 0.07}, {0.3, 0, -1}, 20, 0.3, RoiApply::kImage, RoiFrame::kContainer});
  in[4].roi.boxes.push_back({{-1, -1, 0}, {1, 1, 2}, RoiApply::kPoints, RoiFrame::kContainer});
  in[4].roi.exclusions.push_back({{-1, -1, 0}, {1, 1, 0.01}, RoiApply::kBoth, RoiFrame::kWorld});
  in[5].t_ns = 14;
  in[5].kind = ControlEntry::Kind::kClearSourceContainer;
  const auto p = write("container.yaml", "");
  save_control_script(p, in);
  const auto out = load_control_script(p);
  ASSERT_EQ(out.size(), in.size());
  for (size_t i = 0; i < in.size(); ++i) {
    EXPECT_EQ(out[i].kind, in[i].kind) << i;
    EXPECT_EQ(out[i].t_ns, in[i].t_ns) << i;
    const SourceContainerModel &a = in[i].container, &b = out[i].container;
    EXPECT_EQ(b.shape, a.shape) << i;
    EXPECT_EQ(b.box_min, a.box_min) << i;
    EXPECT_EQ(b.box_max, a.box_max) << i;
    EXPECT_EQ(b.radius_m, a.radius_m) << i;
    EXPECT_EQ(b.z_min_m, a.z_min_m) << i;
    EXPECT_EQ(b.z_max_m, a.z_max_m) << i;
    EXPECT_EQ(b.polygon, a.polygon) << i;
    EXPECT_EQ(b.spout, a.spout) << i;
    EXPECT_EQ(b.margin_px, a.margin_px) << i;
    EXPECT_EQ(b.margin_m, a.margin_m) << i;
    EXPECT_EQ(b.keep_radius_m, a.keep_radius_m) << i;
    EXPECT_EQ(b.keep_length_m, a.keep_length_m) << i;
    EXPECT_EQ(b.exit_velocity, a.exit_velocity) << i;
    for (int k = 0; k < 16; ++k)
      EXPECT_EQ(out[i].T_world_container.val[k], in[i].T_world_container.val[k]) << i;
  }
  EXPECT_EQ(out[4].roi.cones[0].frame, RoiFrame::kContainer);
  EXPECT_EQ(out[4].roi.boxes[0].frame, RoiFrame::kContainer);
  EXPECT_EQ(out[4].roi.exclusions[0].frame, RoiFrame::kWorld);
}

TEST(ControlScript, SourceContainerEntriesAreValidated) {
  EXPECT_NE(
      error_of(
          write("c1.yaml",
                "- t_ns: 0\n  set_source_container: {shape: box, min: [0,0,0], max: [0.1,0.1,0], "
                "spout: [0,0,0]}\n"))
          .find("min must be < max (z)"),
      std::string::npos);
  EXPECT_NE(error_of(write("c2.yaml",
                           "- t_ns: 0\n  set_source_container: {shape: cone, spout: [0,0,0]}\n"))
                .find("expected one of: box, cylinder, prism"),
            std::string::npos);
  EXPECT_NE(
      error_of(
          write("c3.yaml",
                "- t_ns: 0\n  set_source_container: {shape: prism, polygon: [[0,0],[1,0],[0.2,0.1],"
                "[0,1]], z_min_m: 0, z_max_m: 0.1, spout: [0,0,0]}\n"))
          .find("strictly convex"),
      std::string::npos);
  EXPECT_NE(
      error_of(
          write("c4.yaml",
                "- t_ns: 0\n  set_source_container: {shape: cylinder, z_min_m: 0, z_max_m: 0.1, "
                "spout: [0,0,0]}\n"))
          .find("radius_m: missing key"),
      std::string::npos);
  EXPECT_NE(
      error_of(write("c5.yaml",
                     "- t_ns: 0\n  set_container_pose: {T_world_container: [1,0,0,0, 0,1,0,0, "
                     "0,0,-1,0, 0,0,0,1]}\n"))
          .find("rigid"),
      std::string::npos);
  EXPECT_NE(
      error_of(
          write(
              "c6.yaml",
              "- t_ns: 0\n  set_roi: {cones: [{apex: [0,0,0], axis: [0,0,-1], half_angle_deg: 10, "
              "length_m: 1, frame: camera}]}\n"))
          .find("expected one of: world, container"),
      std::string::npos);
}

}  // namespace
}  // namespace stereoflow
