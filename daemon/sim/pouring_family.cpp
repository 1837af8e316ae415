// The pouring scene family: every parameter of a scenario's look, motion, rig and receiver
// drawn from its range by (scenario, seed). The ranges are docs/algorithms/synthetic_scenes.md
// ("The family"); seed 1 is the reference member pouring_scenario(name).
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <random>

#include "daemon/sim/pouring_scene.hpp"

namespace stereoflow {

namespace {

// Draws from a 64-bit Mersenne twister (its sequence is fixed by the standard) with this
// file's own conversions, so a member is the same with any standard library.
class Draw {
 public:
  Draw(const std::string& name, uint64_t seed) {
    uint64_t h = 1469598103934665603ULL;  // FNV-1a of the name: scenarios differ at one seed
    for (const char c : name) h = (h ^ static_cast<uint8_t>(c)) * 1099511628211ULL;
    gen_.seed(h ^ (seed * 0x9e3779b97f4a7c15ULL));
  }
  double uniform(double lo, double hi) {
    return lo + (hi - lo) * static_cast<double>(gen_() >> 11) * (1.0 / 9007199254740992.0);
  }
  int integer(int lo, int hi) {  // [lo, hi]
    return std::min(hi, lo + static_cast<int>(uniform(0, 1) * (hi - lo + 1)));
  }
  bool chance(double p) { return uniform(0, 1) < p; }

