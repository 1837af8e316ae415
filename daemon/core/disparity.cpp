#include "daemon/core/disparity.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>

#include <opencv2/core.hpp>
#include <opencv2/core/utility.hpp>

#include "daemon/core/input_error.hpp"

namespace stereoflow {

Disparity::Disparity() : Disparity(Params{}) {}

Disparity::Disparity(const Params& params) : params_(params) {
  if (params_.num_disparities <= 0 || params_.num_disparities % 16 != 0)
    throw InputError("disparity.num_disparities", "must be a positive multiple of 16");
  const int bs = block_size();
  if (bs < 1 || bs % 2 == 0) throw InputError("disparity.block_size", "must be odd and positive");
  if (params_.matcher == Matcher::kBM && bs < 5)
    throw InputError("disparity.block_size", "StereoBM needs a block of at least 5 px");
  if (params_.left_right_max_diff_px < 0.f)
    throw InputError("disparity.left_right_max_diff_px", "must be >= 0");
  for (Pass& pass : pass_) pass.matcher = create_matcher();
}

int Disparity::block_size() const {
  if (params_.block_size > 0) return params_.block_size;
  return params_.matcher == Matcher::kBM ? 15 : 5;
}

cv::Ptr<cv::StereoMatcher> Disparity::create_matcher() const {
  const int bs = block_size();
  if (params_.matcher == Matcher::kBM) {
    auto bm = cv::StereoBM::create(params_.num_disparities, bs);
    bm->setMinDisparity(params_.min_disparity);
    bm->setUniquenessRatio(params_.uniqueness_ratio);
    bm->setTextureThreshold(params_.texture_threshold);
    bm->setSpeckleWindowSize(params_.speckle_window_size);
    bm->setSpeckleRange(params_.speckle_range_px * 16);
    bm->setPreFilterCap(params_.pre_filter_cap);
    bm->setDisp12MaxDiff(params_.matcher_disp12_max_diff);
    return bm;
  }
  const int cn = 1;
  const int p1 = params_.P1 > 0 ? params_.P1 : 8 * cn * bs * bs;
  const int p2 = params_.P2 > 0 ? params_.P2 : 32 * cn * bs * bs;
  // StereoSGBM scales speckleRange by 16 itself (StereoBM does not, hence the * 16 above).
  return cv::StereoSGBM::create(params_.min_disparity, params_.num_disparities, bs, p1, p2,
                                params_.matcher_disp12_max_diff, params_.pre_filter_cap,
                                params_.uniqueness_ratio, params_.speckle_window_size,
                                params_.speckle_range_px, params_.sgbm_mode);
}

void Disparity::to_float(const cv::Mat& raw16, cv::Mat& out) const {
  out.create(raw16.size(), CV_32F);
  const int invalid_raw = (params_.min_disparity - 1) * 16;
  for (int v = 0; v < raw16.rows; ++v) {
    const int16_t* src = raw16.ptr<int16_t>(v);
    float* dst = out.ptr<float>(v);
    for (int u = 0; u < raw16.cols; ++u) {
      const int r = src[u];
      dst[u] =
          (r <= invalid_raw || r <= 0) ? kInvalidDisparity : static_cast<float>(r) * (1.f / 16.f);
    }
  }
}

void Disparity::match(Pass& pass, const cv::Mat& left, const cv::Mat& right) {
  if (!params_.pad_borders) {
    pass.matcher->compute(left, right, pass.raw);
    return;
  }
  const int pad = params_.num_disparities + params_.min_disparity;
  cv::copyMakeBorder(left, pass.pad_left, 0, 0, pad, 0, cv::BORDER_REPLICATE);
  cv::copyMakeBorder(right, pass.pad_right, 0, 0, pad, 0, cv::BORDER_REPLICATE);
  pass.matcher->compute(pass.pad_left, pass.pad_right, pass.pad_raw);
  // A view, not a copy: to_float reads it straight away.
  pass.raw = pass.pad_raw(cv::Rect(pad, 0, left.cols, left.rows));
}

void Disparity::left_pass(const cv::Mat& left, const cv::Mat& right, cv::Mat& disparity_px) {
  match(pass_[0], left, right);
  to_float(pass_[0].raw, disparity_px);
}

void Disparity::right_pass(const cv::Mat& left, const cv::Mat& right) {
  // Mirroring makes the right image a "left" input: a match found at x' - d in the mirrored
  // left image is at u_right + d in the original left one, so d is the right disparity.
  cv::flip(right, flip_left_, 1);
  cv::flip(left, flip_right_, 1);
  match(pass_[1], flip_left_, flip_right_);
  to_float(pass_[1].raw, right_flipped_f_);
  cv::flip(right_flipped_f_, right_disp_, 1);
}

int Disparity::left_right_check(cv::Mat& disparity_px) const {
  const int w = disparity_px.cols;
  const float max_diff = params_.left_right_max_diff_px;
  std::atomic<int> rejected_total{0};
  cv::parallel_for_(cv::Range(0, disparity_px.rows), [&](const cv::Range& rows) {
    int rejected = 0;
    for (int v = rows.start; v < rows.end; ++v) {
      float* dl = disparity_px.ptr<float>(v);
      const float* dr = right_disp_.ptr<float>(v);
      for (int u = 0; u < w; ++u) {
        const float d = dl[u];
        if (!is_valid_disparity(d)) continue;
        // lround(u - d) without the libm call: d is a multiple of 1/16, so x is exact and,
        // for x > 0, truncation of x is the rounded value; x <= 0 means u - d rounds below 0.
        const float x = static_cast<float>(u) - d + 0.5f;
        const int ur = x > 0.f ? static_cast<int>(x) : -1;
        bool ok = false;
        if (ur >= 0 && ur < w) {
          const float d2 = dr[ur];
          ok = is_valid_disparity(d2) && std::fabs(d - d2) <= max_diff;
        }
        if (!ok) {
          dl[u] = kInvalidDisparity;
          ++rejected;
        }
      }
    }
    rejected_total += rejected;
  });
  return rejected_total.load();
}

void Disparity::margin_pass(const cv::Mat& disparity_px) {
  const bool explicit_check = params_.left_right_check;
  const int w = disparity_px.cols;
  const float limit =
      std::max(1.f / 16.f, explicit_check
                               ? params_.left_right_max_diff_px
                               : static_cast<float>(std::max(0, params_.matcher_disp12_max_diff)));
  margin_.create(disparity_px.size(), CV_8UC1);
  if (!explicit_check) implied_right_.create(disparity_px.size(), CV_32F);
  cv::parallel_for_(cv::Range(0, disparity_px.rows), [&](const cv::Range& rows) {
    for (int v = rows.start; v < rows.end; ++v) {
      const float* dl = disparity_px.ptr<float>(v);
      const float* dr;
      if (explicit_check) {
        dr = right_disp_.ptr<float>(v);
      } else {
        // The right disparity the left map implies: the largest (nearest) left disparity that
        // lands on each right pixel, as occlusion orders them.
        float* r = implied_right_.ptr<float>(v);
        std::fill(r, r + w, kInvalidDisparity);
        for (int u = 0; u < w; ++u) {
          const float d = dl[u];
          if (!is_valid_disparity(d)) continue;
          const float x = static_cast<float>(u) - d + 0.5f;
          const int ur = x > 0.f ? static_cast<int>(x) : -1;
          if (ur >= 0 && ur < w && d > r[ur]) r[ur] = d;
        }
        dr = r;
      }
      uint8_t* m = margin_.ptr<uint8_t>(v);
      for (int u = 0; u < w; ++u) {
        const float d = dl[u];
        if (!is_valid_disparity(d)) {
          m[u] = 0;
          continue;
        }
        float e = limit;
        const float x = static_cast<float>(u) - d + 0.5f;
        const int ur = x > 0.f ? static_cast<int>(x) : -1;
        if (ur >= 0 && ur < w && is_valid_disparity(dr[ur]))
          e = std::min(limit, std::fabs(d - dr[ur]));
        // A valid pixel keeps a margin of at least 1: 0 means invalid.
        m[u] = static_cast<uint8_t>(std::max(1.f, 255.f * (1.f - e / limit) + 0.5f));
      }
    }
  });
}

void Disparity::process(const cv::Mat& left, const cv::Mat& right, cv::Mat& disparity_px) {
  if (left.empty() || right.empty()) throw InputError("Disparity::process", "empty image");
  if (left.type() != CV_8UC1 || right.type() != CV_8UC1)
    throw InputError("Disparity::process", "images must be CV_8UC1");
  if (left.size() != right.size()) throw InputError("Disparity::process", "image sizes differ");
  if (left.cols <= params_.num_disparities + block_size())
    throw InputError("Disparity::process", "image narrower than the disparity range");

  rejected_lr_ = 0;
  if (!params_.left_right_check) {
    left_pass(left, right, disparity_px);
    right_disp_.release();
    if (params_.compute_margin) margin_pass(disparity_px);
    return;
  }
  if (params_.parallel_passes) {
    // Two tasks; each matcher still splits its rows on the pool unless this runs nested.
    cv::parallel_for_(
        cv::Range(0, 2),
        [&](const cv::Range& r) {
          for (int i = r.start; i < r.end; ++i) {
            if (i == 0)
              left_pass(left, right, disparity_px);
            else
              right_pass(left, right);
          }
        },
        2);
  } else {
    left_pass(left, right, disparity_px);
    right_pass(left, right);
  }
  rejected_lr_ = left_right_check(disparity_px);
  if (params_.compute_margin) margin_pass(disparity_px);
}

}  // namespace stereoflow
