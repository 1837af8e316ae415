#include "daemon/core/stream_speed.hpp"

#include <algorithm>
#include <cmath>

namespace stereoflow {

const char* to_string(StreamSpeedSource s) {
  switch (s) {
    case StreamSpeedSource::kNone:
      return "none";
    case StreamSpeedSource::kBallistic:
      return "ballistic";
    case StreamSpeedSource::kTexture:
      return "texture";
  }
  return "?";
}

namespace {

float bilinear(const cv::Mat& g, double u, double v) {
  const int x = static_cast<int>(std::floor(u)), y = static_cast<int>(std::floor(v));
  if (x < 0 || y < 0 || x + 1 >= g.cols || y + 1 >= g.rows) return NAN;
  const double fx = u - x, fy = v - y;
  const uint8_t* r0 = g.ptr<uint8_t>(y);
  const uint8_t* r1 = g.ptr<uint8_t>(y + 1);
  const double top = r0[x] + fx * (r0[x + 1] - r0[x]);
  const double bot = r1[x] + fx * (r1[x + 1] - r1[x]);
  return static_cast<float>(top + fy * (bot - top));
}

}  // namespace

StreamSpeed::StreamSpeed(const Rectifier& rect) : StreamSpeed(rect, Params{}) {}

StreamSpeed::StreamSpeed(const Rectifier& rect, const Params& p) : rect_(rect), params_(p) {
  params_.max_samples = std::max(2, p.max_samples);
  a_.resize(static_cast<size_t>(params_.max_samples));
  b_.resize(static_cast<size_t>(params_.max_samples));
}

int StreamSpeed::sample_profile(const StreamFit& fit, double tau0, int n, const cv::Mat& gray,
                                const cv::Matx44d& T_world_camera, std::vector<float>& out) const {
  // World -> rectified left: X_rect = inv(T_camera_rectified) * inv(T_world_camera) * X_world.
  const cv::Matx44d T = rect_.T_camera_rectified().inv() * T_world_camera.inv();
  const cv::Matx34d PT = rect_.P1() * T;
  auto project = [&](const cv::Vec3d& X, double& u, double& v) {
    const cv::Vec3d x = PT * cv::Vec4d(X[0], X[1], X[2], 1.0);
    if (x[2] <= 1e-6) return false;
    u = x[0] / x[2];
    v = x[1] / x[2];
    return true;
  };
  const double vh = fit.horizontal_speed_mps;
  int valid = 0;
  for (int k = 0; k < n; ++k) {
    const double d = fit.exit_travel_m + vh * (tau0 + k * params_.sample_dt_s);
    double u0, v0, u1, v1;
    out[static_cast<size_t>(k)] = NAN;
    if (!project(fit.point_at(d), u0, v0) || !project(fit.point_at(d + 1e-3), u1, v1)) continue;
    // Unit normal to the projected curve.
    double nx = -(v1 - v0), ny = u1 - u0;
    const double len = std::hypot(nx, ny);
    if (len < 1e-9) continue;
    nx /= len;
    ny /= len;
    double sum = 0;
    int m = 0;
    for (int j = -params_.across_px; j <= params_.across_px; ++j) {
      const float g = bilinear(gray, u0 + j * nx, v0 + j * ny);
      if (std::isnan(g)) continue;
      sum += g;
      ++m;
    }
    if (m == 0) continue;
    out[static_cast<size_t>(k)] = static_cast<float>(sum / m);
    ++valid;
  }
  return valid;
}

void StreamSpeed::process(const StreamFit& fit, const cv::Mat& gray_left, int64_t t_ns,
                          const cv::Matx44d& T_world_camera, double width_m, FlowDynamics& out) {
  out.speed_source = StreamSpeedSource::kNone;
  out.flow_speed_mps = 0;
  out.texture_measured = false;
  out.texture_speed_ratio = 0;
  out.texture_score = 0;
  out.stream_diameter_m = 0;
  out.rate_m3ps = 0;
  out.rate_valid = false;

  const bool ballistic = fit.status == StreamFitStatus::kBallistic && fit.horizontal_speed_mps > 0;
  double v_fit = 0;
  if (ballistic) {
    v_fit = fit.landing_valid ? fit.landing_speed_mps : cv::norm(fit.velocity_at(fit.end_travel_m));
    out.speed_source = StreamSpeedSource::kBallistic;
    out.flow_speed_mps = v_fit;
  }

  const bool have_prev = has_prev_ && !gray_left.empty() && prev_.size() == gray_left.size() &&
                         t_ns > prev_t_ && (t_ns - prev_t_) * 1e-9 <= params_.max_frame_gap_s;
  if (ballistic && have_prev) {
    const double dt = (t_ns - prev_t_) * 1e-9;
    const double vh = fit.horizontal_speed_mps;
    const double tau0 = 0, tau1 = (fit.end_travel_m - fit.exit_travel_m) / vh;
    const int n =
        std::min(params_.max_samples, static_cast<int>((tau1 - tau0) / params_.sample_dt_s) + 1);
    if (n >= params_.min_overlap) {
      sample_profile(fit, tau0, n, gray_left, T_world_camera, a_);
      sample_profile(fit, tau0, n, prev_, prev_T_, b_);
      // NCC of a(k) with b(k - shift), shift = ratio * dt / sample_dt, over the shared samples.
      auto ncc = [&](double ratio, double& score) {
        const double shift = ratio * dt / params_.sample_dt_s;
        double sa = 0, sb = 0, saa = 0, sbb = 0, sab = 0;
        int m = 0;
        for (int k = 0; k < n; ++k) {
          const double kb = k - shift;
          if (kb < 0 || kb > n - 1) continue;
          const int i = static_cast<int>(kb);
          const double f = kb - i;
          const float A = a_[static_cast<size_t>(k)];
          const float B0 = b_[static_cast<size_t>(i)],
                      B1 = b_[static_cast<size_t>(std::min(i + 1, n - 1))];
          if (std::isnan(A) || std::isnan(B0) || std::isnan(B1)) continue;
          const double B = B0 + f * (B1 - B0);
          sa += A;
          sb += B;
          saa += A * A;
          sbb += B * B;
          sab += A * B;
          ++m;
        }
        if (m < params_.min_overlap) return false;
        const double va = saa - sa * sa / m, vb = sbb - sb * sb / m;
        if (va / m < params_.min_contrast * params_.min_contrast ||
            vb / m < params_.min_contrast * params_.min_contrast)
          return false;
        score = (sab - sa * sb / m) / std::sqrt(va * vb);
        return true;
      };
      // The score on the fine grid of ratios, min_ratio + i * ratio_step (-2: unmeasurable).
      const int steps =
          static_cast<int>((params_.max_ratio - params_.min_ratio) / params_.ratio_step + 0.5);
      auto score_at = [&](int i) {
        double s = -2;
        if (i < 0 || i > steps || !ncc(params_.min_ratio + i * params_.ratio_step, s)) return -2.0;
        return s;
      };
      // Coarse to fine: every coarse_steps-th ratio, then uphill on the fine grid from the
      // best of them to the local peak.
      const int K = std::max(1, params_.coarse_steps);
      int best_i = -1;
      double best = -2;
      for (int i = 0; i <= steps; i += K) {
        const double s = score_at(i);
        if (s > best) {
          best = s;
          best_i = i;
        }
      }
      if (K > 1 && steps % K != 0) {
        const double s = score_at(steps);
        if (s > best) {
          best = s;
          best_i = steps;
        }
      }
      double prev_s = best_i >= 0 ? score_at(best_i - 1) : -2,
             next_s = best_i >= 0 ? score_at(best_i + 1) : -2;
      while (best > -2 && (prev_s > best || next_s > best)) {
        if (prev_s > next_s) {
          next_s = best;
          best = prev_s;
          --best_i;
          prev_s = score_at(best_i - 1);
        } else {
          prev_s = best;
          best = next_s;
          ++best_i;
          next_s = score_at(best_i + 1);
        }
      }
      const double best_r = params_.min_ratio + best_i * params_.ratio_step;
      // An interior peak: the texture moved along the curve; parabolic refinement of it.
      if (best_i > 0 && best_i < steps && best >= params_.min_score && prev_s > -2 && next_s > -2) {
        const double den = prev_s - 2 * best + next_s;
        const double off = den < 0 ? 0.5 * (prev_s - next_s) / den : 0.0;
        out.texture_measured = true;
        out.texture_speed_ratio = best_r + std::clamp(off, -0.5, 0.5) * params_.ratio_step;
        out.texture_score = best;
        if (params_.speed_from_texture) {
          out.speed_source = StreamSpeedSource::kTexture;
          out.flow_speed_mps = out.texture_speed_ratio * v_fit;
        }
      } else if (best > -2) {
        out.texture_score = best;
      }
    }
  }
  if (out.flow_speed_mps > 0 && width_m > 0) {
    out.stream_diameter_m = width_m;
    out.rate_m3ps = 0.25 * CV_PI * width_m * width_m * out.flow_speed_mps;
    out.rate_valid = true;
  }
  if (!gray_left.empty()) {
    gray_left.copyTo(prev_);  // same size after the first: no allocation
    prev_t_ = t_ns;
    prev_T_ = T_world_camera;
    has_prev_ = true;
  }
}

}  // namespace stereoflow
