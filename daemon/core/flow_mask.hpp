// Per-camera flow detection (paper 000 §II.A): motion cue -> noise removal -> temporal OR ->
// dilate/erode/dilate -> vertical mean -> mask -> vertical mean, giving the flow image I_ff.
// See docs/algorithms/flow_detection.md.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/binary_morphology.hpp"
#include "daemon/core/dense_lk.hpp"
#include "daemon/core/falling_texture.hpp"
#include "daemon/core/flow_image.hpp"
#include "daemon/core/motion_cue.hpp"
#include "daemon/core/seeded_components.hpp"
#include "daemon/core/stream_hold.hpp"

namespace stereoflow {

/// Flow detector of one camera. Feed it that camera's rectified gray frames in capture order;
/// each call produces the flow image of the newest frame. Allocates nothing after the first
/// frame (for a given size and parameters). Not thread-safe: one instance per camera thread.
class FlowMask {
 public:
  /// Which per-frame motion cue feeds the chain.
  enum class Cue {
    /// The paper: LK speed > speed_threshold_px, then an open of open_iterations (3x3).
    kLucasKanade,
    /// Temporal change relative to the measured noise, compensated for global camera motion and
    /// exposure, cleaned by hysteresis, rigid motion rejected (MotionCue); no LK. The default.
    kChange,
    /// kChange OR (LK speed > speed_threshold_px AND change > lk_confirm_sigma): the LK cue
    /// where the change cue confirms it. Measured on the rendered water and coke scenes it adds
    /// nothing to kChange (same pixel recall, a few more false pixels) and costs the LK pass.
    kCombined,
  };

  struct Params {
    /// Per-frame motion cue (paper: kLucasKanade).
    Cue cue = Cue::kChange;
    /// LK window side, 3 or 5 (paper: 3, the legacy (3,3) window).
    int lk_window = 3;
    /// LK speed threshold i_th.spd in px/frame, compared as squared speed (paper: 5, for
    /// 640x480 at 60 FPS).
    float speed_threshold_px = 5.0f;
    /// (A) erode then dilate this many 3x3 iterations on the LK speed mask (paper: 1). Used by
    /// the kLucasKanade cue; kCombined cleans the combined mask with the change cue's vertical
    /// open instead (a 3x3 erode deletes streams under 3 px wide).
    int open_iterations = 1;
    /// kCombined: the LK mask counts where the change is above this many noise sigmas (0: the LK
    /// mask counts everywhere). Near-singular LK windows give large speeds from noise alone.
    float lk_confirm_sigma = 2.0f;
    /// The change cue (kChange, kCombined): noise model, compensation, rigid rejection.
    MotionCue::Params change;
    /// The change cues (kChange, kCombined): hold a stream that stops changing where it was
    /// seen arriving, until it is seen leaving (StreamHold). Off by default and in the paper
    /// preset.
    StreamHold::Params hold;
    /// The change cues: motion counts only within reach of texture seen falling fast along the
    /// falling direction (FallingTexture), so that a moved, tilted or shaken container and a
    /// vibrating static edge are not flow. Off by default (it also removes the rendered scenes'
    /// thin water streams, docs/algorithms/flow_detection.md step 11) and in the paper preset.
    FallingTexture::Params fall;
    /// (B) temporal OR over the last this many per-frame masks (paper: 5). Bridges the
    /// unsynchronised cameras and flicker of a thin stream's detection.
    int temporal_length = 5;
    /// (C) dilate / erode / dilate in iterations of a 3x3 element, i.e. squares of side
    /// 2n + 1 (paper: 6, 8, 10). The default erodes 6, not 8: dilate 6 then erode 8 deletes every
    /// structure of I_flw3 under ~4 px wide, i.e. the thin streams the change cue finds (measured
    /// on the water scene: 15 -> 57 of 439 flow frames detected).
    int dilate1_iterations = 6;
    int erode_iterations = 6;
    int dilate2_iterations = 10;
    /// (C), (E) height of the vertical mean filter, px (paper: 1x20 filled with 1/20).
    int vertical_kernel = 20;
    /// The change cues: the sustained-change pixels (MotionCue::Params::sustain_frames, which
    /// average the last 6 frames) stay in `recent` — where flow stereo takes its points
    /// (positions_from_recent) — only where the sustained test also passes on the newest this
    /// many frames alone; all of them still feed the chain (detection and d*). Without it a
    /// stream that moves sideways leaves points along the trail it changed during the ring. 0:
    /// none stay; >= sustain_frames: all stay (the behaviour before this parameter). See
    /// docs/algorithms/flow_detection.md step 8.
    int recent_sustained_frames = 1;
    /// The change cues: the flow image keeps only its 8-connected regions that hold some of
    /// this frame's own motion (`recent` = 255: not vacated, not a stale sustained pixel). The
    /// temporal OR, the sustained ring and the chain's dilations remember a stream for several
    /// frames after it has fallen away; a region with no current motion left is that memory
    /// alone, and flow stereo would match it (a block without `recent` pixels falls back to the
    /// flow image). A steady stream is one connected body that the cue sees somewhere in every
    /// frame, so its region stays whole. false: the flow image as the chain makes it (the paper
    /// preset). See docs/algorithms/flow_detection.md step 12.
    bool flow_needs_current_motion = true;
  };

