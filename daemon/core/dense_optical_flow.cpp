#include "daemon/core/dense_optical_flow.hpp"

#include <algorithm>
#include <cmath>

#include <opencv2/core/utility.hpp>

#include "daemon/core/input_error.hpp"

namespace stereoflow {

DenseOpticalFlow::DenseOpticalFlow() : DenseOpticalFlow(Params{}) {}

DenseOpticalFlow::DenseOpticalFlow(const Params& params)
    : params_(params), lk_(DenseLucasKanade::Params{params.lk_window}) {
  if (params_.method == Method::kDIS) {
    if (params_.dis_preset != cv::DISOpticalFlow::PRESET_ULTRAFAST &&
        params_.dis_preset != cv::DISOpticalFlow::PRESET_FAST &&
        params_.dis_preset != cv::DISOpticalFlow::PRESET_MEDIUM)
      throw InputError("optical_flow.dis_preset", "must be ultrafast, fast or medium");
    dis_ = cv::DISOpticalFlow::create(params_.dis_preset);
    if (params_.dis_finest_scale >= 0) dis_->setFinestScale(params_.dis_finest_scale);
    if (params_.dis_variational_iterations >= 0)
      dis_->setVariationalRefinementIterations(params_.dis_variational_iterations);
    dis_check_ = cv::DISOpticalFlow::create(params_.dis_preset);
    if (params_.check_finest_scale >= 0)
      dis_check_->setFinestScale(params_.check_finest_scale);
    else if (params_.dis_finest_scale >= 0)
      dis_check_->setFinestScale(params_.dis_finest_scale);
    if (params_.dis_variational_iterations >= 0)
      dis_check_->setVariationalRefinementIterations(params_.dis_variational_iterations);
  } else if (params_.lk_window != 3 && params_.lk_window != 5) {
    throw InputError("optical_flow.lk_window", "must be 3 or 5");
  }
  if (params_.forward_backward_max_diff_px < 0.f)
    throw InputError("optical_flow.forward_backward_max_diff_px", "must be >= 0");
}

void DenseOpticalFlow::reset() {
  backward_.release();
  forward_.release();
}

void DenseOpticalFlow::compute_dis(const cv::Mat& from, const cv::Mat& to, cv::Mat& state,
                                   bool check) {
  // DISOpticalFlow::calc treats an output that already has the image size and CV_32FC2 as an
  // initial flow ("temporal candidates", whatever setUseInitialFlow says) and reads it before
  // writing it. A freshly created buffer is uninitialised memory: a NaN there becomes an
  // out-of-bounds patch index and DIS segfaults (the crash once blamed on the thread pool).
  // So the buffer always holds a defined candidate: the previous call's flow of the same
  // direction (kept here, not in the caller's buffer, so the caller's buffer history does not
  // matter) or zero flow.
  if (!params_.temporal_candidates || state.size() != from.size() || state.type() != CV_32FC2) {
    state.create(from.size(), CV_32FC2);
    state.setTo(cv::Scalar::all(0));
  }
  (check ? dis_check_ : dis_)->calc(from, to, state);
}

void DenseOpticalFlow::compute(const cv::Mat& from, const cv::Mat& to, cv::Mat& flow, bool check) {
  if (params_.method == Method::kDIS) {
    if (check) {
      compute_dis(from, to, forward_, true);
    } else {
      compute_dis(from, to, backward_, false);
      backward_.copyTo(flow);
    }
    return;
  }
  lk_.compute(from, to, vx_, vy_);
  flow.create(from.size(), CV_32FC2);
  for (int v = 0; v < from.rows; ++v) {
    const float* x = vx_.ptr<float>(v);
    const float* y = vy_.ptr<float>(v);
    cv::Vec2f* f = flow.ptr<cv::Vec2f>(v);
    for (int u = 0; u < from.cols; ++u) f[u] = {x[u], y[u]};
  }
}

void DenseOpticalFlow::process(const cv::Mat& prev, const cv::Mat& curr, cv::Mat& flow,
                               cv::Mat& valid) {
  if (prev.empty() || curr.empty()) throw InputError("DenseOpticalFlow::process", "empty image");
  if (prev.type() != CV_8UC1 || curr.type() != CV_8UC1)
    throw InputError("DenseOpticalFlow::process", "images must be CV_8UC1");
  if (prev.size() != curr.size())
    throw InputError("DenseOpticalFlow::process", "image sizes differ");

  const bool fb = params_.forward_backward_check;
  if (fb && params_.parallel_directions && params_.method == Method::kDIS) {
    cv::parallel_for_(
        cv::Range(0, 2),
        [&](const cv::Range& r) {
          for (int i = r.start; i < r.end; ++i) {
            if (i == 0)
              compute(curr, prev, flow, false);  // backward: curr(p) ~ prev(p + flow(p))
            else
              compute(prev, curr, forward_, true);
          }
        },
        2);
  } else {
    compute(curr, prev, flow, false);  // backward: curr(p) ~ prev(p + flow(p))
    if (fb) compute(prev, curr, forward_, true);
  }
  if (!fb) forward_.release();  // (the next check call then starts from zero flow)

  valid.create(curr.size(), CV_8UC1);
  margin_.create(curr.size(), CV_8UC1);
  const int w = curr.cols, h = curr.rows;
  const float max_diff = params_.forward_backward_max_diff_px;
  const float max2 = max_diff * max_diff;
  const float margin_scale = max_diff > 0.f ? 255.f / max_diff : 0.f;
  cv::parallel_for_(cv::Range(0, h), [&](const cv::Range& rows) {
    for (int v = rows.start; v < rows.end; ++v) {
      const cv::Vec2f* b = flow.ptr<cv::Vec2f>(v);
      uint8_t* ok = valid.ptr<uint8_t>(v);
      uint8_t* margin = margin_.ptr<uint8_t>(v);
      for (int u = 0; u < w; ++u) {
        const float fx = b[u][0], fy = b[u][1];
        const float px = static_cast<float>(u) + fx, py = static_cast<float>(v) + fy;
        bool good = std::isfinite(fx) && std::isfinite(fy) && px >= 0.f && py >= 0.f &&
                    px <= static_cast<float>(w - 1) && py <= static_cast<float>(h - 1);
        if (good && fb) {
          // lround of a non-negative float without the libm call (exact in double).
          const int xi = static_cast<int>(static_cast<double>(px) + 0.5);
          const int yi = static_cast<int>(static_cast<double>(py) + 0.5);
          const cv::Vec2f& f = forward_.ptr<cv::Vec2f>(yi)[xi];
          const float ex = fx + f[0], ey = fy + f[1];
          const float e2 = ex * ex + ey * ey;
          good = e2 <= max2;
          margin[u] =
              good
                  ? static_cast<uint8_t>(std::max(1.f, 255.f - std::sqrt(e2) * margin_scale + 0.5f))
                  : 0;
        } else {
          margin[u] = good ? 255 : 0;
        }
        ok[u] = good ? 255 : 0;
      }
    }
  });
}

}  // namespace stereoflow
