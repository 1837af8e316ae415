#include "daemon/tools/runner.hpp"

#include <algorithm>
#include <array>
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

namespace fs = std::filesystem;

void make_directory(const fs::path& dir) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw InputError(dir.string(), "cannot create directory: " + ec.message());
}

// Each stage takes the entries meant for it at its own frames: the flow stages before their
// camera's first frame at or after t_ns, the stereo stage (ROI, pose, its parameters) before
// the first left frame at or after t_ns (docs/formats.md). Stage kAll goes to all three.
// Returns the entries of the left flow, the right flow and the stereo stage.
std::array<std::vector<ControlEntry>, 3> entries_by_stage(const std::vector<ControlEntry>& all) {
  std::array<std::vector<ControlEntry>, 3> for_stage;
  for (const ControlEntry& e : all) {
    const bool to_all = e.stage == ControlEntry::Stage::kAll;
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
    if (camera_kind && (to_all || e.stage == ControlEntry::Stage::kLeft)) for_stage[0].push_back(e);
    if (camera_kind && (to_all || e.stage == ControlEntry::Stage::kRight))
      for_stage[1].push_back(e);
    if (e.kind != ControlEntry::Kind::kRestartFlow &&
        (!camera_kind || to_all || e.stage == ControlEntry::Stage::kStereo))
      for_stage[2].push_back(e);
  }
  return for_stage;
}

// One run: the pipeline, the control entries per stage, each stage's runtime parameters and
// the outputs.
class Replay {
 public:
  Replay(const RunOptions& opt, const Sequence& seq, const PipelineConfig& cfg,
         const std::vector<ControlEntry>& control)
      : opt_(opt),
        seq_(seq),
        cfg_(cfg),
        pipeline_(std::make_shared<const Rectifier>(seq.calib, cfg.pouring.rectify), cfg.pouring),
        by_stage_(entries_by_stage(control)),
        camera_player_{ControlScriptPlayer(by_stage_[0]), ControlScriptPlayer(by_stage_[1])},
        player_(by_stage_[2]),
        writer_(opt.out / "results.csv"),
        dynamics_(opt.out / "dynamics.csv") {
    // A daemon recording: pair as the live run did (its pairing under load depended on arrival
    // times that the frames do not carry).
    if (!opt.pair_by_time && fs::exists(opt.sequence / "pairs.csv"))
      pipeline_.pairer().follow(load_pair_log(opt.sequence / "pairs.csv"));
    if (!cfg.roi.empty()) set_roi(cfg.roi);
    // Each stage's runtime parameters: the configuration's, then its set_params entries.
    for (LiveParams& l : live_) l.pipeline = cfg.pouring;
    stats_.control_entries = control.size();
    stats_.states_loaded = load_states();
    // The stereo stage's entries apply to the pairs of left frames at or after their time, as
    // live: they are applied when such a pair is about to be processed, not when its frame
    // arrives (earlier left frames may still wait for their right partner then).
    pipeline_.set_before_stereo(
        [this](int64_t t_left) { player_.apply_due(t_left, [this](const auto& e) { apply(e); }); });
  }

  // Both cameras' frames in capture-time order; each camera's detector sees its own frames in
  // order, exactly as the daemon's two camera threads do.
  RunStats run() {
    const auto sink = [this](const PouringResult& r) { result(r); };
    const size_t n = seq_.frames.size();
    size_t il = 0, ir = 0;
    auto last_report = std::chrono::steady_clock::now();
    while (il < n || ir < n) {
      const bool left =
          ir >= n || (il < n && seq_.frames[il].t_left_ns <= seq_.frames[ir].t_right_ns);
      const SequenceFrame& f = seq_.frames[left ? il++ : ir++];
      const int k = left ? 0 : 1;
      const int64_t t = left ? f.t_left_ns : f.t_right_ns;
      camera_player_[k].apply_due(t, [&](const ControlEntry& e) { apply_camera(k, e); });
      read_gray(seq_.dir / (left ? f.left : f.right), gray_, seq_.calib.image_size);
      pipeline_.push(left ? Side::kLeft : Side::kRight, gray_, t, f.index, sink);
      if (opt_.progress &&
          std::chrono::steady_clock::now() - last_report > std::chrono::seconds(1)) {
        opt_.progress(il, n);
        last_report = std::chrono::steady_clock::now();
      }
    }
    pipeline_.finish(sink);
    stats_.left_frames = il;
    stats_.right_frames = ir;
    if (opt_.progress) opt_.progress(il, n);
    return stats_;
  }

 private:
  void set_roi(Roi r) {
    r.version = ++roi_version_;
    pipeline_.set_roi(r);
  }

  void set_params(LiveParams& l, const ControlEntry& e) {
    for (const auto& [name, v] : e.params) find_tunable(name)->set(l, v);  // names checked on load
  }