  /// Exactly the paper's chain with its published values (docs/algorithms/flow_detection.md §2).
  static Params paper_preset();

  FlowMask(cv::Size image_size, const Params& p);

  /// Feeds this camera's next RECTIFIED gray frame (CV_8UC1, image_size), in capture order.
  /// Fills out.flow (CV_8UC1, I_ff in [0,1] * 255), out.recent (CV_8UC1 0/255: this frame's
  /// motion mask before the temporal OR), out.t_ns, out.sequence. The first frame (and the first
  /// after reset()) yields all-zero images. Throws InputError on a wrong size or type.
  void process(const cv::Mat& rectified_gray, int64_t t_ns, int64_t sequence, FlowImage& out);

  /// Replaces the parameters; the temporal state is reset when a parameter that shapes it
  /// changes (cue, window, temporal length). Throws InputError on invalid values.
  void set_params(const Params& p);
  /// Forgets the history (e.g. after a camera reconnect).
  void reset();
  const Params& params() const { return params_; }

  /// Optional hint for the change cue: the image direction (px, need not be unit) in which
  /// things fall, i.e. world -z projected into this camera's rectified image. The pipeline can
  /// derive it from T_world_camera. Default (0, 1): straight down the image. A zero vector
  /// disables the direction-dependent parts (rigid regions are then measured by their smaller
  /// extent).
  void set_gravity_direction_px(cv::Vec2f down);

  /// The temporal state of this detector (every buffer that carries history: previous frame,
  /// temporal OR, flow region, the change cue's images, noise model, rigid-motion hold and
  /// sustained-change ring, the still-stream hold's background, epoch and held set), as the
  /// bytes of docs/formats.md's SEQ/state/<side>.bin. A detector with the same image size and
  /// parameters that loads them continues exactly as this one would. `out` is replaced (its
  /// capacity reused); one copy of the buffers, for a recording's start, not per frame.
  void save_state(std::vector<uint8_t>& out) const;
  /// The size save_state() writes now (it changes with the parameters, e.g. the hold's).
  size_t state_bytes() const;
  /// Loads what save_state wrote; `what` names the source in errors. Throws InputError on a
  /// wrong magic, version or image size, or truncated bytes.
  void load_state(const std::vector<uint8_t>& bytes, const std::string& what);

  /// Diagnostics of the last frame's change cue (noise model, global motion, rejected blocks).
  const MotionCue::Stats& change_stats() const { return cue_.stats(); }
  /// The change cue itself (diagnostics: its rigid-block hold, block grid).
  const MotionCue& change_cue() const { return cue_; }
  /// The falling-texture test (diagnostics: its block ages and last frame's counts).
  const FallingTexture& falling_texture() const { return fall_; }
  /// Pixels the still-stream hold added or kept in the last frame's motion mask.
  int held_pixels() const { return hold_.held_pixels(); }
  /// Times the still-stream hold started afresh because the camera moved.
  uint64_t hold_restarts() const { return hold_.camera_moves(); }

 private:
  static void validate(const Params& p);
  void build_chain(const cv::Mat& motion, FlowImage& out);
  void keep_supported_flow(FlowImage& out);
  template <typename Archive>
  void state_io(Archive& a);

  cv::Size size_;
  Params params_;
  DenseLucasKanade lk_;
  MotionCue cue_;
  StreamHold hold_;
  FallingTexture fall_;
  BinaryMorphology morph_;
  SeededComponents support_components_;
  cv::Mat prev_, lk_mask_, age_, or_, closed_, flw4_, support_, supported_;
  cv::Vec2f down_{0, 1};  // unit falling direction for the hold's seeds
  bool have_prev_ = false;
};

}  // namespace stereoflow
