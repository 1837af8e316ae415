#include "daemon/io/tunables.hpp"

#include <cmath>

#include "daemon/core/input_error.hpp"
#include "daemon/io/yaml_util.hpp"

namespace stereoflow {

// A field of LiveParams as a double: FIELD is an expression on `p`.
#define SF_NUM(NAME, FIELD, LO, HI, UNIT, INTEGER, LIVE, DESC)                       \
  Tunable {                                                                          \
    NAME, LO, HI, UNIT, INTEGER, LIVE, DESC,                                         \
        [](const LiveParams& p) { return static_cast<double>(p.FIELD); },            \
        [](LiveParams& p, double v) { p.FIELD = static_cast<decltype(p.FIELD)>(v); } \
  }
#define SF_BOOL(NAME, FIELD, LIVE, DESC)                                                       \
  Tunable {                                                                                    \
    NAME, 0, 1, "", true, LIVE, DESC, [](const LiveParams& p) { return p.FIELD ? 1.0 : 0.0; }, \
        [](LiveParams& p, double v) { p.FIELD = v != 0; }                                      \
  }

const std::vector<Tunable>& tunables() {
  static const std::vector<Tunable> kAll = {
      SF_NUM("pipeline.stereo_decimation", pipeline.stereo_decimation, 1, 1000, "pairs", true, true,
             "run the stereo stage on every n-th pair"),
      SF_NUM("pipeline.stereo.row_step", pipeline.stereo.row_step, 1, 120, "rows", true, true,
             "rows per block, one disparity per block (paper: 10)"),
      SF_NUM("pipeline.stereo.match_threshold", pipeline.stereo.match_threshold, 1, 100000, "px",
             true, true, "minimum overlapping pixels at the best disparity (paper: 16)"),
      SF_NUM("pipeline.stereo.exist_threshold", pipeline.stereo.exist_threshold, 0, 1, "", false,
             true, "a pixel exists for the matching points when I_ff > this (paper: 0.08)"),
      SF_NUM("pipeline.stereo.min_depth_m", pipeline.stereo.min_depth_m, 0.01, 100, "m", false,
             true, "nearest depth searched"),
      SF_NUM("pipeline.stereo.max_depth_m", pipeline.stereo.max_depth_m, 0.01, 100, "m", false,
             true, "farthest depth searched"),
      SF_NUM("pipeline.stereo.d_min_px", pipeline.stereo.d_min_px, -1, 4096, "px", true, true,
             "explicit smallest disparity (-1: from the depth range)"),
      SF_NUM("pipeline.stereo.d_max_px", pipeline.stereo.d_max_px, -1, 4096, "px", true, true,
             "explicit largest disparity (-1: from the depth range)"),
      SF_BOOL("pipeline.stereo.sum_block_rows", pipeline.stereo.sum_block_rows, true,
              "correlate all rows of a block instead of one sample row"),
      SF_BOOL("pipeline.stereo.subpixel", pipeline.stereo.subpixel, true,
              "sub-pixel disparity refinement"),
      SF_BOOL("pipeline.stereo.positions_from_recent", pipeline.stereo.positions_from_recent, true,
              "take point positions from this frame's motion only"),
      SF_BOOL("pipeline.stereo.recent_both", pipeline.stereo.recent_both, true,
              "positions_from_recent: require this frame's motion in both cameras"),
      SF_BOOL("pipeline.stereo.recent_fallback", pipeline.stereo.recent_fallback, true,
              "positions_from_recent: a block without this frame's motion takes its points from "
              "the flow images"),
      SF_BOOL("pipeline.stereo.roi_whole_runs", pipeline.stereo.roi_whole_runs, true,
              "a run of position pixels reaching into the image ROI is taken whole"),
      SF_BOOL("pipeline.stereo.points_all_block_rows", pipeline.stereo.points_all_block_rows, true,
              "emit points on every row of a block"),
      SF_BOOL("pipeline.stereo.points_at_run_centres", pipeline.stereo.points_at_run_centres, true,
              "one point per run of matching pixels on a row, at its centre"),
      SF_BOOL("pipeline.stereo.edge_refine", pipeline.stereo.edge_refine, true,
              "refine each run's disparity on the stream's outline in the gray images"),
      SF_NUM("pipeline.stereo.edge_search_px", pipeline.stereo.edge_search_px, 1, 8, "px", true,
             true, "edge_refine: search half-width around each end of a run"),
      SF_NUM("pipeline.stereo.edge_min_gradient", pipeline.stereo.edge_min_gradient, 1, 765,
             "gray levels", true, true,
             "edge_refine: weakest edge used (central difference summed over 3 rows)"),
      SF_NUM("pipeline.stereo.edge_max_step_px", pipeline.stereo.edge_max_step_px, 0.01, 8, "px",
             false, true, "edge_refine: largest change of a run's disparity from the block's"),
      SF_BOOL("pipeline.stereo.skew_compensation", pipeline.stereo.skew_compensation, false,
              "edge_refine: bring each right-image edge to the left capture time with its image "
              "velocity"),
      SF_NUM("pipeline.stereo.skew_track_px", pipeline.stereo.skew_track_px, 1, 8, "px", true, true,
             "skew_compensation: search half-width for a right edge in the right camera's previous "
             "frame"),
      SF_NUM(
          "pipeline.stereo.edge_support_rows", pipeline.stereo.edge_support_rows, 0, 10000, "rows",
          true, true,
          "edge_unmatched drop_isolated: rows within which a refined run keeps an unrefined one"),
      SF_NUM("summary.min_points", pipeline.summary.min_points, 1, 1000000, "points", true, true,
             "flow is reported from this many points on"),
      SF_NUM("summary.z_min_m", pipeline.summary.z_min_m, -1000, 1000, "m", false, true,
             "lowest world z of the averaged points"),
      SF_NUM("summary.z_max_m", pipeline.summary.z_max_m, -1000, 1000, "m", false, true,
             "highest world z of the averaged points"),
      Tunable{"pipeline.pairing.max_skew_ms", 0, 1000, "ms", false, false,
              "frames further apart are not a stereo pair",
              [](const LiveParams& p) {
                return static_cast<double>(p.pipeline.pairing.max_skew_ns) * 1e-6;
              },
              [](LiveParams& p, double v) {
                p.pipeline.pairing.max_skew_ns = static_cast<int64_t>(v * 1e6);
              }},
      SF_BOOL(
          "pipeline.rectify.keep_focal", pipeline.rectify.keep_focal, false,
          "rectified cameras keep the raw focal length (needs a restart: the rectification maps)"),
      SF_NUM("pipeline.rectify.alpha", pipeline.rectify.alpha, -1, 1, "", false, false,
             "stereoRectify free scaling when keep_focal is off (needs a restart: the "
             "rectification maps)"),
      SF_NUM("pipeline.mask.lk_window", pipeline.mask.lk_window, 3, 5, "px", true, true,
             "Lucas-Kanade window side, 3 or 5 (paper: 3)"),
      SF_NUM("pipeline.mask.speed_threshold_px", pipeline.mask.speed_threshold_px, 0, 1000,
             "px/frame", false, true, "LK speed threshold (paper: 5)"),
      SF_NUM("pipeline.mask.open_iterations", pipeline.mask.open_iterations, 0, 20, "iterations",
             true, true, "erode/dilate iterations on the LK mask (paper: 1)"),
      SF_NUM("pipeline.mask.lk_confirm_sigma", pipeline.mask.lk_confirm_sigma, 0, 100, "sigma",
             false, true,
             "combined cue: LK counts where the change exceeds this many noise sigmas"),
      SF_NUM("pipeline.mask.temporal_length", pipeline.mask.temporal_length, 1, 64, "frames", true,
             true, "temporal OR over this many masks (paper: 5)"),
      SF_NUM("pipeline.mask.dilate1_iterations", pipeline.mask.dilate1_iterations, 0, 100,
             "iterations", true, true, "first dilate (paper: 6)"),
      SF_NUM("pipeline.mask.erode_iterations", pipeline.mask.erode_iterations, 0, 100, "iterations",
             true, true, "erode (paper: 8)"),
      SF_NUM("pipeline.mask.dilate2_iterations", pipeline.mask.dilate2_iterations, 0, 100,
             "iterations", true, true, "second dilate (paper: 10)"),
      SF_NUM("pipeline.mask.vertical_kernel", pipeline.mask.vertical_kernel, 1, 255, "px", true,
             true, "height of the vertical mean filter (paper: 20)"),
      SF_NUM("pipeline.mask.change.change_sigma", pipeline.mask.change.change_sigma, 0.5, 100,
             "sigma", false, true, "change cue threshold in noise sigmas"),
      SF_NUM("pipeline.mask.change.open_height", pipeline.mask.change.open_height, 0, 31, "px",
             true, true, "vertical open of the change mask"),
      SF_NUM("pipeline.mask.change.noise_floor", pipeline.mask.change.noise_floor, 0, 50,
             "gray levels", false, true, "lower bound of the noise sigma"),
      SF_BOOL("pipeline.mask.change.compensate_motion", pipeline.mask.change.compensate_motion,
              true, "compensate a global image translation (vibration)"),
      SF_BOOL("pipeline.mask.change.compensate_gain", pipeline.mask.change.compensate_gain, true,
              "compensate a global gain and offset (flicker)"),
      SF_NUM("pipeline.mask.change.sustain_frames", pipeline.mask.change.sustain_frames, 0, 16,
             "frames", true, true, "sustained change: frames averaged (0/1: off)"),
      SF_NUM("pipeline.mask.change.sustain_rows", pipeline.mask.change.sustain_rows, 1, 101, "px",
             true, true, "sustained change: column height averaged"),
      SF_NUM("pipeline.mask.change.sustain_factor", pipeline.mask.change.sustain_factor, 0.1, 100,
             "", false, true, "sustained change: threshold relative to the frame mean"),
      SF_NUM("pipeline.mask.change.sustain_min_component_px",
             pipeline.mask.change.sustain_min_component_px, 1, 1000000, "px", true, true,
             "sustained change: smallest kept group"),
      SF_NUM("pipeline.mask.change.sustain_min_length_px",
             pipeline.mask.change.sustain_min_length_px, 0, 1000, "px", true, true,
             "sustained change: shortest kept group along the falling direction"),
      SF_BOOL("pipeline.mask.change.reject_rigid", pipeline.mask.change.reject_rigid, true,
              "reject rigidly moving regions"),
      SF_NUM(
          "pipeline.mask.recent_sustained_frames", pipeline.mask.recent_sustained_frames, 0, 16,
          "frames", true, true,
          "sustained-only pixels stay in the positions' mask where this many newest frames pass"),
      SF_BOOL("pipeline.mask.hold.enabled", pipeline.mask.hold.enabled, true,
              "still-stream hold: a stream that stops changing stays detected"),
      SF_NUM("service.status_period_s", status_period_s, 0.05, 60, "s", false, true,
             "period of the status topic"),
  };
  return kAll;
}

#undef SF_NUM
#undef SF_BOOL

const Tunable* find_tunable(const std::string& name, std::string* suggestion) {
  size_t best = 1000;
  for (const Tunable& t : tunables()) {
    if (name == t.name) return &t;
    const size_t d = edit_distance(name, t.name);
    if (d < best) {
      best = d;
      if (suggestion) *suggestion = t.name;
    }
  }
  if (suggestion && best > 6) suggestion->clear();
  return nullptr;
}

std::vector<std::pair<std::string, double>> live_tunable_values(const LiveParams& p) {
  std::vector<std::pair<std::string, double>> out;
  for (const Tunable& t : tunables())
    if (tunable_value_problem(t, t.get(p)).empty()) out.emplace_back(t.name, t.get(p));
  return out;
}

TunableCheck check_tunable_value(const Tunable& t, double v) {
  if (!std::isfinite(v)) return {TunableProblem::kNotFinite, "must be a finite number"};
  if (v < t.min || v > t.max)
    return {TunableProblem::kOutOfRange, std::string(t.name) + " must be in [" +
                                             std::to_string(t.min) + ", " + std::to_string(t.max) +
                                             "] " + t.unit};
  if (t.integer && v != std::floor(v))
    return {TunableProblem::kNotInteger, std::string(t.name) + " must be a whole number"};
  if (!t.live)
    return {TunableProblem::kNotLive,
            std::string(t.name) + " cannot change while running (restart the daemon)"};
  return {};
}

std::string tunable_value_problem(const Tunable& t, double v) {
  return check_tunable_value(t, v).message;
}

std::string validate_live_params(const LiveParams& p, const Rectifier& rect) {
  const auto& s = p.pipeline.summary;
  if (!(s.z_min_m < s.z_max_m)) return "summary.z_min_m: must be less than summary.z_max_m";
  if (p.pipeline.mask.lk_window != 3 && p.pipeline.mask.lk_window != 5)
    return "pipeline.mask.lk_window: must be 3 or 5";
  if (p.pipeline.stereo.min_depth_m >= p.pipeline.stereo.max_depth_m)
    return "pipeline.stereo.min_depth_m: must be < pipeline.stereo.max_depth_m";
  try {
    FlowStereo check(rect, p.pipeline.stereo);  // its own validation, against this rig
  } catch (const InputError& e) {
    return "pipeline." + e.where() + ": " + e.message();
  }
  return "";
}

}  // namespace stereoflow
