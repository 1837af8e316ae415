// Tests of the planner protocols of the pouring scenes (control.yaml): the chord cone and the
// widened upright cone hold the true stream of slow and fast (arcing) streams; the protocol
// is written to control.yaml and scene.yaml.
#include <cstdio>
#include <filesystem>

#include <unistd.h>

#include <gtest/gtest.h>
#include <yaml-cpp/yaml.h>

#include "daemon/core/input_error.hpp"
#include "daemon/core/rectification.hpp"
#include "daemon/core/roi.hpp"
#include "daemon/core/source_container.hpp"
#include "daemon/io/control_script.hpp"
#include "daemon/sim/pouring_scene.hpp"

namespace stereoflow {
namespace {

namespace fs = std::filesystem;

PouringScenario with_exit_speed(double v_mps) {
  PouringScenario s = pouring_scenario("water_path");
  s.exit_speed_mps = v_mps;
  return s;
}

// Share of the truth's centreline samples between `below_spout_m` under the spout and the rim
// plane, over the steady part of the pour, that `roi` at `stage` contains; `n` counts them.
double share_inside(const PouringScene& scene, PlannerProtocol protocol, RoiApply stage,
                    double below_spout_m, int* n) {
  const double z_rim = scene.layout().receiver_centre_m[2] + scene.layout().rim_height_m;
  int inside = 0, total = 0;
  std::vector<cv::Point3f> pts;
  const auto& pour = scene.scenario().pour_intervals_s.front();
  for (int64_t f = 0; f < scene.frame_count(); f += 5) {
    const TruthRow row = scene.truth(f);
    const double t = static_cast<double>(row.t_ns) * 1e-9 - 1.0;  // scenario time
    if (t < pour[0] + 0.4 || t > pour[1]) continue;
    // The planner's latest request (sent every 100 ms).
    const Roi roi = scene.planner_roi(std::floor(t * 10) / 10, protocol);
    const double z_spout = scene.spout(t)[2];
    scene.truth_points(f, pts);
    for (const auto& p : pts) {
      if (p.z < z_rim || p.z > z_spout - below_spout_m) continue;
      ++total;
      inside += roi_contains(roi, cv::Vec3d(p.x, p.y, p.z), stage);
    }
  }
  *n = total;
  return total ? static_cast<double>(inside) / total : 0.0;
}

class ArcingStream : public ::testing::TestWithParam<double> {};

TEST_P(ArcingStream, ChordConeHoldsTheTrueStreamOnBothStages) {
  const PouringScene scene(with_exit_speed(GetParam()), 1);
  for (RoiApply stage : {RoiApply::kImage, RoiApply::kPoints}) {
    int n = 0;
    EXPECT_EQ(share_inside(scene, PlannerProtocol::kChord, stage, 0.02, &n), 1.0);
    EXPECT_GT(n, 1000);
  }
  const Roi roi = scene.planner_roi(1.0, PlannerProtocol::kChord);
  ASSERT_EQ(roi.cones.size(), 1u);
  std::printf("exit %.2f m/s: chord cone half angle %.1f deg\n", GetParam(),
              roi.cones[0].half_angle_deg);
  EXPECT_EQ(roi.cones[0].apply, RoiApply::kBoth);
  // The apex is upstream of the spout on the cone's axis, within 3 cm.
  const cv::Vec3d back = scene.spout(1.0) - roi.cones[0].apex;
  EXPECT_LT(cv::norm(back), 0.03);
  EXPECT_GT(back.dot(roi.cones[0].axis), 0.999 * cv::norm(back));
  EXPECT_EQ(roi_validate(roi), "");
}

TEST_P(ArcingStream, WidenedUprightImageConeHoldsTheTrueStream) {
  const PouringScene scene(with_exit_speed(GetParam()), 1);
  int n = 0;
  EXPECT_EQ(share_inside(scene, PlannerProtocol::kPaper, RoiApply::kImage, 0.02, &n), 1.0);
  EXPECT_GT(n, 1000);
  const Roi roi = scene.planner_roi(1.0, PlannerProtocol::kPaper);
  ASSERT_EQ(roi.cones.size(), 2u);
  EXPECT_GE(roi.cones[0].half_angle_deg, 15.0);
  EXPECT_EQ(roi_validate(roi), "");
}

INSTANTIATE_TEST_SUITE_P(ExitSpeeds, ArcingStream, ::testing::Values(0.05, 0.25, 0.5));

TEST(PlannerProtocol, TheUprightConeWidensWithTheExitSpeed) {
  // The paper's 15° for a slow stream; a faster one arcs further out of it.
  auto half_angle = [](double v) {
    return PouringScene(with_exit_speed(v), 1)
        .planner_roi(1.0, PlannerProtocol::kPaper)
        .cones[0]
        .half_angle_deg;
  };
  const double slow = half_angle(0.05), mid = half_angle(0.25), fast = half_angle(0.5);
  std::printf("upright cone half angle: %.1f %.1f %.1f deg\n", slow, mid, fast);
  EXPECT_DOUBLE_EQ(slow, 15.0);
  EXPECT_GT(mid, slow);
  EXPECT_GT(fast, mid + 5);
}

TEST(PlannerProtocol, TheLandingPointLiesOnTheRimPlaneAlongTheExitDirection) {
  const PouringScene scene(with_exit_speed(0.5), 1);
  const cv::Vec3d S = scene.spout(1.0), L = scene.predicted_landing(1.0);
  EXPECT_NEAR(L[2], scene.layout().receiver_centre_m[2] + scene.layout().rim_height_m, 1e-9);
  const cv::Vec3d v = scene.planned_exit_velocity();
  const cv::Vec3d dh(L[0] - S[0], L[1] - S[1], 0), vh(v[0], v[1], 0);
  EXPECT_GT(dh.dot(vh) / (cv::norm(dh) * cv::norm(vh)), 0.9999);
  EXPECT_GT(cv::norm(dh), 0.06);  // 0.5 m/s over a ~0.15 s fall
}

TEST(PlannerProtocol, NamesRoundTripAndUnknownNamesListThem) {
  for (const auto& n : planner_protocol_names()) EXPECT_EQ(to_string(planner_protocol(n)), n);
  try {
    planner_protocol("cone");
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("chord"), std::string::npos);
  }
}

TEST(PlannerProtocol, TheWrittenSequenceCarriesTheProtocol) {
  const fs::path dir =
      fs::temp_directory_path() / ("stereoflow_protocol_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  PouringWriteOptions opt;
  opt.protocol = PlannerProtocol::kChord;
  const PouringScenario s = pouring_scenario("dish", 0.3);
  write_pouring_sequence(dir, s, 3, opt);
  EXPECT_EQ(YAML::LoadFile((dir / "scene.yaml").string())["protocol"].as<std::string>(), "chord");
  const auto control = load_control_script(dir / "control.yaml");
  ASSERT_GT(control.size(), 2u);
  ASSERT_EQ(control[1].kind, ControlEntry::Kind::kSetRoi);
  ASSERT_EQ(control[1].roi.cones.size(), 1u);
  EXPECT_EQ(control[1].roi.cones[0].apply, RoiApply::kBoth);
  fs::remove_all(dir);
}

// The container protocol: the container model is the scene's, its pose stream carries the
// spout where the scene has it at every time, the true stream is not removed by it (the keep
// tube along the planned exit velocity holds its start at the spout), on the reference
// members and on tuning members of other exit speeds, and control.yaml carries the chord
// cone, the container and a pose every 10 ms.
TEST(PlannerProtocol, TheContainerProtocolSendsTheTrueContainerAndItsPoses) {
  const std::pair<const char*, int> members[] = {
      {"water_path", 1},   {"no_flow_moving", 1}, {"water_path", 2},   {"water_path", 3},
      {"water_path", 4},   {"water_path", 5},     {"powder_shake", 2}, {"powder_shake", 3},
      {"powder_shake", 4}, {"powder_shake", 5}};
  for (const auto& [name, seed] : members) {
    const PouringScene scene(seed == 1 ? pouring_scenario(name) : pouring_family_member(name, seed),
                             seed);
    const SourceContainerModel m = scene.container_model();
    ASSERT_EQ(source_container_validate(m), "") << name;
    const Rectifier rect(scene.calibration());
    SourceContainerExclusion cut(rect);
    cut.set(m);
    int stream_points = 0, excluded = 0;
    std::vector<cv::Point3f> pts;
    for (int64_t f = 0; f < scene.frame_count(); f += 7) {
      const double t = static_cast<double>(scene.truth(f).t_ns) * 1e-9 - 1.0;  // scenario time
      const cv::Matx44d T = scene.container_pose(t);
      const cv::Vec4d s = T * cv::Vec4d(m.spout[0], m.spout[1], m.spout[2], 1.0);
      EXPECT_LT(cv::norm(cv::Vec3d(s[0], s[1], s[2]) - scene.spout(t)), 1e-9) << name << " t " << t;
      scene.truth_points(f, pts);
      for (const cv::Point3f& p : pts) {
        ++stream_points;
        excluded += cut.excludes(T, cv::Vec3d(p.x, p.y, p.z));
      }
    }
    if (std::string(name) != "no_flow_moving") {
      EXPECT_GT(stream_points, 100) << name << " " << seed;
      EXPECT_LT(excluded, stream_points / 50)
          << "the container model covers the stream: " << name << " " << seed;
    }
  }
  const fs::path dir =
      fs::temp_directory_path() / ("stereoflow_protocol_c_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  PouringWriteOptions opt;
  opt.protocol = PlannerProtocol::kContainer;
  write_pouring_sequence(dir, pouring_scenario("dish", 0.3), 3, opt);
  EXPECT_EQ(YAML::LoadFile((dir / "scene.yaml").string())["protocol"].as<std::string>(),
            "container");
  int sets = 0, poses = 0, rois = 0;
  for (const ControlEntry& e : load_control_script(dir / "control.yaml")) {
    sets += e.kind == ControlEntry::Kind::kSetSourceContainer;
    poses += e.kind == ControlEntry::Kind::kSetContainerPose;
    if (e.kind == ControlEntry::Kind::kSetRoi) {
      ++rois;
      EXPECT_EQ(e.roi.cones.size(), 1u);
    }
  }
  EXPECT_EQ(sets, 1);
  EXPECT_GE(poses, 30);  // 0.3 s at 10 ms
  EXPECT_GE(rois, 3);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace stereoflow
