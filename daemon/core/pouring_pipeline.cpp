#include "daemon/core/pouring_pipeline.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "daemon/core/rigid_transform.hpp"
#include "daemon/core/state_archive.hpp"

namespace stereoflow {

PouringParams PouringParams::paper() {
  PouringParams p;
  p.mask = FlowMask::paper_preset();
  p.stereo.sum_block_rows = false;
  p.stereo.subpixel = false;
  p.stereo.correlation = FlowStereo::Correlation::kBinary;
  p.stereo.tie_break = FlowStereo::TieBreak::kFirst;
  p.stereo.positions_from_recent = false;
  p.stereo.points_all_block_rows = false;
  p.stereo.points_at_run_centres = false;
  p.stereo.edge_refine = false;
  p.stereo.roi_whole_runs = false;
  p.stereo.skew_compensation = false;
  return p;
}

CameraFlowStage::CameraFlowStage(std::shared_ptr<const Rectifier> rectifier, Side side,
                                 const FlowMask::Params& p)
    : rect_(std::move(rectifier)), side_(side), mask_(rect_->size(), p) {
  set_camera_pose(rect_->calibration().T_world_camera);
}

namespace {
// World -z in camera `side`'s rectified frame at pose T_world_camera (of the left camera).
cv::Vec3d world_down(const Rectifier& rect, Side side, const cv::Matx44d& T_world_camera) {
  const cv::Matx33d R_wc = rotation_of(T_world_camera);
  const cv::Matx33d R_rect_cam = side == Side::kLeft ? rect.R1() : rect.R2() * rect.calibration().R;
  return R_rect_cam * (R_wc.t() * cv::Vec3d(0, 0, -1));
}
}  // namespace

void CameraFlowStage::set_camera_pose(const cv::Matx44d& T_world_camera) {
  // World -z in this camera's rectified frame; its (x, y) is the image direction of falling
  // near the principal point (perspective bends it elsewhere, which the cue tolerates).
  const cv::Vec3d down = world_down(*rect_, side_, T_world_camera);
  mask_.set_gravity_direction_px(
      cv::Vec2f(static_cast<float>(down[0]), static_cast<float>(down[1])));
  pose_ = T_world_camera;
  down_ = down;
}

bool CameraFlowStage::follow_camera_pose(const cv::Matx44d& T_world_camera, double min_change_deg) {
  const cv::Vec3d down = world_down(*rect_, side_, T_world_camera);
  const double c = std::clamp(down.dot(down_), -1.0, 1.0);  // both unit (rotations of -z)
  if (std::acos(c) * 180.0 / CV_PI <= min_change_deg) return false;
  set_camera_pose(T_world_camera);
  return true;
}

void CameraFlowStage::process(const cv::Mat& raw_gray, int64_t t_ns, int64_t sequence,
                              FlowImage& out) {
  // Rectified straight into the flow image, so that the stereo stage can read the frame its
  // flow image came from (FlowStereo::Params::edge_refine); rectified_ shares that buffer (a
  // header copy, no allocation; out.gray is reused once its ring slot has been used once).
  // The right camera hands its previous frame on (FlowStereo::Params::skew_compensation): the
  // buffers trade places, so one copy per frame keeps it.
  const bool keep = side_ == Side::kRight;
  if (keep) {
    std::swap(out.prev_gray, last_gray_);
    out.prev_t_ns = have_last_ ? last_t_ns_ : 0;
  }
  rect_->rectify(side_, raw_gray, out.gray);
  rectified_ = out.gray;
  mask_.process(out.gray, t_ns, sequence, out);
  if (keep) {
    out.gray.copyTo(last_gray_);
    last_t_ns_ = t_ns;
    have_last_ = true;
  }
}

namespace {
// The right stage's previous frame follows the flow detector's state: the frame (type, rows,
// cols, pixels), its capture time, whether there is one, then this block's size and magic.
constexpr uint32_t kPrevFrameMagic = 0x50524653;  // "SFRP"
size_t prev_frame_bytes(cv::Size size) {
  return 3 * sizeof(int32_t) + static_cast<size_t>(size.area()) + sizeof(int64_t) +
         sizeof(uint8_t) + sizeof(uint64_t) + sizeof(uint32_t);
}
}  // namespace

size_t CameraFlowStage::state_bytes() const {
  return mask_.state_bytes() + (side_ == Side::kRight ? prev_frame_bytes(rect_->size()) : 0);
}

void CameraFlowStage::save_state(std::vector<uint8_t>& out) const {
  mask_.save_state(out);
  if (side_ != Side::kRight) return;
  const size_t at = out.size();
  StateWriter w(out);
  if (have_last_) {
    w.io(last_gray_);
  } else {
    w.io(cv::Mat(rect_->size(), CV_8UC1, cv::Scalar(0)));
  }
  w.io(last_t_ns_);
  w.io(static_cast<uint8_t>(have_last_ ? 1 : 0));
  w.io(static_cast<uint64_t>(out.size() - at + sizeof(uint64_t) + sizeof(uint32_t)));
  w.io(kPrevFrameMagic);
}

void CameraFlowStage::load_state(const std::vector<uint8_t>& bytes, const std::string& what) {
  const size_t n = prev_frame_bytes(rect_->size());
  uint32_t magic = 0;
  uint64_t block = 0;
  if (side_ == Side::kRight && bytes.size() >= n) {
    std::memcpy(&magic, bytes.data() + bytes.size() - sizeof(magic), sizeof(magic));
    std::memcpy(&block, bytes.data() + bytes.size() - sizeof(magic) - sizeof(block), sizeof(block));
  }
  if (magic != kPrevFrameMagic || block != n) {
    mask_.load_state(bytes, what);
    have_last_ = false;
    return;
  }
  mask_.load_state(
      std::vector<uint8_t>(bytes.begin(), bytes.end() - static_cast<std::ptrdiff_t>(n)), what);
  StateReader r(bytes.data() + bytes.size() - n, n, what);
  cv::Mat g = last_gray_;
  r.io(g);
  if (g.size() != rect_->size() || g.type() != CV_8UC1)
    throw InputError(what, "previous frame of the wrong size");
  last_gray_ = g;
  uint8_t have = 0;
  r.io(last_t_ns_);
  r.io(have);
  have_last_ = have != 0;
}

namespace {

bool acts_on_image(RoiApply a) { return a == RoiApply::kBoth || a == RoiApply::kImage; }

}  // namespace

StereoFlowStage::StereoFlowStage(std::shared_ptr<const Rectifier> rectifier, const PouringParams& p)
    : rect_(std::move(rectifier)),
      stereo_(*rect_, p.stereo),
      triangulator_(*rect_),
      roi_renderer_(*rect_),
      container_(*rect_),
      summarizer_(p.summary),
      stream_model_(p.stream),
      stream_speed_(*rect_) {}

void StereoFlowStage::set_roi(const Roi& roi) {
  const cv::Matx44d T_world_container = roi_.T_world_container;  // a pose, not part of the ROI
  roi_ = roi;
  roi_.T_world_container = T_world_container;
  masks_valid_ = false;
  // The image-plane mask is only worth rendering when some volume acts on the image planes.
  image_roi_active_ = false;
  for (const auto& c : roi_.cones) image_roi_active_ |= acts_on_image(c.apply);
  for (const auto& b : roi_.boxes) image_roi_active_ |= acts_on_image(b.apply);
  for (const auto& b : roi_.exclusions) image_roi_active_ |= acts_on_image(b.apply);
}

void StereoFlowStage::set_params(const PouringParams& p) {
  stereo_.set_params(p.stereo);
  summarizer_ = FlowSummarizer(p.summary);
  stream_model_.set_params(p.stream);
}

void StereoFlowStage::process(const FlowImage& left, const FlowImage& right,
                              const cv::Matx44d& T_world_camera, PouringResult& out) {
  out.t_left_ns = left.t_ns;
  out.t_right_ns = right.t_ns;
  out.left_sequence = left.sequence;
  out.right_sequence = right.sequence;
  out.paired = true;
  out.roi_version = roi_.version;
  out.T_world_camera = T_world_camera;
  // One pose for both images: the rig is rigid and the right frame is at most a fraction of a
  // frame away, so the pose at the left capture time stands for the pair.
  if (image_roi_active_ || container_.active()) {
    if (!masks_valid_ || T_world_camera != masks_T_world_camera_ ||
        roi_.T_world_container != masks_T_world_container_) {
      roi_renderer_.render(roi_, T_world_camera, roi_mask_[0], roi_mask_[1]);
      container_.cut_masks(T_world_camera, roi_.T_world_container, roi_mask_[0], roi_mask_[1]);
      masks_valid_ = true;
      masks_T_world_camera_ = T_world_camera;
      masks_T_world_container_ = roi_.T_world_container;
    }
    stereo_.process(left, right, roi_mask_[0], roi_mask_[1], out.matches);
  } else {
    masks_valid_ = false;
    roi_mask_[0].release();
    roi_mask_[1].release();
    stereo_.process(left, right, empty_, empty_, out.matches);
  }
  triangulator_.process(out.matches, T_world_camera, out.points);
  roi_filter_points(roi_, out.points);
  container_.filter_points(roi_.T_world_container, out.points);
  summarizer_.process(out.points, out.matches, *rect_, out.summary);
  // The stream leaves the source container at its spout, when the planner gave the container;
  // otherwise on the axis of the planner's cone from the spout, when it sent one.
  RoiCone spout_cone;
  if (container_.active()) {
    const cv::Vec3d& s = container_.container().spout;
    const cv::Vec4d w = roi_.T_world_container * cv::Vec4d(s[0], s[1], s[2], 1.0);
    stream_model_.set_exit_point({w[0], w[1], w[2]});
  } else if (roi_spout_cone(roi_, spout_cone)) {
    stream_model_.set_exit_line(spout_cone.apex, spout_cone.axis);
  } else {
    stream_model_.clear_exit_point();
  }
  stream_model_.set_viewpoint({T_world_camera(0, 3), T_world_camera(1, 3), T_world_camera(2, 3)},
                              rect_->baseline_m());
  stream_model_.update(out.points, left.t_ns, out.dynamics.fit);
  stream_speed_.process(out.dynamics.fit, left.gray, left.t_ns, T_world_camera, out.summary.width_m,
                        out.dynamics);
}

void StereoFlowStage::process_unpaired(const FlowImage& left, const cv::Matx44d& T_world_camera,
                                       PouringResult& out) {
  out.t_left_ns = left.t_ns;
  out.t_right_ns = 0;
  out.left_sequence = left.sequence;
  out.right_sequence = -1;
  out.paired = false;
  out.roi_version = roi_.version;
  out.T_world_camera = T_world_camera;
  out.matches.clear();
  out.points.clear();
  summarizer_.process(out.points, out.matches, *rect_, out.summary);
  out.dynamics = FlowDynamics{};
}

PouringPipeline::PouringPipeline(std::shared_ptr<const Rectifier> rectifier, const PouringParams& p)
    : rect_(std::move(rectifier)),
      params_(p),
      cameras_{CameraFlowStage(rect_, Side::kLeft, p.mask),
               CameraFlowStage(rect_, Side::kRight, p.mask)},
      stereo_(rect_, p),
      pairer_(p.pairing),
      poses_(rect_->calibration().T_world_camera),
      container_poses_(cv::Matx44d::eye()) {}

void PouringPipeline::set_camera_pose(int64_t t_ns, const cv::Matx44d& T) {
  poses_.add(t_ns, T);
  for (auto& c : cameras_) c.set_camera_pose(T);
}

const FlowImage& PouringPipeline::latest_flow(Side s) const {
  const int i = static_cast<int>(s);
  return ring_[i][(count_[i] + kRing - 1) % kRing];
}

void PouringPipeline::push_frame(Side side, const cv::Mat& raw_gray, int64_t t_ns,
                                 int64_t sequence) {
  const int i = static_cast<int>(side);
  const int slot = static_cast<int>(count_[i] % kRing);
  cameras_[i].process(raw_gray, t_ns, sequence, ring_[i][slot]);
  ++count_[i];
  if (side == Side::kLeft)
    pairer_.push_left({t_ns, slot});
  else
    pairer_.push_right({t_ns, slot});
}

bool PouringPipeline::next_result() {
  StereoPairer::Pair pair;
  if (!pairer_.pop(pair)) return false;
  if (before_stereo_) before_stereo_(pair.left.t_ns);
  const FlowImage& left = ring_[0][pair.left.handle];
  const cv::Matx44d T = poses_.at(pair.left.t_ns);
  stereo_.set_container_pose(container_poses_.at(pair.left.t_ns));
  // A ring slot is overwritten after kRing frames; a pair that would read a reused slot (only
  // when one camera stalls for that long) is reported unpaired rather than matched wrongly.
  const bool right_valid = pair.paired() && ring_[1][pair.right.handle].t_ns == pair.right.t_ns;
  result_flow_[0] = &left;
  result_flow_[1] = right_valid ? &ring_[1][pair.right.handle] : nullptr;
  if (right_valid)
    stereo_.process(left, ring_[1][pair.right.handle], T, result_);
  else
    stereo_.process_unpaired(left, T, result_);
  ++pairs_;
  return true;
}

}  // namespace stereoflow
