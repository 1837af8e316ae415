// Dense optical flow of the left rectified image, backward in time (t -> t-1), the direction
// the depth-flow lookup of d(P_{t-1}) needs (paper §2.2 step 2).
#pragma once

#include <opencv2/core.hpp>
#include <opencv2/video/tracking.hpp>

#include "daemon/core/dense_lk.hpp"

namespace stereoflow {

/// Backward dense flow with a forward-backward consistency check.
///
/// flow(p) (CV_32FC2, px) points from pixel p of the current frame to its match in the previous
/// frame: curr(p) ~ prev(p + flow(p)). valid (CV_8U, 0/255) keeps pixels whose match lands in
/// the image and, when the check is on, whose forward flow at the match returns to p within
/// `forward_backward_max_diff_px` (occlusions and mismatches fail it; the paper's consistency
/// checking applied to time). Not thread-safe: one instance per pipeline.
class DenseOpticalFlow {
 public:
  enum class Method {
    kDIS,          ///< cv::DISOpticalFlow (default; coarse-to-fine, large motions)
    kLucasKanade,  ///< the project's single-level dense LK (small motions only, < ~1 px)
  };

  struct Params {
    Method method = Method::kDIS;
    /// cv::DISOpticalFlow::PRESET_ULTRAFAST (2.4 ms at 640x480), PRESET_FAST or PRESET_MEDIUM.
    int dis_preset = cv::DISOpticalFlow::PRESET_ULTRAFAST;
    /// Overrides of the preset (-1 keeps the preset's value): finest pyramid level (0 = full
    /// resolution; ULTRAFAST's 2 underestimates the small expansion flow of a driving rig by
    /// ~12 % on the walking scene, 1 by ~5 %, at the same cost)
    /// and variational refinement iterations.
    int dis_finest_scale = 1;
    int dis_variational_iterations = -1;
    /// LK window side (3 or 5) when method == kLucasKanade.
    int lk_window = 5;
    /// Compute the forward flow too and reject pixels that do not map back.
    bool forward_backward_check = true;
    /// Largest |flow_bw(p) + flow_fw(p + flow_bw(p))| in px that counts as consistent.
    float forward_backward_max_diff_px = 1.0f;
    /// Finest DIS level of the forward flow that only serves the check (-1 = as backward).
    /// The check needs ~1 px, so the cheaper coarse level 2 (ULTRAFAST's) halves its cost.
    int check_finest_scale = 2;
    /// Compute the backward flow and the check's forward flow as two tasks on OpenCV's pool
    /// (two DIS instances; the result equals the serial one). Inside an outer
    /// cv::parallel_for_ (DepthFlowPipeline) OpenCV runs them serially.
    bool parallel_directions = true;
    /// DIS: the previous call's flow (of the same direction) is DIS's initial, "temporal"
    /// candidate, as DIS does on video; reset() or a new image size start from zero flow.
    /// false: every call starts from zero flow (stateless). Measured on the 30-frame walking
    /// scene (tests/tools/depth_flow_eval_test.cpp): see docs/algorithms/depth_flow.md.
    bool temporal_candidates = true;
  };

  DenseOpticalFlow();
  explicit DenseOpticalFlow(const Params& params);

  /// prev, curr: CV_8UC1 of the same size. flow: CV_32FC2 backward flow, valid: CV_8UC1 0/255;
  /// both reused. Throws InputError on bad input.
  void process(const cv::Mat& prev, const cv::Mat& curr, cv::Mat& flow, cv::Mat& valid);

  /// Forgets the previous flows (the next call starts from zero flow, see temporal_candidates).
  void reset();

  /// Forward-backward margin of the last call, CV_8UC1: 255 * (1 - e /
  /// forward_backward_max_diff_px) where valid with the check's error e, 255 where valid without
  /// the check, 0 where invalid.
  const cv::Mat& check_margin() const { return margin_; }
  /// Forward flow (prev -> curr) of the last call when the check ran; empty otherwise.
  const cv::Mat& forward_flow() const { return forward_; }
  const Params& params() const { return params_; }

 private:
  void compute(const cv::Mat& from, const cv::Mat& to, cv::Mat& flow, bool check);
  // DIS with dis_/dis_check_; `state` holds the previous flow of that direction (the temporal
  // candidate) and receives the new one.
  void compute_dis(const cv::Mat& from, const cv::Mat& to, cv::Mat& state, bool check);

  Params params_;
  cv::Ptr<cv::DISOpticalFlow> dis_, dis_check_;
  DenseLucasKanade lk_;
  cv::Mat vx_, vy_;
  cv::Mat backward_;  // DIS backward flow of the last call (copied out to the caller)
  cv::Mat forward_;
  cv::Mat margin_;
};

}  // namespace stereoflow
