#include "daemon/tools/debug_view.hpp"

#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "daemon/core/input_error.hpp"

namespace stereoflow {
namespace {

void outline_mask(const cv::Mat& mask, cv::Mat& tile) {
  if (mask.empty()) return;
  std::vector<std::vector<cv::Point>> contours;
  cv::findContours(mask.clone(), contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_SIMPLE);
  cv::drawContours(tile, contours, -1, cv::Scalar(0, 220, 255), 1);
}

void flow_tile(const FlowImage* f, cv::Size size, cv::Mat& tile) {
  if (f == nullptr || f->flow.empty()) {
    tile.create(size, CV_8UC3);
    tile.setTo(cv::Scalar(40, 0, 0));
    return;
  }
  cv::cvtColor(f->flow, tile, cv::COLOR_GRAY2BGR);
  if (!f->recent.empty()) {
    tile.setTo(cv::Scalar(0, 0, 255), f->recent > 1);
    tile.setTo(cv::Scalar(255, 128, 0), f->recent == 1);
  }
}

// The change cue's rigidly moving blocks (held, MotionCue::rigid_hold) outlined in magenta.
void outline_rigid(const MotionCue& cue, cv::Mat& tile) {
  if (!cue.params().reject_rigid) return;
  const int bs = cue.params().rigid_block_px;
  const std::vector<int>& hold = cue.rigid_hold();
  for (int by = 0; by < cue.block_rows(); ++by)
    for (int bx = 0; bx < cue.block_cols(); ++bx)
      if (hold[static_cast<size_t>(by * cue.block_cols() + bx)] > 0)
        cv::rectangle(tile, cv::Rect(bx * bs, by * bs, bs, bs), cv::Scalar(255, 0, 255), 1);
}

}  // namespace

void render_debug_view(const PouringPipeline& pipeline, const PouringResult& result,
                       cv::Mat& canvas) {
  const PouringPipeline& p = pipeline;
  const cv::Mat& l = p.camera(Side::kLeft).rectified();
  const cv::Mat& r = p.camera(Side::kRight).rectified();
  const cv::Size s = l.size();
  canvas.create(s.height * 2, s.width * 2, CV_8UC3);
  cv::Mat tl = canvas(cv::Rect(0, 0, s.width, s.height)),
          tr = canvas(cv::Rect(s.width, 0, s.width, s.height));
  cv::Mat bl = canvas(cv::Rect(0, s.height, s.width, s.height));
  cv::Mat br = canvas(cv::Rect(s.width, s.height, s.width, s.height));
  cv::Mat tmp;
  cv::cvtColor(l, tmp, cv::COLOR_GRAY2BGR);
  tmp.copyTo(tl);
  cv::cvtColor(r, tmp, cv::COLOR_GRAY2BGR);
  tmp.copyTo(tr);
  outline_mask(p.stereo().roi_mask(Side::kLeft), tl);
  outline_mask(p.stereo().roi_mask(Side::kRight), tr);
  flow_tile(pipeline.result_flow(Side::kLeft), s, tmp);
  tmp.copyTo(bl);
  flow_tile(pipeline.result_flow(Side::kRight), s, tmp);
  tmp.copyTo(br);
  outline_rigid(p.camera(Side::kLeft).mask().change_cue(), bl);
  outline_rigid(p.camera(Side::kRight).mask().change_cue(), br);
  for (const StereoMatch& m : result.matches) {
    cv::circle(bl, cv::Point2f(m.u, m.v), 1, cv::Scalar(0, 255, 0), cv::FILLED);
    cv::circle(br, cv::Point2f(m.u - m.disparity, m.v), 1, cv::Scalar(0, 255, 0), cv::FILLED);
  }
  const std::string label =
      "frame " + std::to_string(result.left_sequence) + (result.paired ? "" : " (unpaired)") +
      "  flow " + (result.summary.flow ? "on" : "off") + "  matches " +
      std::to_string(result.matches.size()) + "  points " + std::to_string(result.points.size());
  cv::putText(canvas, label, {8, 20}, cv::FONT_HERSHEY_SIMPLEX, 0.55, cv::Scalar(0, 255, 0), 1,
              cv::LINE_AA);
}

void write_debug_view(const std::filesystem::path& file, const PouringPipeline& pipeline,
                      const PouringResult& result, cv::Mat& canvas) {
  render_debug_view(pipeline, result, canvas);
  if (!cv::imwrite(file.string(), canvas))
    throw InputError(file.string(), "cannot write the debug image");
}

}  // namespace stereoflow