 private:
  std::mt19937_64 gen_;
};

// Everything in time moves by dt (the path, the pours); the duration grows by dt.
void delay(PouringScenario& s, double dt) {
  for (auto& g : s.path) {
    g.t0_s += dt;
    g.t1_s += dt;
  }
  for (auto& iv : s.pour_intervals_s) {
    iv[0] += dt;
    iv[1] += dt;
  }
  s.duration_s += dt;
}

}  // namespace

PouringScenario pouring_family_member(const std::string& name, uint64_t seed, double duration_s) {
  PouringScenario s = duration_s > 0 ? pouring_scenario(name, duration_s) : pouring_scenario(name);
  if (seed == 1) return s;  // the reference member
  Draw d(name, seed);
  const PouringScenario ref = s;

  // The receiving cup and the tray around it.
  PouringLayout& L = s.layout;
  L.receiver_radius_m = d.uniform(0.035, 0.065);
  L.wall_m = d.uniform(0.002, 0.006);
  L.rim_height_m = d.uniform(0.07, 0.12);
  L.look = static_cast<ReceiverLook>(d.integer(0, 2));
  L.has_liquid = d.chance(0.7);
  L.liquid_level_m = L.has_liquid ? d.uniform(0.2, 0.6) * L.rim_height_m : 0.008;
  L.distractor_rings = d.integer(0, 2);
  L.distractor_ring_gap_m = d.uniform(0.005, 0.012);
  L.distractor_stripes = d.chance(0.3);
  L.spout_height_m = L.rim_height_m + d.uniform(0.10, 0.16);
  L.avg_z_min_m = L.rim_height_m + 0.01;
  L.avg_z_max_m = L.spout_height_m - 0.03;
  // The path's targets are offsets from the cup's centre; outside_cup's lie beside the rim, so
  // they move out with a larger cup.
  if (name == "outside_cup") {
    const double k = (L.receiver_radius_m + 0.013) / 0.0617;
    for (auto& g : s.path) {
      g.from_m *= k;
      g.to_m *= k;
    }
  }
  double reach = 0;
  for (const auto& g : s.path)
    reach = std::max({reach, std::abs(g.from_m[0]), std::abs(g.from_m[1]), std::abs(g.to_m[0]),
                      std::abs(g.to_m[1])});
  L.tray_half_size_m =
      std::max({0.075, L.receiver_radius_m + 0.02 + L.distractor_rings * L.distractor_ring_gap_m,
                reach + 0.015});

  // The source container.
  SourceContainer& C = s.container;
  C.shape = static_cast<SourceContainer::Shape>(d.integer(0, 2));
  C.radius_m = d.uniform(0.025, 0.05);
  C.height_m = d.uniform(0.09, 0.18);
  C.neck_radius_m = d.uniform(0.010, 0.018);
  C.neck_height_m = d.uniform(0.02, 0.05);
  C.texture = static_cast<SourceContainer::Texture>(d.integer(0, 2));
  C.albedo = d.uniform(0.15, 0.85);
  C.pattern_period_m = d.uniform(0.006, 0.02);

  // Its motion: tilt, pouring direction, approach and retreat, wobble, shaking.
  s.tilt_deg = s.material == PourMaterial::kNone ? d.uniform(60, 130) : d.uniform(95, 120);
  s.pour_azimuth_deg = d.uniform(60, 120);
  s.approach_m = d.chance(0.75) ? d.uniform(0.03, 0.12) : 0.0;
  s.retreat_m = d.chance(0.75) ? d.uniform(0.03, 0.12) : 0.0;
  s.approach_s = d.uniform(0.4, 0.8);
  s.wobble_deg = d.uniform(0, 5);
  s.wobble_hz = d.uniform(0.8, 3.0);
  if (s.material == PourMaterial::kPowder) {
    s.shake_amplitude_m = d.uniform(0.008, 0.015);
    s.shake_hz = d.uniform(2.5, 4.5);
  } else {
    s.shake_amplitude_m = d.uniform(0, 0.004);
    s.shake_hz = d.uniform(2.0, 5.0);
  }

  // The stream and the materials.
  s.exit_speed_mps = d.uniform(0.05, 0.5);
  s.stream_diameter_m = ref.stream_diameter_m * d.uniform(0.8, 1.25);
  if (s.material == PourMaterial::kCoke) s.wave_speed_mps = d.uniform(0.01, 0.05);
  s.jelly_slot_s = d.uniform(0.08, 0.15);
  s.jelly_on_min = d.uniform(0.25, 0.45);
  s.powder_particles = d.integer(3, 8);
  s.powder_density = d.uniform(0.3, 0.6);
  s.dish_opacity = d.uniform(0.2, 0.5);

  // The rig: placement, roll, baseline, focal length (longer further away, so the scene
  // keeps about its size in the image), vibration, sensor.
  PouringRig& R = s.rig;
  R.look_at_m = cv::Vec3d(d.uniform(-0.01, 0.01), 0.005 + d.uniform(-0.01, 0.01),
                          0.13 + (L.rim_height_m - 0.09) + d.uniform(-0.01, 0.01));
  const double distance = d.uniform(0.35, 0.8);
  R.place(distance, d.uniform(160, 212), d.uniform(8, 40));
  R.roll_deg = d.uniform(-8, 8);
  R.baseline_m = d.uniform(0.06, 0.12);
  R.focal_scale = d.uniform(0.9, 1.1) * std::pow(distance / 0.362, 0.8);
  s.vibration_px = d.uniform(0, 0.4);
  s.vibration_rotation_px = d.uniform(0, 0.3);
  s.noise_sigma = d.uniform(1.5, 3.0);
  s.flicker = d.uniform(0, 0.05);
  s.exposure_s = d.uniform(0.002, 0.008);

  // Lighting.
  s.light.aim(d.uniform(0, 360), d.uniform(30, 80));
  s.light.level = d.uniform(0.7, 1.3);

  // Static high-contrast structure beside and behind the stream.
  StaticStructure& st = s.structure;
  st.wall_band_contrast = d.chance(0.5) ? d.uniform(0.3, 0.8) : 0.0;
  st.wall_band_period_m = d.uniform(0.02, 0.08);
  st.wall_stripe_contrast = d.chance(0.5) ? d.uniform(0.3, 0.8) : 0.0;
  st.wall_stripe_period_m = d.uniform(0.01, 0.05);
  st.table_edge_contrast = d.chance(0.5) ? d.uniform(0.3, 0.8) : 0.0;
  st.table_edge_x_m = d.uniform(0.1, 0.4);
  st.mat_contrast = d.chance(0.5) ? d.uniform(0.3, 0.8) : 0.0;
  st.mat_period_m = d.uniform(0.01, 0.03);
  st.mat_centre_m =
      cv::Vec2d(d.uniform(-0.05, 0.2), (d.chance(0.5) ? 1 : -1) * d.uniform(0.14, 0.2));

  // The approach happens before the scenario's first moment, the retreat after its last.
  if (s.approach_m > 0) delay(s, s.approach_s);
  if (s.retreat_m > 0) s.duration_s += s.approach_s;
  return s;
}

}  // namespace stereoflow
