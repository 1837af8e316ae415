#include "daemon/io/depth_flow_config.hpp"

#include <cmath>

#include "daemon/core/input_error.hpp"
#include "daemon/io/yaml_util.hpp"

namespace stereoflow {

namespace {

// Each enum's names: the parse_* functions read by them, emit_depth_flow_config writes by
// them (the first for a value not listed; parsing only ever sets listed ones).
const EnumNames<Disparity::Matcher> kMatcherNames = {{"bm", Disparity::Matcher::kBM},
                                                     {"sgbm", Disparity::Matcher::kSGBM}};
const EnumNames<DenseOpticalFlow::Method> kMethodNames = {
    {"dis", DenseOpticalFlow::Method::kDIS},
    {"lucas_kanade", DenseOpticalFlow::Method::kLucasKanade}};
const EnumNames<int> kPresetNames = {
    {"ultrafast", static_cast<int>(cv::DISOpticalFlow::PRESET_ULTRAFAST)},
    {"fast", static_cast<int>(cv::DISOpticalFlow::PRESET_FAST)},
    {"medium", static_cast<int>(cv::DISOpticalFlow::PRESET_MEDIUM)}};
const EnumNames<DepthFlow::Sampling> kSamplingNames = {
    {"edge_aware", DepthFlow::Sampling::kEdgeAware}, {"nearest", DepthFlow::Sampling::kNearest}};
const EnumNames<EgoMotion::Source> kSourceNames = {{"auto", EgoMotion::Source::kAuto},
                                                   {"odometry", EgoMotion::Source::kOdometry},
                                                   {"estimated", EgoMotion::Source::kEstimated}};

void parse_disparity(const YAML::Node& n, Disparity::Params& d, const std::string& file,
                     const std::string& path) {
  yaml_reject_unknown(
      n,
      {"matcher", "num_disparities", "min_disparity", "block_size", "uniqueness_ratio",
       "texture_threshold", "speckle_window_size", "speckle_range_px", "matcher_disp12_max_diff",
       "left_right_check", "left_right_max_diff_px"},
      file, path);
  read_enum(n, "matcher", d.matcher, kMatcherNames, file, path);
  yaml_read(n, "num_disparities", d.num_disparities, file, path, 0, 512);
  if (d.num_disparities % 16 != 0)
    throw InputError(yaml_where(file, n["num_disparities"], path + ".num_disparities"),
                     "must be a multiple of 16 (0: from the working range)");
  yaml_read(n, "min_disparity", d.min_disparity, file, path, -1, 512);
  yaml_read(n, "block_size", d.block_size, file, path, 0, 51);
  if (d.block_size != 0 && d.block_size % 2 == 0)
    throw InputError(yaml_where(file, n["block_size"], path + ".block_size"),
                     "must be odd (or 0: the matcher's default)");
  if (d.matcher == Disparity::Matcher::kBM && d.block_size != 0 && d.block_size < 5)
    throw InputError(yaml_where(file, n["block_size"], path + ".block_size"),
                     "bm needs a block of at least 5 px");
  yaml_read(n, "uniqueness_ratio", d.uniqueness_ratio, file, path, 0, 100);
  yaml_read(n, "texture_threshold", d.texture_threshold, file, path, 0, 100000);
  yaml_read(n, "speckle_window_size", d.speckle_window_size, file, path, 0, 100000);
  yaml_read(n, "speckle_range_px", d.speckle_range_px, file, path, 0, 64);
  yaml_read(n, "matcher_disp12_max_diff", d.matcher_disp12_max_diff, file, path, -1, 512);
  yaml_read(n, "left_right_check", d.left_right_check, file, path);
  yaml_read(n, "left_right_max_diff_px", d.left_right_max_diff_px, file, path, 0.0, 64.0);
}

void parse_flow(const YAML::Node& n, DenseOpticalFlow::Params& f, const std::string& file,
                const std::string& path) {
  yaml_reject_unknown(
      n,
      {"method", "dis_preset", "dis_finest_scale", "lk_window", "forward_backward_check",
       "forward_backward_max_diff_px", "check_finest_scale"},
      file, path);
  read_enum(n, "method", f.method, kMethodNames, file, path);
  read_enum(n, "dis_preset", f.dis_preset, kPresetNames, file, path);
  yaml_read(n, "dis_finest_scale", f.dis_finest_scale, file, path, -1, 6);
  yaml_read(n, "lk_window", f.lk_window, file, path, 3, 5);
  if (f.lk_window != 3 && f.lk_window != 5)
    throw InputError(yaml_where(file, n["lk_window"], path + ".lk_window"), "must be 3 or 5");
  yaml_read(n, "forward_backward_check", f.forward_backward_check, file, path);
  yaml_read(n, "forward_backward_max_diff_px", f.forward_backward_max_diff_px, file, path, 0.0,
            64.0);
  yaml_read(n, "check_finest_scale", f.check_finest_scale, file, path, -1, 6);
}

void parse_consistency(const YAML::Node& n, DepthFlow::Params& d, const std::string& file,
                       const std::string& path) {
  yaml_reject_unknown(n, {"sampling", "max_depth_m", "max_disparity_change_px", "max_speed_mps"},
                      file, path);
  read_enum(n, "sampling", d.sampling, kSamplingNames, file, path);
  yaml_read(n, "max_depth_m", d.max_depth_m, file, path, 0.1, 1000.0);
  yaml_read(n, "max_disparity_change_px", d.max_disparity_change_px, file, path, 0.0, 512.0);
  yaml_read(n, "max_speed_mps", d.max_speed_mps, file, path, 0.0, 1000.0);
}

void parse_ego(const YAML::Node& n, EgoMotion::Params& e, const std::string& file,
               const std::string& path) {
  yaml_reject_unknown(
      n,
      {"source", "sample_step_px", "ransac_iterations", "inlier_sigmas", "min_inlier_fraction",
       "refine_odometry", "max_correction_m", "max_correction_deg"},
      file, path);
  read_enum(n, "source", e.source, kSourceNames, file, path);
  yaml_read(n, "sample_step_px", e.sample_step_px, file, path, 1, 256);
  yaml_read(n, "ransac_iterations", e.ransac_iterations, file, path, 1, 100000);
  yaml_read(n, "inlier_sigmas", e.inlier_sigmas, file, path, 0.1, 100.0);
  yaml_read(n, "min_inlier_fraction", e.min_inlier_fraction, file, path, 0.0, 1.0);
  yaml_read(n, "refine_odometry", e.refine_odometry, file, path);
  yaml_read(n, "max_correction_m", e.max_correction_m, file, path, 0.0, 10.0);
  yaml_read(n, "max_correction_deg", e.max_correction_deg, file, path, 0.0, 90.0);
}

void parse_objects(const YAML::Node& n, MovingObjects::Params& o, const std::string& file,
                   const std::string& path) {
  yaml_reject_unknown(n,
                      {"cell_px", "min_speed_mps", "gate_sigmas", "depth_gap_m", "min_cells",
                       "min_points", "min_extent_m", "max_extent_m", "min_texture_snr",
                       "image_noise_sigma", "min_check_margin", "grow_velocity_ratio"},
                      file, path);
  yaml_read(n, "cell_px", o.cell_px, file, path, 2, 128);
  if (o.sample_step_px > o.cell_px) o.sample_step_px = o.cell_px;
  yaml_read(n, "min_speed_mps", o.min_speed_mps, file, path, 0.0, 100.0);
  yaml_read(n, "gate_sigmas", o.gate_sigmas, file, path, 0.01, 100.0);
  yaml_read(n, "depth_gap_m", o.depth_gap_m, file, path, 0.0, 100.0);
  yaml_read(n, "min_cells", o.min_cells, file, path, 1, 100000);
  yaml_read(n, "min_points", o.min_points, file, path, 0, 100000000);
  yaml_read(n, "min_extent_m", o.min_extent_m, file, path, 0.0, 100.0);
  yaml_read(n, "max_extent_m", o.max_extent_m, file, path, 0.01, 1000.0);
  if (!(o.max_extent_m > o.min_extent_m))
    throw InputError(yaml_where(file, n["max_extent_m"], path + ".max_extent_m"),
                     "must be greater than min_extent_m");
  yaml_read(n, "min_texture_snr", o.min_texture_snr, file, path, 0.0, 1000.0);
  yaml_read(n, "image_noise_sigma", o.image_noise_sigma, file, path, 0.01, 100.0);
  yaml_read(n, "min_check_margin", o.min_check_margin, file, path, 0.0, 1.0);
  yaml_read(n, "grow_velocity_ratio", o.grow_velocity_ratio, file, path, 0.0, 10.0);
}

void parse_tracker(const YAML::Node& n, ObjectTracker::Params& t, const std::string& file,
                   const std::string& path) {
  yaml_reject_unknown(n,
                      {"gate_m", "confirm_hits", "tentative_hits", "consistency_sigmas",
                       "max_misses", "report_misses"},
                      file, path);
  yaml_read(n, "gate_m", t.gate_m, file, path, 0.01, 100.0);
  yaml_read(n, "confirm_hits", t.confirm_hits, file, path, 1, 1000);
  yaml_read(n, "tentative_hits", t.tentative_hits, file, path, 0, 1000);
  yaml_read(n, "consistency_sigmas", t.consistency_sigmas, file, path, 0.0, 1000.0);
  yaml_read(n, "max_misses", t.max_misses, file, path, 0, 1000);
  yaml_read(n, "report_misses", t.report_misses, file, path, 0, 1000);
}

void parse_avoidance(const YAML::Node& n, Avoidance::Params& a, const std::string& file,
                     const std::string& path) {
  yaml_reject_unknown(
      n, {"alpha", "beta", "gamma", "robot_position_m", "horizon_s", "moving_only", "max_range_m"},
      file, path);
  yaml_read(n, "alpha", a.alpha, file, path, 0.0, 1000.0);
  yaml_read(n, "beta", a.beta, file, path, 0.0, 1000.0);
  yaml_read(n, "gamma", a.gamma, file, path, 0.0, 1000.0);
  if (a.alpha + a.beta + a.gamma <= 0.f)
    throw InputError(yaml_where(file, n, path + ".alpha"),
                     "alpha, beta and gamma must not all be 0");
  cv::Vec3d r(a.robot_position_m[0], a.robot_position_m[1], a.robot_position_m[2]);
  yaml_read_vec3(n, "robot_position_m", r, file, path, false);
  for (int k = 0; k < 3; ++k) {
    if (std::abs(r[k]) > 1000.0)
      throw InputError(yaml_where(file, n["robot_position_m"], path + ".robot_position_m"),
                       "must be within 1 km");
    a.robot_position_m[k] = static_cast<float>(r[k]);
  }
  yaml_read(n, "horizon_s", a.horizon_s, file, path, 0.0, 60.0);
  yaml_read(n, "moving_only", a.moving_only, file, path);
  yaml_read(n, "max_range_m", a.max_range_m, file, path, 0.1, 1000.0);
}

template <typename F>
void section(const YAML::Node& root, const char* key, const std::string& file, F parse) {
  if (const YAML::Node n = root[key]) parse(n, file, std::string("depth_flow.") + key);
}

}  // namespace

DepthFlowConfig parse_depth_flow_config(const YAML::Node& n, const std::string& file) {
  DepthFlowConfig c;
  if (!n || n.IsNull()) return c;
  const std::string path = "depth_flow";
  yaml_reject_unknown(
      n,
      {"queue_depth", "thread_nice", "grid_step_px", "max_frame_gap_s", "min_depth_m", "disparity",
       "flow", "consistency", "ego_motion", "objects", "tracker", "avoidance"},
      file, path);
  yaml_read(n, "queue_depth", c.queue_depth, file, path, 1, 64);
  yaml_read(n, "thread_nice", c.thread_nice, file, path, 0, 19);
  yaml_read(n, "grid_step_px", c.grid_step_px, file, path, 1, 256);
  yaml_read(n, "max_frame_gap_s", c.pipeline.max_frame_gap_s, file, path, 0.001, 60.0);
  yaml_read(n, "min_depth_m", c.pipeline.min_depth_m, file, path, 0.01, 1000.0);
  DepthFlowPipeline::Params& p = c.pipeline;
  section(n, "disparity", file,
          [&](auto& s, auto& f, auto pth) { parse_disparity(s, p.disparity, f, pth); });
  section(n, "flow", file, [&](auto& s, auto& f, auto pth) { parse_flow(s, p.flow, f, pth); });
  section(n, "consistency", file,
          [&](auto& s, auto& f, auto pth) { parse_consistency(s, p.depth_flow, f, pth); });
  section(n, "ego_motion", file,
          [&](auto& s, auto& f, auto pth) { parse_ego(s, p.ego_motion, f, pth); });
  section(n, "objects", file,
          [&](auto& s, auto& f, auto pth) { parse_objects(s, p.objects, f, pth); });
  section(n, "tracker", file,
          [&](auto& s, auto& f, auto pth) { parse_tracker(s, p.tracker, f, pth); });
  section(n, "avoidance", file,
          [&](auto& s, auto& f, auto pth) { parse_avoidance(s, p.avoidance, f, pth); });
  return c;
}

void emit_depth_flow_config(YAML::Emitter& e, const DepthFlowConfig& c) {
  const DepthFlowPipeline::Params& p = c.pipeline;
  auto kv = [&](const char* k, const auto& v) { e << YAML::Key << k << YAML::Value << v; };
  e << YAML::BeginMap;
  kv("queue_depth", c.queue_depth);
  kv("thread_nice", c.thread_nice);
  kv("grid_step_px", c.grid_step_px);
  kv("max_frame_gap_s", p.max_frame_gap_s);
  kv("min_depth_m", p.min_depth_m);
  e << YAML::Key << "disparity" << YAML::Value << YAML::BeginMap;
  kv("matcher", enum_name(kMatcherNames, p.disparity.matcher));
  kv("num_disparities", p.disparity.num_disparities);
  kv("min_disparity", p.disparity.min_disparity);
  kv("block_size", p.disparity.block_size);
  kv("uniqueness_ratio", p.disparity.uniqueness_ratio);
  kv("texture_threshold", p.disparity.texture_threshold);
  kv("speckle_window_size", p.disparity.speckle_window_size);
  kv("speckle_range_px", p.disparity.speckle_range_px);
  kv("matcher_disp12_max_diff", p.disparity.matcher_disp12_max_diff);
  kv("left_right_check", p.disparity.left_right_check);
  kv("left_right_max_diff_px", p.disparity.left_right_max_diff_px);
  e << YAML::EndMap;
  e << YAML::Key << "flow" << YAML::Value << YAML::BeginMap;
  kv("method", enum_name(kMethodNames, p.flow.method));
  kv("dis_preset", enum_name(kPresetNames, p.flow.dis_preset));
  kv("dis_finest_scale", p.flow.dis_finest_scale);
  kv("lk_window", p.flow.lk_window);
  kv("forward_backward_check", p.flow.forward_backward_check);
  kv("forward_backward_max_diff_px", p.flow.forward_backward_max_diff_px);
  kv("check_finest_scale", p.flow.check_finest_scale);
  e << YAML::EndMap;
  e << YAML::Key << "consistency" << YAML::Value << YAML::BeginMap;
  kv("sampling", enum_name(kSamplingNames, p.depth_flow.sampling));
  kv("max_depth_m", p.depth_flow.max_depth_m);
  kv("max_disparity_change_px", p.depth_flow.max_disparity_change_px);
  kv("max_speed_mps", p.depth_flow.max_speed_mps);
  e << YAML::EndMap;
  e << YAML::Key << "ego_motion" << YAML::Value << YAML::BeginMap;
  kv("source", enum_name(kSourceNames, p.ego_motion.source));
  kv("sample_step_px", p.ego_motion.sample_step_px);
  kv("ransac_iterations", p.ego_motion.ransac_iterations);
  kv("inlier_sigmas", p.ego_motion.inlier_sigmas);
  kv("min_inlier_fraction", p.ego_motion.min_inlier_fraction);
  kv("refine_odometry", p.ego_motion.refine_odometry);
  kv("max_correction_m", p.ego_motion.max_correction_m);
  kv("max_correction_deg", p.ego_motion.max_correction_deg);
  e << YAML::EndMap;
  e << YAML::Key << "objects" << YAML::Value << YAML::BeginMap;
  kv("cell_px", p.objects.cell_px);
  kv("min_speed_mps", p.objects.min_speed_mps);
  kv("gate_sigmas", p.objects.gate_sigmas);
  kv("depth_gap_m", p.objects.depth_gap_m);
  kv("min_cells", p.objects.min_cells);
  kv("min_points", p.objects.min_points);
  kv("min_extent_m", p.objects.min_extent_m);
  kv("max_extent_m", p.objects.max_extent_m);
  kv("min_texture_snr", p.objects.min_texture_snr);
  kv("image_noise_sigma", p.objects.image_noise_sigma);
  kv("min_check_margin", p.objects.min_check_margin);
  kv("grow_velocity_ratio", p.objects.grow_velocity_ratio);
  e << YAML::EndMap;
  e << YAML::Key << "tracker" << YAML::Value << YAML::BeginMap;
  kv("gate_m", p.tracker.gate_m);
  kv("confirm_hits", p.tracker.confirm_hits);
  kv("tentative_hits", p.tracker.tentative_hits);
  kv("consistency_sigmas", p.tracker.consistency_sigmas);
  kv("max_misses", p.tracker.max_misses);
  kv("report_misses", p.tracker.report_misses);
  e << YAML::EndMap;
  e << YAML::Key << "avoidance" << YAML::Value << YAML::BeginMap;
  kv("alpha", p.avoidance.alpha);
  kv("beta", p.avoidance.beta);
  kv("gamma", p.avoidance.gamma);
  e << YAML::Key << "robot_position_m" << YAML::Value << YAML::Flow << YAML::BeginSeq;
  for (int k = 0; k < 3; ++k) e << p.avoidance.robot_position_m[k];
  e << YAML::EndSeq;
  kv("horizon_s", p.avoidance.horizon_s);
  kv("moving_only", p.avoidance.moving_only);
  kv("max_range_m", p.avoidance.max_range_m);
  e << YAML::EndMap;
  e << YAML::EndMap;
}

}  // namespace stereoflow
