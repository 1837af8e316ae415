// Tests of the pouring scene family (pouring_family_member): deterministic by seed, different
// seeds draw different members, every drawn parameter in its documented range
// (docs/algorithms/synthetic_scenes.md, "The family"), seed 1 the reference member, and the
// source container inside the planner's image cone near its apex when nothing pours (the truth
// on drawn rigs: pouring_scene_test.cpp).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "daemon/core/roi.hpp"
#include "daemon/sim/pouring_scene.hpp"

namespace stereoflow {
namespace {

// The ranges of docs/algorithms/synthetic_scenes.md ("The family").
struct Range {
  const char* name;
  double lo, hi;
  std::function<double(const PouringScenario&)> get;
};

std::vector<Range> family_ranges(const PouringScenario& ref) {
  const bool powder = ref.material == PourMaterial::kPowder;
  const bool none = ref.material == PourMaterial::kNone;
  return {
      {"receiver radius", 0.035, 0.065, [](auto& s) { return s.layout.receiver_radius_m; }},
      {"receiver wall", 0.002, 0.006, [](auto& s) { return s.layout.wall_m; }},
      {"rim height", 0.07, 0.12, [](auto& s) { return s.layout.rim_height_m; }},
      {"liquid level / rim", 0.0, 0.6,
       [](auto& s) { return s.layout.liquid_level_m / s.layout.rim_height_m; }},
      {"distractor rings", 0, 2, [](auto& s) { return s.layout.distractor_rings; }},
      {"ring gap", 0.005, 0.012, [](auto& s) { return s.layout.distractor_ring_gap_m; }},
      {"spout above the rim", 0.10, 0.16,
       [](auto& s) { return s.layout.spout_height_m - s.layout.rim_height_m; }},
      {"container radius", 0.025, 0.05, [](auto& s) { return s.container.radius_m; }},
      {"container height", 0.09, 0.18, [](auto& s) { return s.container.height_m; }},
      {"neck radius", 0.010, 0.018, [](auto& s) { return s.container.neck_radius_m; }},
      {"neck height", 0.02, 0.05, [](auto& s) { return s.container.neck_height_m; }},
      {"container albedo", 0.15, 0.85,
       [](auto& s) { return s.container.albedo < 0 ? 0.5 : s.container.albedo; }},
      {"pattern period", 0.006, 0.02, [](auto& s) { return s.container.pattern_period_m; }},
      {"tilt", none ? 60.0 : 95.0, none ? 130.0 : 120.0, [](auto& s) { return s.tilt_deg; }},
      {"pour azimuth", 60, 120, [](auto& s) { return s.pour_azimuth_deg; }},
      {"approach", 0, 0.12, [](auto& s) { return s.approach_m; }},
      {"retreat", 0, 0.12, [](auto& s) { return s.retreat_m; }},
      {"approach time", 0.4, 0.8, [](auto& s) { return s.approach_s; }},
      {"wobble", 0, 5, [](auto& s) { return s.wobble_deg; }},
      {"wobble frequency", 0.8, 3.0, [](auto& s) { return s.wobble_hz; }},
      {"shake", powder ? 0.008 : 0.0, powder ? 0.015 : 0.004,
       [](auto& s) { return s.shake_amplitude_m; }},
      {"exit speed", 0.05, 0.5, [](auto& s) { return s.exit_speed_mps; }},
      {"stream diameter / reference", 0.8, 1.25,
       [d = ref.stream_diameter_m](auto& s) { return s.stream_diameter_m / d; }},
      {"jelly slot", 0.08, 0.15, [](auto& s) { return s.jelly_slot_s; }},
      {"jelly least on", 0.25, 0.45, [](auto& s) { return s.jelly_on_min; }},
      {"powder particles", 3, 8, [](auto& s) { return s.powder_particles; }},
      {"powder density", 0.3, 0.6, [](auto& s) { return s.powder_density; }},
      {"dish opacity", 0.2, 0.5, [](auto& s) { return s.dish_opacity; }},
      {"camera distance", 0.35, 0.8, [](auto& s) { return s.rig.distance_m(); }},
      {"camera azimuth", 160, 212, [](auto& s) { return s.rig.azimuth_deg(); }},
      {"camera elevation", 8, 40, [](auto& s) { return s.rig.elevation_deg(); }},
      {"camera roll", -8, 8, [](auto& s) { return s.rig.roll_deg; }},
      {"baseline", 0.06, 0.12, [](auto& s) { return s.rig.baseline_m; }},
      {"focal scale / (distance / 0.362)^0.8", 0.9, 1.1,
       [](auto& s) { return s.rig.focal_scale / std::pow(s.rig.distance_m() / 0.362, 0.8); }},
      {"vibration", 0, 0.4, [](auto& s) { return s.vibration_px; }},
      {"vibration rotation", 0, 0.3, [](auto& s) { return s.vibration_rotation_px; }},
      {"noise sigma", 1.5, 3.0, [](auto& s) { return s.noise_sigma; }},
      {"flicker", 0, 0.05, [](auto& s) { return s.flicker; }},
      {"exposure", 0.002, 0.008, [](auto& s) { return s.exposure_s; }},
      {"light elevation", 30, 80, [](auto& s) { return s.light.elevation_deg(); }},
      {"light level", 0.7, 1.3, [](auto& s) { return s.light.level; }},
      {"wall band contrast", 0, 0.8, [](auto& s) { return s.structure.wall_band_contrast; }},
      {"wall band period", 0.02, 0.08, [](auto& s) { return s.structure.wall_band_period_m; }},
      {"wall stripe contrast", 0, 0.8, [](auto& s) { return s.structure.wall_stripe_contrast; }},
      {"wall stripe period", 0.01, 0.05, [](auto& s) { return s.structure.wall_stripe_period_m; }},
      {"table edge contrast", 0, 0.8, [](auto& s) { return s.structure.table_edge_contrast; }},
      {"table edge x", 0.1, 0.4, [](auto& s) { return s.structure.table_edge_x_m; }},
      {"mat contrast", 0, 0.8, [](auto& s) { return s.structure.mat_contrast; }},
      {"mat period", 0.01, 0.03, [](auto& s) { return s.structure.mat_period_m; }},
      {"mat |y|", 0.14, 0.2, [](auto& s) { return std::abs(s.structure.mat_centre_m[1]); }},
  };
}

TEST(PouringFamily, EveryDrawnParameterLiesInItsDocumentedRange) {
  for (const auto& name : pouring_scenario_names()) {
    const PouringScenario ref = pouring_scenario(name);
    const auto ranges = family_ranges(ref);
    std::vector<double> lo(ranges.size(), 1e300), hi(ranges.size(), -1e300);
    for (uint64_t seed = 2; seed < 202; ++seed) {
      const PouringScenario s = pouring_family_member(name, seed);
      for (size_t i = 0; i < ranges.size(); ++i) {
        const double v = ranges[i].get(s);
        EXPECT_GE(v, ranges[i].lo - 1e-9) << name << " seed " << seed << ": " << ranges[i].name;
        EXPECT_LE(v, ranges[i].hi + 1e-9) << name << " seed " << seed << ": " << ranges[i].name;
        lo[i] = std::min(lo[i], v);
        hi[i] = std::max(hi[i], v);
      }
    }
    // ...and the draws do spread over the ranges (not stuck at one value).
    for (size_t i = 0; i < ranges.size(); ++i) {
      EXPECT_GT(hi[i] - lo[i], 0.5 * (ranges[i].hi - ranges[i].lo))
          << name << ": " << ranges[i].name;
    }
    // The reference member lies inside every range too.
    const PouringScenario one = pouring_family_member(name, 1);
    for (const auto& r : ranges) {
      EXPECT_GE(r.get(one), r.lo - 1e-9) << name << " seed 1: " << r.name;
      EXPECT_LE(r.get(one), r.hi + 1e-9) << name << " seed 1: " << r.name;
    }
  }
}

TEST(PouringFamily, ShapesTexturesAndLooksAllOccur) {
  int shapes[3] = {}, textures[3] = {}, looks[3] = {}, liquid = 0, stripes = 0, bands = 0;
  for (uint64_t seed = 2; seed < 202; ++seed) {
    const PouringScenario s = pouring_family_member("water_path", seed);
    ++shapes[static_cast<int>(s.container.shape)];
    ++textures[static_cast<int>(s.container.texture)];
    ++looks[static_cast<int>(s.layout.look)];
    liquid += s.layout.has_liquid;
    stripes += s.layout.distractor_stripes;
    bands += s.structure.wall_band_contrast > 0;
  }
  for (int i = 0; i < 3; ++i) {
    EXPECT_GT(shapes[i], 40) << "shape " << i;
    EXPECT_GT(textures[i], 40) << "texture " << i;
    EXPECT_GT(looks[i], 40) << "look " << i;
  }
  EXPECT_GT(liquid, 100);
  EXPECT_LT(liquid, 180);
  EXPECT_GT(stripes, 30);
  EXPECT_GT(bands, 60);
}

TEST(PouringFamily, SeedOneIsTheReferenceAndOtherSeedsDiffer) {
  for (const auto& name : pouring_scenario_names()) {
    const PouringScenario ref = pouring_scenario(name), one = pouring_family_member(name, 1);
    EXPECT_EQ(one.exit_speed_mps, ref.exit_speed_mps);
    EXPECT_EQ(one.rig.camera_m, ref.rig.camera_m);
    EXPECT_EQ(one.container.radius_m, ref.container.radius_m);
    EXPECT_EQ(one.duration_s, ref.duration_s);
    const PouringScenario a = pouring_family_member(name, 2), b = pouring_family_member(name, 3);
    const PouringScenario a2 = pouring_family_member(name, 2);
    EXPECT_EQ(a.exit_speed_mps, a2.exit_speed_mps);
    EXPECT_EQ(a.rig.camera_m, a2.rig.camera_m);
    EXPECT_NE(a.exit_speed_mps, b.exit_speed_mps) << name;
    EXPECT_NE(a.container.radius_m, b.container.radius_m) << name;
    EXPECT_NE(a.rig.camera_m, b.rig.camera_m) << name;
    EXPECT_NE(a.layout.receiver_radius_m, b.layout.receiver_radius_m) << name;
  }
  // Scenarios draw their own members at the same seed.
  EXPECT_NE(pouring_family_member("coke", 2).exit_speed_mps,
            pouring_family_member("dish", 2).exit_speed_mps);
}

TEST(PouringFamily, SameSeedRendersIdenticalImagesOthersDiffer) {
  const PouringScenario s = pouring_family_member("powder_shake", 4, 1.0);
  PouringScene a(s, 4), b(s, 4);
  PouringScene c(pouring_family_member("powder_shake", 5, 1.0), 5);
  cv::Mat ia, ib, ic;
  for (int64_t f : {10, 50}) {
    for (Side side : {Side::kLeft, Side::kRight}) {
      a.render(side, f, ia);
      b.render(side, f, ib);
      c.render(side, f, ic);
      EXPECT_EQ(cv::norm(ia, ib, cv::NORM_INF), 0.0);
      EXPECT_GT(cv::norm(ia, ic, cv::NORM_L1), 1e5);
    }
  }
}

// Points on the container's outer body (cylinder, bottle or box) at scenario time t, world.
std::vector<cv::Vec3d> body_points(const PouringScene& scene, double t) {
  const PouringScenario& s = scene.scenario();
  const SourceContainer& c = s.container;
  const double az = s.pour_azimuth_deg * CV_PI / 180;
  const cv::Vec3d p(std::cos(az), std::sin(az), 0);
  const cv::Vec3d n = scene.opening_normal(t);
  const cv::Vec3d q = cv::normalize(cv::Vec3d(0, 0, 1).cross(p));
  const cv::Vec3d y = n.cross(q);
  const cv::Vec3d O = scene.opening_centre(t);
  std::vector<cv::Vec3d> out;
  for (double z = -c.height_m; z <= 0; z += 0.004) {
    const bool neck = c.shape == SourceContainer::Shape::kBottle && z > -c.neck_height_m;
    const double r = neck ? c.neck_radius_m : c.radius_m;
    for (int k = 0; k < 48; ++k) {
      const double a = 2 * CV_PI * k / 48;
      double u = r * std::cos(a), v = r * std::sin(a);
      if (c.shape == SourceContainer::Shape::kBox) {  // the square around the circle
        const double m = std::max(std::abs(std::cos(a)), std::abs(std::sin(a)));
        u /= m;
        v /= m;
      }
      out.push_back(O + u * q + v * y + z * n);
    }
  }
  return out;
}

// Is p on a ray from the left camera that passes through the ROI's image volumes?
bool in_image_roi(const Roi& roi, const cv::Vec3d& C, const cv::Vec3d& p) {
  for (double k = 0.3; k <= 2.0; k += 0.01)
    if (roi_contains(roi, C + k * (p - C), RoiApply::kImage)) return true;
  return false;
}

TEST(PouringFamily, TheContainerIsInsideTheImageConeNearTheApexWhenNothingPours) {
  for (PlannerProtocol protocol : {PlannerProtocol::kPaper, PlannerProtocol::kChord}) {
    int frames = 0, frames_with_body = 0;
    for (uint64_t seed = 2; seed < 8; ++seed) {
      const PouringScene scene(pouring_family_member("no_flow_moving", seed), seed);
      const cv::Matx44d& T = scene.calibration().T_world_camera;
      const cv::Vec3d C(T(0, 3), T(1, 3), T(2, 3));
      for (double t = 0.2; t < scene.scenario().duration_s; t += 0.4) {
        const Roi roi = scene.planner_roi(t, protocol);
        const cv::Vec3d S = scene.spout(t);
        int near = 0, inside = 0;
        for (const cv::Vec3d& b : body_points(scene, t)) {
          if (cv::norm(b - S) > 0.05) continue;
          ++near;
          inside += in_image_roi(roi, C, b);
        }
        ++frames;
        frames_with_body += near > 0 && inside >= near / 10;
      }
    }
    std::printf("%s: the body within 5 cm of the spout is in the image ROI in %d of %d frames\n",
                to_string(protocol), frames_with_body, frames);
    // The chord cone starts just upstream of the spout, on the lip: the body is always in it.
    // The upright cone hangs from the opening's centre: the body is in it when it lies below
    // the opening (tilt < 90°) or the camera looks down on it, about half the frames.
    if (protocol == PlannerProtocol::kChord)
      EXPECT_GE(frames_with_body, frames * 9 / 10);
    else
      EXPECT_GE(frames_with_body, frames * 45 / 100);
  }
}

}  // namespace
}  // namespace stereoflow
