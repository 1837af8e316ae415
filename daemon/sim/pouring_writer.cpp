// Writes a pouring scene as the sequence directory of docs/formats.md, with truth, scene.yaml and
// the planner's control.yaml.
#include <cstdio>
#include <fstream>

#include <yaml-cpp/yaml.h>

#include "daemon/core/input_error.hpp"
#include "daemon/sim/pouring_scene.hpp"

namespace stereoflow {

namespace {
void emit_vec(YAML::Emitter& e, const cv::Vec3d& v) {
  e << YAML::Flow << YAML::BeginSeq << v[0] << v[1] << v[2] << YAML::EndSeq;
}
}  // namespace

void write_scene_yaml(const std::filesystem::path& path, const PouringScene& scene,
                      PlannerProtocol protocol) {
  const PouringScenario& s = scene.scenario();
  const PouringLayout& L = scene.layout();
  YAML::Emitter e;
  e.SetDoublePrecision(8);
  e << YAML::BeginMap;
  e << YAML::Key << "scenario" << YAML::Value << s.name;
  e << YAML::Key << "seed" << YAML::Value << scene.seed();
  e << YAML::Key << "protocol" << YAML::Value << to_string(protocol);
  e << YAML::Key << "material" << YAML::Value << to_string(s.material);
  e << YAML::Key << "fps" << YAML::Value << scene.fps();
  e << YAML::Key << "duration_s" << YAML::Value << s.duration_s;
  e << YAML::Key << "frame_count" << YAML::Value << scene.frame_count();
  e << YAML::Key << "t0_ns" << YAML::Value << scene.capture_time_ns(Side::kLeft, 0);
  e << YAML::Key << "right_offset_ns" << YAML::Value << scene.right_offset_ns();
  e << YAML::Key << "timestamp_jitter_ns" << YAML::Value << 500000;
  e << YAML::Key << "world_frame" << YAML::Value << "z up, metres, table top at z = 0";
  e << YAML::Key << "receiver" << YAML::Value << YAML::BeginMap;
  const cv::Vec3d opening = L.receiver_centre_m + cv::Vec3d(0, 0, L.rim_height_m);
  e << YAML::Key << "centre" << YAML::Value;
  emit_vec(e, opening);
  e << YAML::Key << "base_centre" << YAML::Value;
  emit_vec(e, L.receiver_centre_m);
  e << YAML::Key << "radius_m" << YAML::Value << L.receiver_radius_m;
  e << YAML::Key << "rim_height_m" << YAML::Value << L.rim_height_m;
  e << YAML::Key << "liquid_level_m" << YAML::Value << L.liquid_level_m;
  e << YAML::Key << "wall_m" << YAML::Value << L.wall_m;
  e << YAML::Key << "has_liquid" << YAML::Value << L.has_liquid;
  e << YAML::Key << "look" << YAML::Value << to_string(L.look);
  e << YAML::Key << "distractor_rings" << YAML::Value << L.distractor_rings;
  e << YAML::Key << "distractor_ring_gap_m" << YAML::Value << L.distractor_ring_gap_m;
  e << YAML::Key << "distractor_stripes" << YAML::Value << L.distractor_stripes;
  e << YAML::EndMap;
  e << YAML::Key << "spout_height_m" << YAML::Value << L.receiver_centre_m[2] + L.spout_height_m;
  e << YAML::Key << "tray" << YAML::Value << YAML::Flow << YAML::BeginMap << YAML::Key
    << "half_size_m" << YAML::Value << L.tray_half_size_m << YAML::Key << "wall_height_m"
    << YAML::Value << L.tray_wall_height_m << YAML::EndMap;
  e << YAML::Key << "avg_z_min" << YAML::Value << L.receiver_centre_m[2] + L.avg_z_min_m;
  e << YAML::Key << "avg_z_max" << YAML::Value << L.receiver_centre_m[2] + L.avg_z_max_m;
  e << YAML::Key << "rim_polyline" << YAML::Value << YAML::BeginSeq;
  for (const auto& p : L.rim_polyline(36)) emit_vec(e, cv::Vec3d(p.x, p.y, p.z));
  e << YAML::EndSeq;
  e << YAML::Key << "pour_intervals_s" << YAML::Value << YAML::BeginSeq;
  for (const auto& iv : s.pour_intervals_s)
    e << YAML::Flow << YAML::BeginSeq << iv[0] << iv[1] << YAML::EndSeq;
  e << YAML::EndSeq;
  // The path of the stream's target (offsets from the receiver's centre, see PathSegment).
  e << YAML::Key << "path" << YAML::Value << YAML::BeginSeq;
  for (const PathSegment& g : s.path) {
    e << YAML::Flow << YAML::BeginMap << YAML::Key << "t" << YAML::Value << YAML::Flow
      << YAML::BeginSeq << g.t0_s << g.t1_s << YAML::EndSeq;
    if (g.kind == PathSegment::Kind::kMove) {
      e << YAML::Key << "from" << YAML::Value << YAML::Flow << YAML::BeginSeq << g.from_m[0]
        << g.from_m[1] << YAML::EndSeq << YAML::Key << "to" << YAML::Value << YAML::Flow
        << YAML::BeginSeq << g.to_m[0] << g.to_m[1] << YAML::EndSeq;
    } else {
      e << YAML::Key << "circle_centre" << YAML::Value << YAML::Flow << YAML::BeginSeq
        << g.centre_m[0] << g.centre_m[1] << YAML::EndSeq << YAML::Key << "radius_m" << YAML::Value
        << g.radius_m << YAML::Key << "turns" << YAML::Value << g.turns;
    }
    e << YAML::EndMap;
  }
  e << YAML::EndSeq;
  e << YAML::Key << "stream_diameter_m" << YAML::Value << s.stream_diameter_m;
  e << YAML::Key << "exit_speed_mps" << YAML::Value << s.exit_speed_mps;
  e << YAML::Key << "wave_speed_mps" << YAML::Value << s.wave_speed_mps;
  e << YAML::Key << "shake_amplitude_m" << YAML::Value << s.shake_amplitude_m;
  e << YAML::Key << "shake_hz" << YAML::Value << s.shake_hz;
  e << YAML::Key << "vibration_px" << YAML::Value << s.vibration_px;
  e << YAML::Key << "vibration_rotation_px" << YAML::Value << s.vibration_rotation_px;
  e << YAML::Key << "noise_sigma" << YAML::Value << s.noise_sigma;
  e << YAML::Key << "flicker" << YAML::Value << s.flicker;
  e << YAML::Key << "exposure_s" << YAML::Value << s.exposure_s;
  const SourceContainer& c = s.container;
  e << YAML::Key << "source_container" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "shape" << YAML::Value << to_string(c.shape);
  e << YAML::Key << "radius_m" << YAML::Value << c.radius_m;
  e << YAML::Key << "height_m" << YAML::Value << c.height_m;
  if (c.shape == SourceContainer::Shape::kBottle) {
    e << YAML::Key << "neck_radius_m" << YAML::Value << c.neck_radius_m;
    e << YAML::Key << "neck_height_m" << YAML::Value << c.neck_height_m;
  }
  e << YAML::Key << "texture" << YAML::Value << to_string(c.texture);
  if (c.texture == SourceContainer::Texture::kPattern)
    e << YAML::Key << "pattern_period_m" << YAML::Value << c.pattern_period_m;
  e << YAML::Key << "albedo" << YAML::Value << c.albedo;
  e << YAML::Key << "tilt_deg" << YAML::Value << s.tilt_deg;
  e << YAML::Key << "pour_azimuth_deg" << YAML::Value << s.pour_azimuth_deg;
  e << YAML::Key << "approach_m" << YAML::Value << s.approach_m;
  e << YAML::Key << "retreat_m" << YAML::Value << s.retreat_m;
  e << YAML::Key << "approach_s" << YAML::Value << s.approach_s;
  e << YAML::Key << "wobble_deg" << YAML::Value << s.wobble_deg;
  e << YAML::Key << "wobble_hz" << YAML::Value << s.wobble_hz;
  e << YAML::EndMap;
  e << YAML::Key << "spout_start" << YAML::Value;
  emit_vec(e, scene.spout(0.0));
  e << YAML::Key << "materials" << YAML::Value << YAML::Flow << YAML::BeginMap << YAML::Key
    << "jelly_slot_s" << YAML::Value << s.jelly_slot_s << YAML::Key << "jelly_on_min" << YAML::Value
    << s.jelly_on_min << YAML::Key << "powder_particles" << YAML::Value << s.powder_particles
    << YAML::Key << "powder_density" << YAML::Value << s.powder_density << YAML::Key
    << "dish_opacity" << YAML::Value << s.dish_opacity << YAML::EndMap;
  const PouringRig& r = s.rig;
  e << YAML::Key << "rig" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "camera" << YAML::Value;
  emit_vec(e, r.camera_m);
  e << YAML::Key << "look_at" << YAML::Value;
  emit_vec(e, r.look_at_m);
  e << YAML::Key << "distance_m" << YAML::Value << r.distance_m();
  e << YAML::Key << "azimuth_deg" << YAML::Value << r.azimuth_deg();
  e << YAML::Key << "elevation_deg" << YAML::Value << r.elevation_deg();
  e << YAML::Key << "roll_deg" << YAML::Value << r.roll_deg;
  e << YAML::Key << "baseline_m" << YAML::Value << r.baseline_m;
  e << YAML::Key << "focal_scale" << YAML::Value << r.focal_scale;
  e << YAML::EndMap;
  e << YAML::Key << "light" << YAML::Value << YAML::Flow << YAML::BeginMap << YAML::Key
    << "azimuth_deg" << YAML::Value << s.light.azimuth_deg() << YAML::Key << "elevation_deg"
    << YAML::Value << s.light.elevation_deg() << YAML::Key << "level" << YAML::Value
    << s.light.level << YAML::EndMap;
  const StaticStructure& st = s.structure;
  e << YAML::Key << "structure" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "wall_band_contrast" << YAML::Value << st.wall_band_contrast;
  e << YAML::Key << "wall_band_period_m" << YAML::Value << st.wall_band_period_m;
  e << YAML::Key << "wall_stripe_contrast" << YAML::Value << st.wall_stripe_contrast;
  e << YAML::Key << "wall_stripe_period_m" << YAML::Value << st.wall_stripe_period_m;
  e << YAML::Key << "table_edge_contrast" << YAML::Value << st.table_edge_contrast;
  e << YAML::Key << "table_edge_x_m" << YAML::Value << st.table_edge_x_m;
  e << YAML::Key << "mat_contrast" << YAML::Value << st.mat_contrast;
  e << YAML::Key << "mat_period_m" << YAML::Value << st.mat_period_m;
  e << YAML::Key << "mat_centre" << YAML::Value << YAML::Flow << YAML::BeginSeq
    << st.mat_centre_m[0] << st.mat_centre_m[1] << YAML::EndSeq;
  e << YAML::EndMap;
  if (s.plain_arm.enabled) {
    const PlainArm& a = s.plain_arm;
    e << YAML::Key << "plain_arm" << YAML::Value << YAML::BeginMap;
    e << YAML::Key << "centre" << YAML::Value;
    emit_vec(e, a.centre_m);
    e << YAML::Key << "half_size_m" << YAML::Value;
    emit_vec(e, a.half_size_m);
    e << YAML::Key << "sway_m" << YAML::Value;
    emit_vec(e, a.sway_m);
    e << YAML::Key << "sway_hz" << YAML::Value << a.sway_hz;
    e << YAML::Key << "albedo" << YAML::Value << a.albedo;
    e << YAML::EndMap;
  }
  e << YAML::EndMap;
  std::ofstream f(path);
  if (!f) throw InputError(path.string(), "cannot open for writing");
  f << e.c_str() << '\n';
  if (!f) throw InputError(path.string(), "write failed");
}

void write_pouring_sequence(const std::filesystem::path& dir, const PouringScenario& s,
                            uint64_t seed, const PouringWriteOptions& options) {
  PouringScene scene(s, seed, options.right_offset_ns);
  SequenceWriter writer(dir, scene.calibration(), options.image_ext);
  std::error_code ec;
  std::filesystem::create_directories(dir / "truth_points", ec);
  if (ec) throw InputError((dir / "truth_points").string(), "cannot create: " + ec.message());
  const int64_t n = scene.frame_count();
  std::vector<TruthRow> rows;
  rows.reserve(static_cast<size_t>(n));
  std::vector<TruthDynamicsRow> dynamics;
  dynamics.reserve(static_cast<size_t>(n));
  cv::Mat left, right;
  std::vector<cv::Point3f> pts;
  for (int64_t i = 0; i < n; ++i) {
    scene.render(Side::kLeft, i, left);
    scene.render(Side::kRight, i, right);
    writer.add(left, right, scene.capture_time_ns(Side::kLeft, i),
               scene.capture_time_ns(Side::kRight, i));
    rows.push_back(scene.truth(i));
    dynamics.push_back(scene.truth_dynamics(i));
    scene.truth_points(i, pts);
    char name[32];
    std::snprintf(name, sizeof(name), "%06lld.csv", static_cast<long long>(i));
    write_points_csv(dir / "truth_points" / name, pts);
    if (options.progress) options.progress(i + 1, n);
  }
  write_truth(dir / "truth.csv", rows);
  write_truth_dynamics(dir / "truth_dynamics.csv", dynamics);
  write_scene_yaml(dir / "scene.yaml", scene, options.protocol);
  save_control_script(dir / "control.yaml", scene.planner_requests(options.protocol));
}

}  // namespace stereoflow
