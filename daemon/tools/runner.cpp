#include "daemon/tools/runner.hpp"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <memory>

#include "daemon/core/input_error.hpp"
#include "daemon/core/pouring_pipeline.hpp"
#include "daemon/io/control_script.hpp"
#include "daemon/io/dynamics_csv.hpp"
#include "daemon/io/pair_log.hpp"
#include "daemon/io/sequence.hpp"
#include "daemon/io/tunables.hpp"
#include "daemon/tools/debug_view.hpp"
#include "daemon/tools/results_io.hpp"

namespace stereoflow {

namespace {
DynamicsRow dynamics_row(const PouringResult& r) {
  const FlowDynamics& d = r.dynamics;
  DynamicsRow row;
  row.index = r.left_sequence;
  row.t_ns = r.t_left_ns;
  row.fit = to_string(d.fit.status);
  row.inlier_share = d.fit.inlier_share;
  row.residual_rms_m = d.fit.residual_rms_m;
  row.landing = d.fit.landing_valid;
  row.landing_point = d.fit.landing_point;
  row.crossing_point = d.fit.crossing_point;
  row.landing_sigma_m = d.fit.landing_sigma_m;
  row.exit_velocity = d.fit.exit_velocity;
  row.exit_speed_mps = d.fit.exit_speed_mps;
  row.speed_source = to_string(d.speed_source);
  row.flow_speed_mps = d.flow_speed_mps;
  row.texture_speed_ratio = d.texture_speed_ratio;
  row.rate_m3ps = d.rate_valid ? d.rate_m3ps : 0.0;
  return row;
}
}  // namespace
namespace fs = std::filesystem;

RunStats run_sequence(const RunOptions& opt) {
  const auto t0 = std::chrono::steady_clock::now();
  const Sequence seq = open_sequence(opt.sequence);
  // A daemon recording carries the daemon's configuration (SEQ/config.yaml): the parameters
  // that are not runtime tunables come only from there.
  const fs::path config_path = !opt.config.empty() ? opt.config : opt.sequence / "config.yaml";
  const bool use_config = !opt.config.empty() || (!opt.no_seq_config && fs::exists(config_path));
  const PipelineConfig cfg = use_config ? load_pipeline_config(config_path) : PipelineConfig{};
  std::vector<ControlEntry> control;
  const fs::path control_path = !opt.control.empty() ? opt.control : opt.sequence / "control.yaml";
  if (!opt.no_control && (!opt.control.empty() || fs::exists(control_path)))
    control = load_control_script(control_path);

  std::error_code ec;
  fs::create_directories(opt.out, ec);
  if (ec) throw InputError(opt.out.string(), "cannot create directory: " + ec.message());
  if (opt.write_points) {
    fs::create_directories(opt.out / "points", ec);
    if (ec)
      throw InputError((opt.out / "points").string(), "cannot create directory: " + ec.message());
  }
  if (!opt.debug_images.empty()) {
    fs::create_directories(opt.debug_images, ec);
    if (ec) throw InputError(opt.debug_images.string(), "cannot create directory: " + ec.message());
  }
  cv::Mat debug_canvas;

  auto rect = std::make_shared<const Rectifier>(seq.calib, cfg.pouring.rectify);
  PouringPipeline pipeline(rect, cfg.pouring);
  // A daemon recording: pair as the live run did (its pairing under load depended on arrival
  // times that the frames do not carry).
  if (!opt.pair_by_time && fs::exists(opt.sequence / "pairs.csv"))
    pipeline.pairer().follow(load_pair_log(opt.sequence / "pairs.csv"));
  // A daemon recording: each flow stage continues from the live one's state at the recording's
  // first frame (its history reaches back before it), so the replay equals the live run.
  uint64_t roi_version = 0;
  if (!cfg.roi.empty()) {
    Roi r = cfg.roi;
    r.version = ++roi_version;
    pipeline.set_roi(r);
  }
  // Each stage takes the entries meant for it at its own frames: the flow stages before their
  // camera's first frame at or after t_ns, the stereo stage (ROI, pose, its parameters) before
  // the first left frame at or after t_ns (docs/formats.md). Stage kAll goes to all three.
  std::vector<ControlEntry> for_stage[3];  // left flow, right flow, stereo
  for (const ControlEntry& e : control) {
    const bool all = e.stage == ControlEntry::Stage::kAll;
    if (e.kind == ControlEntry::Kind::kSetCameraPose) {
      // A pose-track sample is the stereo stage's (one for all stages stays one entry:
      // PouringPipeline::set_camera_pose feeds the flow stages too); any other pose is a flow
      // stage's own (its falling direction).
      if (e.is_pose_track_sample())
        for_stage[2].push_back(e);
      else if (e.stage == ControlEntry::Stage::kLeft)
        for_stage[0].push_back(e);
      else if (e.stage == ControlEntry::Stage::kRight)
        for_stage[1].push_back(e);
      continue;
    }
    const bool camera_kind =
        e.kind == ControlEntry::Kind::kSetParams || e.kind == ControlEntry::Kind::kRestartFlow;
    if (camera_kind && (all || e.stage == ControlEntry::Stage::kLeft)) for_stage[0].push_back(e);
    if (camera_kind && (all || e.stage == ControlEntry::Stage::kRight)) for_stage[1].push_back(e);
    if (e.kind != ControlEntry::Kind::kRestartFlow &&
        (!camera_kind || all || e.stage == ControlEntry::Stage::kStereo))
      for_stage[2].push_back(e);
  }
  ControlScriptPlayer camera_player[2] = {ControlScriptPlayer(for_stage[0]),
                                          ControlScriptPlayer(for_stage[1])};
  ControlScriptPlayer player(for_stage[2]);
  // Each stage's runtime parameters: the configuration's, then its set_params entries.
  LiveParams live[3];
  for (LiveParams& l : live) l.pipeline = cfg.pouring;
  const auto set_params = [&](LiveParams& l, const ControlEntry& e) {
    for (const auto& [name, v] : e.params) find_tunable(name)->set(l, v);  // names checked on load
  };
  const auto apply_camera = [&](int k, const ControlEntry& e) {
    CameraFlowStage& cam = pipeline.camera(k == 0 ? Side::kLeft : Side::kRight);
    if (e.kind == ControlEntry::Kind::kRestartFlow) {
      cam.reset();
    } else if (e.kind == ControlEntry::Kind::kSetCameraPose) {
      cam.set_camera_pose(e.T_world_camera);
    } else {
      set_params(live[k], e);
      cam.set_params(live[k].pipeline.mask);
    }
  };
  const auto apply = [&](const ControlEntry& e) {
    switch (e.kind) {
      case ControlEntry::Kind::kSetRoi: {
        Roi r = e.roi;
        r.version = ++roi_version;
        pipeline.set_roi(r);
        break;
      }
      case ControlEntry::Kind::kClearRoi: {
        // Clearing returns to the configured static ROI, as the daemon does.
        Roi r = cfg.roi;
        r.version = ++roi_version;
        pipeline.set_roi(r);
        break;
      }
      case ControlEntry::Kind::kSetCameraPose:
        if (e.stage == ControlEntry::Stage::kAll)
          pipeline.set_camera_pose(e.t_ns, e.T_world_camera);
        else
          pipeline.add_pose_sample(e.t_ns, e.T_world_camera);  // stage stereo
        break;
      case ControlEntry::Kind::kSetParams:
        set_params(live[2], e);
        pipeline.stereo().set_params(live[2].pipeline);
        break;
      case ControlEntry::Kind::kSetSourceContainer:
        pipeline.stereo().set_source_container(e.container);
        break;
      case ControlEntry::Kind::kClearSourceContainer:
        pipeline.stereo().clear_source_container();
        break;
      case ControlEntry::Kind::kSetContainerPose:
        pipeline.add_container_pose(e.t_ns, e.T_world_container);
        break;
      case ControlEntry::Kind::kRestartFlow:
        break;  // not a stereo-stage entry
    }
  };

  // A daemon recording: each flow stage continues from the live one's state at the recording's
  // first frame (its history reaches back before it), so the replay equals the live run. The
  // parameters that stage used for that frame are set first: a change of some of them restarts
  // a flow stage, which must not wipe the loaded state.
  int states_loaded = 0;
  for (int k = 0; k < 2 && !opt.no_state; ++k) {
    const fs::path p = flow_state_path(opt.sequence, k);
    if (!fs::exists(p)) continue;
    if (!seq.frames.empty()) {
      const int64_t first = k == 0 ? seq.frames.front().t_left_ns : seq.frames.front().t_right_ns;
      camera_player[k].apply_due(first, [&](const ControlEntry& e) { apply_camera(k, e); });
    }
    pipeline.camera(k == 0 ? Side::kLeft : Side::kRight).load_state(read_bytes(p), p.string());
    ++states_loaded;
  }

  // The stereo stage's entries apply to the pairs of left frames at or after their time, as
  // live: they are applied when such a pair is about to be processed, not when its frame
  // arrives (earlier left frames may still wait for their right partner then).
  pipeline.set_before_stereo([&](int64_t t_left) { player.apply_due(t_left, apply); });

  ResultsWriter writer(opt.out / "results.csv");
  DynamicsWriter dynamics(opt.out / "dynamics.csv");
  RunStats stats;
  stats.control_entries = control.size();
  stats.states_loaded = states_loaded;
  stats.seq_config = use_config && opt.config.empty();
  const auto sink = [&](const PouringResult& r) {
    ResultRow row;
    row.index = r.left_sequence;
    row.t_ns = r.t_left_ns;
    row.flow = r.summary.flow;
    row.n_points = r.summary.n_points;
    row.avg = r.summary.avg;
    writer.add(row);
    dynamics.add(dynamics_row(r));
    ++stats.results;
    stats.paired += r.paired;
    stats.with_flow += r.summary.flow;
    if (opt.write_points) {
      char name[32];
      std::snprintf(name, sizeof(name), "%06lld.csv", static_cast<long long>(r.left_sequence));
      write_points_csv(opt.out / "points" / name, r.points);
    }
    if (!opt.debug_images.empty() && r.left_sequence % std::max(1, opt.debug_every) == 0) {
      char name[32];
      std::snprintf(name, sizeof(name), "%06lld.png", static_cast<long long>(r.left_sequence));
      write_debug_view(opt.debug_images / name, pipeline, r, debug_canvas);
    }
  };

  // Both cameras' frames in capture-time order; each camera's detector sees its own frames in
  // order, exactly as the daemon's two camera threads do.
  const size_t n = seq.frames.size();
  size_t il = 0, ir = 0;
  cv::Mat gray;
  auto last_report = std::chrono::steady_clock::now();
  while (il < n || ir < n) {
    const bool left = ir >= n || (il < n && seq.frames[il].t_left_ns <= seq.frames[ir].t_right_ns);
    const SequenceFrame& f = seq.frames[left ? il : ir];
    if (left) {
      camera_player[0].apply_due(f.t_left_ns, [&](const ControlEntry& e) { apply_camera(0, e); });
      read_gray(seq.dir / f.left, gray, seq.calib.image_size);
      pipeline.push(Side::kLeft, gray, f.t_left_ns, f.index, sink);
      ++il;
    } else {
      camera_player[1].apply_due(f.t_right_ns, [&](const ControlEntry& e) { apply_camera(1, e); });
      read_gray(seq.dir / f.right, gray, seq.calib.image_size);
      pipeline.push(Side::kRight, gray, f.t_right_ns, f.index, sink);
      ++ir;
    }
    if (opt.progress && std::chrono::steady_clock::now() - last_report > std::chrono::seconds(1)) {
      opt.progress(il, n);
      last_report = std::chrono::steady_clock::now();
    }
  }
  pipeline.finish(sink);
  stats.left_frames = il;
  stats.right_frames = ir;
  stats.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (opt.progress) opt.progress(il, n);
  return stats;
}

}  // namespace stereoflow
