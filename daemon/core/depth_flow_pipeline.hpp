// The depth-flow pipeline of one rectified stereo stream: disparity, backward flow, 3D Depth
// Flow, ego-motion, moving objects, tracking and avoidance (depth-flow paper, all sections).
#pragma once

#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/avoidance.hpp"
#include "daemon/core/dense_optical_flow.hpp"
#include "daemon/core/depth_flow.hpp"
#include "daemon/core/disparity.hpp"
#include "daemon/core/ego_motion.hpp"
#include "daemon/core/moving_objects.hpp"
#include "daemon/core/object_tracker.hpp"
#include "daemon/core/rectification.hpp"

namespace stereoflow {

/// Time one process() call spent in each stage: wall time (steady clock) and the CPU time of
/// the thread that ran it, ms. With `parallel_stages` disparity and flow run at the same time
/// on two pool threads, each one thread's work (CPU = its whole work), so their wall times
/// overlap; the later stages run one after the other and split rows over the pool, so their
/// CPU figure is the calling thread's share only. Disparity includes the copy of the left
/// image. Without flow (first frame, after a reset) only disparity and total are non-zero.
struct DepthFlowTimings {
  enum Stage { kDisparity, kFlow, kDepthFlow, kEgoMotion, kObjects, kAvoidance, kStages };
  /// "disparity", "flow", "depth_flow", "ego_motion", "objects" (moving objects and the
  /// tracker), "avoidance".
  static const char* name(int stage);
  double wall_ms[kStages] = {};
  double cpu_ms[kStages] = {};
  double total_ms = 0.0;  ///< wall time of the whole process() call
};

/// Everything the pipeline produced for one frame. Mats point into the pipeline's own
/// buffers and stay valid until the next process() call.
struct DepthFlowFrame {
  int64_t t_ns = 0;
  int64_t t_prev_ns = 0;
  bool has_flow = false;      ///< false on the first frame (and after reset)
  cv::Mat disparity_px;       ///< CV_32F at t, invalid marked
  cv::Mat prev_disparity_px;  ///< CV_32F at t-1 (empty on the first frame)
  cv::Mat flow_px;            ///< CV_32FC2 backward flow t -> t-1
  cv::Mat flow_valid;         ///< CV_8UC1
  DepthFlowField field;
  RelativeFlow relative;
  std::vector<MovingObject> detections;
  std::vector<TrackedObject> objects;  ///< reported tracks: confirmed and tentative (flagged)
  AvoidanceResult avoidance;
  DepthFlowTimings timings;
};

/// The disparity stage's parameters with the search range left to the working depth range
/// (num_disparities 0, min_disparity -1): DepthFlowPipeline's default.
Disparity::Params disparity_from_working_range();

/// Runs the stages in order on rectified CV_8UC1 pairs. Disparity of t-1 is kept from the
/// previous call (it was left-right checked then), so every frame runs each matcher once.
/// With `parallel_stages` (default) disparity and flow run side by side on OpenCV's thread
/// pool, the rest after both; the result is the same as the serial order's. The stages'
/// buffers are reused after the second frame (more only when the number of objects grows
/// beyond what was seen); OpenCV's matchers and DIS still allocate their per-call work
/// buffers (~6.7 MB per frame, see docs/algorithms/depth_flow.md).
class DepthFlowPipeline {
 public:
  struct Params {
    /// num_disparities 0 and min_disparity -1 (the defaults here): the matcher searches the
    /// disparities of the working range [min_depth_m, depth_flow.max_depth_m] through the
    /// calibration (disparity_range.hpp); other values are used as they are.
    Disparity::Params disparity = disparity_from_working_range();
    DenseOpticalFlow::Params flow;
    DepthFlow::Params depth_flow;
    EgoMotion::Params ego_motion;
    MovingObjects::Params objects;
    ObjectTracker::Params tracker;
    Avoidance::Params avoidance;
    /// Run disparity and optical flow as two tasks on OpenCV's pool (cv::parallel_for_; core
    /// starts no threads of its own). OpenCV runs parallel_for_ calls nested in those tasks
    /// serially, so each task is one thread's work: on two cores this beats letting each
    /// stage split its rows (docs/benchmarks.md). The output equals the serial one
    /// (tests/core/depth_flow_pipeline_test.cpp). The DIS crash that once turned this off was
    /// DIS reading an uninitialised output buffer, not the pool (dense_optical_flow.cpp).
    bool parallel_stages = true;
    /// Frames further apart than this break the chain (no flow for that frame), s.
    double max_frame_gap_s = 0.5;
    /// Nearest depth the pipeline must see (m): with depth_flow.max_depth_m the working range.
    double min_depth_m = 1.0;
  };

  /// `params` with the disparity range resolved for `geometry` (see Params::disparity).
  static Params resolved(const DisparityGeometry& geometry, Params params);

  DepthFlowPipeline(const DisparityGeometry& geometry, const Params& params);

  /// One stereo pair captured at t_ns. `odometry` may be null (ego-motion is then estimated
  /// unless the source is kOdometry). Throws InputError on bad input.
  void process(const cv::Mat& left_rect, const cv::Mat& right_rect, int64_t t_ns,
               const Odometry* odometry, DepthFlowFrame& out);
  /// Forgets the previous frame and all tracks.
  void reset();

  /// The parameters in use (the disparity range resolved).
  const Params& params() const { return params_; }
  const DisparityGeometry& geometry() const { return geometry_; }
  const MovingObjects& moving_objects() const { return objects_; }

 private:
  DisparityGeometry geometry_;
  Params params_;
  Disparity disparity_;
  DenseOpticalFlow flow_;
  DepthFlow depth_flow_;
  EgoMotion ego_;
  MovingObjects objects_;
  ObjectTracker tracker_;
  Avoidance avoidance_;
  cv::Mat left_[2], disp_[2];
  int cur_ = 0;
  bool have_prev_ = false;
  int64_t prev_t_ns_ = 0;
};

/// Triangulation geometry of a rectifier (its Q).
DisparityGeometry geometry_of(const Rectifier& rectifier);
/// X_base = T * X_rect for a camera mounted at calib.T_world_camera on the base (the base
/// frame coincides with "world" at odometry pose identity).
cv::Matx44d base_from_rectified(const Rectifier& rectifier);

}  // namespace stereoflow
