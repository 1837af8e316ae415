#include "daemon/io/pipeline_config.hpp"

#include <utility>
#include <vector>

#include "daemon/core/input_error.hpp"
#include "daemon/io/control_script.hpp"
#include "daemon/io/path_check.hpp"
#include "daemon/io/yaml_util.hpp"

namespace stereoflow {

const char* const kDaemonConfigSections[] = {"cameras",    "api",     "foxglove", "service",
                                             "depth_flow", "opening", nullptr};

namespace {

void parse_stereo(const YAML::Node& n, FlowStereo::Params& s, const std::string& file,
                  const std::string& path) {
  yaml_reject_unknown(n,
                      {"row_step",
                       "match_threshold",
                       "exist_threshold",
                       "min_depth_m",
                       "max_depth_m",
                       "d_min_px",
                       "d_max_px",
                       "sum_block_rows",
                       "subpixel",
                       "subpixel_fit",
                       "correlation",
                       "tie_break",
                       "positions_from_recent",
                       "recent_both",
                       "recent_fallback",
                       "points_all_block_rows",
                       "points_at_run_centres",
                       "edge_refine",
                       "edge_search_px",
                       "edge_min_gradient",
                       "edge_max_step_px",
                       "edge_unmatched",
                       "edge_support_rows",
                       "roi_whole_runs",
                       "skew_compensation",
                       "skew_track_px"},
                      file, path);
  yaml_read(n, "row_step", s.row_step, file, path, 1, 200);
  yaml_read(n, "match_threshold", s.match_threshold, file, path, 1, 100000);
  yaml_read(n, "exist_threshold", s.exist_threshold, file, path, 0.0, 1.0);
  yaml_read(n, "min_depth_m", s.min_depth_m, file, path, 0.01, 1000.0);
  yaml_read(n, "max_depth_m", s.max_depth_m, file, path, 0.01, 1000.0);
  yaml_read(n, "d_min_px", s.d_min_px, file, path, -1, 4096);
  yaml_read(n, "d_max_px", s.d_max_px, file, path, -1, 4096);
  yaml_read(n, "sum_block_rows", s.sum_block_rows, file, path);
  yaml_read(n, "subpixel", s.subpixel, file, path);
  read_enum(n, "subpixel_fit", s.subpixel_fit,
            {{"parabola", FlowStereo::SubpixelFit::kParabola},
             {"equiangular", FlowStereo::SubpixelFit::kEquiangular}},
            file, path);
  read_enum(n, "correlation", s.correlation,
            {{"binary", FlowStereo::Correlation::kBinary},
             {"min_weighted", FlowStereo::Correlation::kMinWeighted}},
            file, path);
  read_enum(n, "tie_break", s.tie_break,
            {{"plateau_centre", FlowStereo::TieBreak::kPlateauCentre},
             {"first", FlowStereo::TieBreak::kFirst}},
            file, path);
  yaml_read(n, "positions_from_recent", s.positions_from_recent, file, path);
  yaml_read(n, "recent_both", s.recent_both, file, path);
  yaml_read(n, "recent_fallback", s.recent_fallback, file, path);
  yaml_read(n, "points_all_block_rows", s.points_all_block_rows, file, path);
  yaml_read(n, "points_at_run_centres", s.points_at_run_centres, file, path);
  yaml_read(n, "edge_refine", s.edge_refine, file, path);
  yaml_read(n, "edge_search_px", s.edge_search_px, file, path, 1, 8);
  yaml_read(n, "edge_min_gradient", s.edge_min_gradient, file, path, 1, 3 * 255);
  yaml_read(n, "edge_max_step_px", s.edge_max_step_px, file, path, 0.01, 8.0);
  read_enum(n, "edge_unmatched", s.edge_unmatched,
            {{"block_disparity", FlowStereo::EdgeUnmatched::kBlockDisparity},
             {"block_median", FlowStereo::EdgeUnmatched::kBlockMedian},
             {"drop", FlowStereo::EdgeUnmatched::kDrop},
             {"drop_isolated", FlowStereo::EdgeUnmatched::kDropIsolated}},
            file, path);
  yaml_read(n, "edge_support_rows", s.edge_support_rows, file, path, 0, 10000);
  yaml_read(n, "roi_whole_runs", s.roi_whole_runs, file, path);
  yaml_read(n, "skew_compensation", s.skew_compensation, file, path);
  yaml_read(n, "skew_track_px", s.skew_track_px, file, path, 1, 8);
  if (s.min_depth_m >= s.max_depth_m)
    throw InputError(yaml_where(file, n, path + ".min_depth_m"), "must be less than max_depth_m");
  if (s.d_min_px >= 0 && s.d_max_px >= 0 && s.d_min_px > s.d_max_px)
    throw InputError(yaml_where(file, n, path + ".d_min_px"), "must not exceed d_max_px");
}

void parse_summary(const YAML::Node& n, PouringParams& pp, const std::string& file,
                   const std::string& path) {
  FlowSummarizer::Params& s = pp.summary;
  yaml_reject_unknown(n, {"min_points", "z_min_m", "z_max_m", "landing_z_m"}, file, path);
  yaml_read(n, "min_points", s.min_points, file, path, 1, 1000000);
  yaml_read(n, "landing_z_m", pp.stream.landing_z_m, file, path, -1000.0, 1000.0);
  yaml_read(n, "z_min_m", s.z_min_m, file, path);
  yaml_read(n, "z_max_m", s.z_max_m, file, path);
  if (s.z_min_m >= s.z_max_m)
    throw InputError(yaml_where(file, n, path + ".z_min_m"), "must be less than z_max_m");
}

void parse_change(const YAML::Node& n, MotionCue::Params& c, const std::string& file,
                  const std::string& path) {
  yaml_reject_unknown(
      n,
      {"change_sigma",         "grow_sigma",         "min_component_px", "open_height",
       "compensate_motion",    "compensate_gain",    "noise_floor",      "noise_sample_step",
       "reject_rigid",         "rigid_block_px",     "rigid_explained",  "rigid_min_changed",
       "rigid_min_extent_px",  "rigid_min_isotropy", "rigid_slice_test", "rigid_hold_frames",
       "sustain_frames",       "sustain_rows",       "sustain_factor",   "sustain_min_component_px",
       "sustain_min_length_px"},
      file, path);
  yaml_read(n, "change_sigma", c.change_sigma, file, path, 0.5, 100.0);
  yaml_read(n, "grow_sigma", c.grow_sigma, file, path, 0.0, 100.0);
  yaml_read(n, "min_component_px", c.min_component_px, file, path, 1, 1000000);
  yaml_read(n, "open_height", c.open_height, file, path, 0, 31);
  yaml_read(n, "compensate_motion", c.compensate_motion, file, path);
  yaml_read(n, "compensate_gain", c.compensate_gain, file, path);
  yaml_read(n, "noise_floor", c.noise_floor, file, path, 0.0, 50.0);
  yaml_read(n, "noise_sample_step", c.noise_sample_step, file, path, 1, 64);
  yaml_read(n, "reject_rigid", c.reject_rigid, file, path);
  yaml_read(n, "rigid_block_px", c.rigid_block_px, file, path, 4, 64);
  yaml_read(n, "rigid_explained", c.rigid_explained, file, path, 0.0, 1.0);
  yaml_read(n, "rigid_min_changed", c.rigid_min_changed, file, path, 0.0, 1.0);
  yaml_read(n, "rigid_min_extent_px", c.rigid_min_extent_px, file, path, 0.0, 10000.0);
  yaml_read(n, "rigid_hold_frames", c.rigid_hold_frames, file, path, 0, 10000);
  yaml_read(n, "rigid_min_isotropy", c.rigid_min_isotropy, file, path, 0.0, 1.0);
  yaml_read(n, "rigid_slice_test", c.rigid_slice_test, file, path);
  yaml_read(n, "sustain_frames", c.sustain_frames, file, path, 0, 16);
  yaml_read(n, "sustain_rows", c.sustain_rows, file, path, 1, 101);
  yaml_read(n, "sustain_factor", c.sustain_factor, file, path, 0.1, 100.0);
  yaml_read(n, "sustain_min_component_px", c.sustain_min_component_px, file, path, 1, 1000000);
  yaml_read(n, "sustain_min_length_px", c.sustain_min_length_px, file, path, 0, 1000);
}

void parse_hold(const YAML::Node& n, StreamHold::Params& h, const std::string& file,
                const std::string& path) {
  yaml_reject_unknown(n,
                      {"enabled", "foreground_sigma", "background_sigma", "evidence_frames",
                       "leave_ratio", "shift_tolerance_px", "background_frames", "max_still_frames",
                       "fill_gap_px", "seed_min_px", "seed_min_length_px", "seed_max_width_px",
                       "min_held_px", "mark_vacated", "vacated_seen_leaving", "camera_move_px"},
                      file, path);
  yaml_read(n, "enabled", h.enabled, file, path);
  yaml_read(n, "foreground_sigma", h.foreground_sigma, file, path, 0.0, 100.0);
  yaml_read(n, "background_sigma", h.background_sigma, file, path, 0.0, 100.0);
  yaml_read(n, "evidence_frames", h.evidence_frames, file, path, 1, 1000);
  yaml_read(n, "leave_ratio", h.leave_ratio, file, path, 0.0, 1.0);
  yaml_read(n, "vacated_seen_leaving", h.vacated_seen_leaving, file, path);
  yaml_read(n, "shift_tolerance_px", h.shift_tolerance_px, file, path, 0.0, 10.0);
  yaml_read(n, "background_frames", h.background_frames, file, path, 1, 254);
  yaml_read(n, "seed_min_px", h.seed_min_px, file, path, 1, 1000000);
  yaml_read(n, "seed_min_length_px", h.seed_min_length_px, file, path, 0, 1000);
  yaml_read(n, "max_still_frames", h.max_still_frames, file, path, 1, 60000);
  yaml_read(n, "fill_gap_px", h.fill_gap_px, file, path, 0, 1000);
  yaml_read(n, "seed_max_width_px", h.seed_max_width_px, file, path, 0, 10000);
  yaml_read(n, "min_held_px", h.min_held_px, file, path, 0, 1000000);
  yaml_read(n, "mark_vacated", h.mark_vacated, file, path);
  yaml_read(n, "camera_move_px", h.camera_move_px, file, path, 0.0, 1000.0);
}

void parse_fall(const YAML::Node& n, FallingTexture::Params& f, const std::string& file,
                const std::string& path) {
  yaml_reject_unknown(
      n,
      {"enabled", "min_px", "max_px", "fan_deg", "strip_px", "near_px", "ratio", "change_sigma",
       "min_mask_px", "block_px", "reach_px", "memory_frames", "min_blocks"},
      file, path);
  yaml_read(n, "enabled", f.enabled, file, path);
  yaml_read(n, "min_px", f.min_px, file, path, 1, 128);
  yaml_read(n, "max_px", f.max_px, file, path, 1, 128);
  yaml_read(n, "fan_deg", f.fan_deg, file, path, 0.0, 90.0);
  yaml_read(n, "strip_px", f.strip_px, file, path, 3, 31);
  yaml_read(n, "near_px", f.near_px, file, path, 0, 127);
  yaml_read(n, "ratio", f.ratio, file, path, 0.01, 1.0);
  yaml_read(n, "change_sigma", f.change_sigma, file, path, 0.0, 100.0);
  yaml_read(n, "min_mask_px", f.min_mask_px, file, path, 1, 4096);
  yaml_read(n, "block_px", f.block_px, file, path, 4, 64);
  yaml_read(n, "reach_px", f.reach_px, file, path, 0, 10000);
  yaml_read(n, "memory_frames", f.memory_frames, file, path, 1, 254);
  yaml_read(n, "min_blocks", f.min_blocks, file, path, 1, 100000);
  try {
    FallingTexture::validate(f);
  } catch (const InputError& e) {
    throw InputError(yaml_where(file, n, path), e.what());
  }
}

void parse_mask(const YAML::Node& n, FlowMask::Params& m, const std::string& file,
                const std::string& path) {
  yaml_reject_unknown(n,
                      {"cue", "lk_window", "speed_threshold_px", "open_iterations",
                       "lk_confirm_sigma", "change", "hold", "fall", "temporal_length",
                       "dilate1_iterations", "erode_iterations", "dilate2_iterations",
                       "vertical_kernel", "recent_sustained_frames", "flow_needs_current_motion"},
                      file, path);
  read_enum(n, "cue", m.cue,
            {{"lucas_kanade", FlowMask::Cue::kLucasKanade},
             {"change", FlowMask::Cue::kChange},
             {"combined", FlowMask::Cue::kCombined}},
            file, path);
  yaml_read(n, "lk_window", m.lk_window, file, path, 3, 5);
  if (m.lk_window != 3 && m.lk_window != 5)
    throw InputError(yaml_where(file, n["lk_window"], path + ".lk_window"), "must be 3 or 5");
  yaml_read(n, "speed_threshold_px", m.speed_threshold_px, file, path, 0.0, 1000.0);
  yaml_read(n, "open_iterations", m.open_iterations, file, path, 0, 20);
  yaml_read(n, "lk_confirm_sigma", m.lk_confirm_sigma, file, path, 0.0, 100.0);
  if (const YAML::Node c = n["change"]) parse_change(c, m.change, file, path + ".change");
  if (const YAML::Node c = n["hold"]) parse_hold(c, m.hold, file, path + ".hold");
  if (const YAML::Node c = n["fall"]) parse_fall(c, m.fall, file, path + ".fall");
  yaml_read(n, "temporal_length", m.temporal_length, file, path, 1, 64);
  yaml_read(n, "dilate1_iterations", m.dilate1_iterations, file, path, 0, 100);
  yaml_read(n, "erode_iterations", m.erode_iterations, file, path, 0, 100);
  yaml_read(n, "dilate2_iterations", m.dilate2_iterations, file, path, 0, 100);
  yaml_read(n, "vertical_kernel", m.vertical_kernel, file, path, 1, 255);
  yaml_read(n, "recent_sustained_frames", m.recent_sustained_frames, file, path, 0, 16);
  yaml_read(n, "flow_needs_current_motion", m.flow_needs_current_motion, file, path);
}

void parse_pipeline(const YAML::Node& n, PouringParams& p, const std::string& file) {
  const std::string path = "pipeline";
  yaml_reject_unknown(n, {"preset", "rectify", "mask", "stereo", "pairing", "stereo_decimation"},
                      file, path);
  if (const YAML::Node r = n["rectify"]) {
    yaml_reject_unknown(r, {"keep_focal", "alpha"}, file, path + ".rectify");
    yaml_read(r, "keep_focal", p.rectify.keep_focal, file, path + ".rectify");
    yaml_read(r, "alpha", p.rectify.alpha, file, path + ".rectify", -1.0, 1.0);
  }
  if (const YAML::Node m = n["mask"]) parse_mask(m, p.mask, file, path + ".mask");
  if (const YAML::Node s = n["stereo"]) parse_stereo(s, p.stereo, file, path + ".stereo");
  if (const YAML::Node s = n["pairing"]) {
    yaml_reject_unknown(s, {"max_skew_ms"}, file, path + ".pairing");
    double ms = p.pairing.max_skew_ns * 1e-6;
    yaml_read(s, "max_skew_ms", ms, file, path + ".pairing", 0.0, 1000.0);
    p.pairing.max_skew_ns = static_cast<int64_t>(ms * 1e6);
  }
  yaml_read(n, "stereo_decimation", p.stereo_decimation, file, path, 1, 1000);
}

PouringParams preset_params(const YAML::Node& pipeline, const std::string& file) {
  std::string preset = "default";
  if (pipeline) yaml_read(pipeline, "preset", preset, file, "pipeline");
  if (preset == "default") return PouringParams{};
  if (preset == "paper") return PouringParams::paper();
  throw InputError(yaml_where(file, pipeline["preset"], "pipeline.preset"),
                   "expected default or paper");
}

}  // namespace

YAML::Node load_yaml(const std::filesystem::path& path) {
  if (const std::string why = file_problem(path); !why.empty())
    throw InputError(path.string(), why);
  try {
    return YAML::LoadFile(path.string());
  } catch (const YAML::BadFile&) {
    throw InputError(path.string(), "cannot open for reading");
  } catch (const YAML::Exception& e) {
    throw InputError(path.string() + ":" + std::to_string(e.mark.line + 1), e.msg);
  }
}

PipelineConfig parse_pipeline_config(const YAML::Node& root, const std::string& file) {
  PipelineConfig cfg;
  if (!root || root.IsNull()) return cfg;
  if (!root.IsMap()) throw InputError(yaml_where(file, root, ""), "expected a map of sections");
  for (const auto& kv : root) {
    const std::string key = kv.first.as<std::string>();
    bool known = key == "pipeline" || key == "summary" || key == "roi";
    for (const char* const* s = kDaemonConfigSections; *s; ++s) known |= key == *s;
    if (!known) {
      std::vector<const char*> all = {"pipeline", "summary", "roi"};
      for (const char* const* s = kDaemonConfigSections; *s; ++s) all.push_back(*s);
      std::string best;
      size_t bd = 100;
      for (const char* a : all)
        if (edit_distance(key, a) < bd) {
          bd = edit_distance(key, a);
          best = a;
        }
      throw InputError(
          yaml_where(file, kv.first, key),
          "unknown section" + (bd <= 3 ? " (did you mean '" + best + "'?)" : std::string()));
    }
  }
  const YAML::Node pipeline = root["pipeline"];
  // Checked here, not by yaml-cpp's operator[] (its BadSubscript names no key path).
  if (pipeline && !pipeline.IsNull() && !pipeline.IsMap())
    throw InputError(yaml_where(file, pipeline, "pipeline"), "expected a map of keys");
  cfg.pouring = preset_params(pipeline, file);
  if (pipeline) parse_pipeline(pipeline, cfg.pouring, file);
  if (const YAML::Node s = root["summary"]) parse_summary(s, cfg.pouring, file, "summary");
  if (const YAML::Node r = root["roi"]) cfg.roi = parse_roi(r, file, "roi");
  return cfg;
}

PipelineConfig load_pipeline_config(const std::filesystem::path& path) {
  return parse_pipeline_config(load_yaml(path), path.string());
}

void set_pipeline_param(PipelineConfig& cfg, const std::string& key, const std::string& value) {
  // Build the one-key document the file would hold and parse it with the same code, so runtime
  // changes get exactly the file's checks.
  const size_t dot1 = key.find('.');
  if (dot1 == std::string::npos)
    throw InputError(key, "expected a dotted key such as pipeline.stereo.match_threshold");
  const std::string section = key.substr(0, dot1);
  YAML::Node leaf;
  try {
    leaf = YAML::Load(value);
  } catch (const YAML::Exception& e) {
    throw InputError(key, "value is not valid YAML: " + e.msg);
  }
  std::vector<std::string> parts;
  for (size_t s = 0, e; s <= key.size(); s = e + 1) {
    e = key.find('.', s);
    if (e == std::string::npos) e = key.size();
    parts.push_back(key.substr(s, e - s));
  }
  YAML::Node node = leaf;
  for (size_t i = parts.size(); i-- > 1;) {
    YAML::Node m(YAML::NodeType::Map);
    m[parts[i]] = node;
    node = m;
  }
  const std::string where = "SetParams " + key;
  // Parse into a copy: a rejected value leaves the running configuration untouched.
  PouringParams next = cfg.pouring;
  if (section == "pipeline") {
    if (parts.size() >= 2 && parts[1] == "preset")
      throw InputError(key, "the preset is chosen at start; set individual keys instead");
    parse_pipeline(node, next, where);
  } else if (section == "summary") {
    parse_summary(node, next, where, "summary");
  } else {
    throw InputError(key, "not a runtime tunable (sections: pipeline, summary)");
  }
  cfg.pouring = next;
}

}  // namespace stereoflow
