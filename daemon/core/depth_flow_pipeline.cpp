#include "daemon/core/depth_flow_pipeline.hpp"

#include <opencv2/core/utility.hpp>

#include "daemon/core/input_error.hpp"

namespace stereoflow {

DisparityGeometry geometry_of(const Rectifier& rectifier) {
  DisparityGeometry g;
  g.Q = rectifier.Q();
  return g;
}

cv::Matx44d base_from_rectified(const Rectifier& rectifier) {
  return rectifier.calibration().T_world_camera * rectifier.T_camera_rectified();
}

DepthFlowPipeline::DepthFlowPipeline(const DisparityGeometry& geometry, const Params& params)
    : geometry_(geometry),
      params_(params),
      disparity_(params.disparity),
      flow_(params.flow),
      depth_flow_(geometry, params.depth_flow),
      ego_(geometry, params.ego_motion),
      objects_(geometry, params.objects),
      tracker_(geometry, params.tracker),
      avoidance_(params.avoidance) {}

void DepthFlowPipeline::reset() {
  have_prev_ = false;
  flow_.reset();
  tracker_.reset();
}

void DepthFlowPipeline::process(const cv::Mat& left, const cv::Mat& right, int64_t t_ns,
                                const Odometry* odometry, DepthFlowFrame& out) {
  if (left.empty() || left.type() != CV_8UC1 || right.size() != left.size() ||
      right.type() != CV_8UC1)
    throw InputError("DepthFlowPipeline::process", "need two CV_8UC1 images of the same size");
  if (have_prev_ && (t_ns <= prev_t_ns_ || left.size() != left_[cur_].size() ||
                     static_cast<double>(t_ns - prev_t_ns_) * 1e-9 > params_.max_frame_gap_s)) {
    // A time jump or a new image size: start over rather than relate unrelated frames.
    reset();
  }
  const int prev = cur_;
  const int cur = 1 - cur_;
  left.copyTo(left_[cur]);
  const bool with_flow = have_prev_;

  auto run_disparity = [&] { disparity_.process(left_[cur], right, disp_[cur]); };
  auto run_flow = [&] { flow_.process(left_[prev], left_[cur], out.flow_px, out.flow_valid); };
  if (with_flow && params_.parallel_stages) {
    cv::parallel_for_(cv::Range(0, 2), [&](const cv::Range& r) {
      for (int i = r.start; i < r.end; ++i) {
        if (i == 0)
          run_disparity();
        else
          run_flow();
      }
    }, 2);
  } else {
    run_disparity();
    if (with_flow) run_flow();
  }

  out.t_ns = t_ns;
  out.t_prev_ns = with_flow ? prev_t_ns_ : 0;
  out.has_flow = with_flow;
  out.disparity_px = disp_[cur];
  out.detections.clear();
  out.objects.clear();
  out.avoidance = AvoidanceResult{};
  if (with_flow) {
    out.prev_disparity_px = disp_[prev];
    const double dt = static_cast<double>(t_ns - prev_t_ns_) * 1e-9;
    depth_flow_.process(disp_[cur], disp_[prev], out.flow_px, out.flow_valid, dt, out.field);
    ego_.process(out.field, odometry, prev_t_ns_, t_ns, out.relative);
    objects_.process(out.field, out.relative, out.detections);
    tracker_.update(out.detections, out.relative.motion, dt, out.objects);
    avoidance_.process(objects_.cells(), left.cols * left.rows, dt, out.avoidance);
  } else {
    out.prev_disparity_px = cv::Mat();
  }
  cur_ = cur;
  have_prev_ = true;
  prev_t_ns_ = t_ns;
}

}  // namespace stereoflow