  // A flow stage's entry (k: 0 left, 1 right).
  void apply_camera(int k, const ControlEntry& e) {
    CameraFlowStage& cam = pipeline_.camera(k == 0 ? Side::kLeft : Side::kRight);
    if (e.kind == ControlEntry::Kind::kRestartFlow) {
      cam.reset();
    } else if (e.kind == ControlEntry::Kind::kSetCameraPose) {
      cam.set_camera_pose(e.T_world_camera);
    } else {
      set_params(live_[k], e);
      cam.set_params(live_[k].pipeline.mask);
    }
  }

  // The stereo stage's entry.
  void apply(const ControlEntry& e) {
    switch (e.kind) {
      case ControlEntry::Kind::kSetRoi:
        set_roi(e.roi);
        break;
      case ControlEntry::Kind::kClearRoi:
        set_roi(cfg_.roi);  // back to the configured static ROI, as the daemon does
        break;
      case ControlEntry::Kind::kSetCameraPose:
        if (e.stage == ControlEntry::Stage::kAll)
          pipeline_.set_camera_pose(e.t_ns, e.T_world_camera);
        else
          pipeline_.add_pose_sample(e.t_ns, e.T_world_camera);  // stage stereo
        break;
      case ControlEntry::Kind::kSetParams:
        set_params(live_[2], e);
        pipeline_.stereo().set_params(live_[2].pipeline);
        break;
      case ControlEntry::Kind::kSetSourceContainer:
        pipeline_.stereo().set_source_container(e.container);
        break;
      case ControlEntry::Kind::kClearSourceContainer:
        pipeline_.stereo().clear_source_container();
        break;
      case ControlEntry::Kind::kSetContainerPose:
        pipeline_.add_container_pose(e.t_ns, e.T_world_container);
        break;
      case ControlEntry::Kind::kRestartFlow:
        break;  // not a stereo-stage entry
    }
  }

  // A daemon recording: each flow stage continues from the live one's state at the recording's
  // first frame (its history reaches back before it), so the replay equals the live run. The
  // parameters that stage used for that frame are set first: a change of some of them restarts
  // a flow stage, which must not wipe the loaded state. Returns the states loaded.
  int load_states() {
    int loaded = 0;
    for (int k = 0; k < 2 && !opt_.no_state; ++k) {
      const fs::path p = flow_state_path(opt_.sequence, k);
      if (!fs::exists(p)) continue;
      if (!seq_.frames.empty()) {
        const int64_t first =
            k == 0 ? seq_.frames.front().t_left_ns : seq_.frames.front().t_right_ns;
        camera_player_[k].apply_due(first, [&](const ControlEntry& e) { apply_camera(k, e); });
      }
      pipeline_.camera(k == 0 ? Side::kLeft : Side::kRight).load_state(read_bytes(p), p.string());
      ++loaded;
    }
    return loaded;
  }

  // One result: its rows, its points and its debugging mosaic.
  void result(const PouringResult& r) {
    ResultRow row;
    row.index = r.left_sequence;
    row.t_ns = r.t_left_ns;
    row.flow = r.summary.flow;
    row.n_points = r.summary.n_points;
    row.avg = r.summary.avg;
    writer_.add(row);
    dynamics_.add(dynamics_row(r));
    ++stats_.results;
    stats_.paired += r.paired;
    stats_.with_flow += r.summary.flow;
    char name[32];
    if (opt_.write_points) {
      std::snprintf(name, sizeof(name), "%06lld.csv", static_cast<long long>(r.left_sequence));
      write_points_csv(opt_.out / "points" / name, r.points);
    }
    if (!opt_.debug_images.empty() && r.left_sequence % std::max(1, opt_.debug_every) == 0) {
      std::snprintf(name, sizeof(name), "%06lld.png", static_cast<long long>(r.left_sequence));
      write_debug_view(opt_.debug_images / name, pipeline_, r, debug_canvas_);
    }
  }

  const RunOptions& opt_;
  const Sequence& seq_;
  const PipelineConfig& cfg_;
  PouringPipeline pipeline_;
  std::array<std::vector<ControlEntry>, 3> by_stage_;  // left flow, right flow, stereo
  ControlScriptPlayer camera_player_[2];
  ControlScriptPlayer player_;
  LiveParams live_[3];
  uint64_t roi_version_ = 0;
  ResultsWriter writer_;
  DynamicsWriter dynamics_;
  RunStats stats_;
  cv::Mat gray_, debug_canvas_;
};

}  // namespace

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

  make_directory(opt.out);
  if (opt.write_points) make_directory(opt.out / "points");
  if (!opt.debug_images.empty()) make_directory(opt.debug_images);

  RunStats stats = Replay(opt, seq, cfg, control).run();
  stats.seq_config = use_config && opt.config.empty();
  stats.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return stats;
}

}  // namespace stereoflow
