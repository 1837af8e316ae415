#include "daemon/core/depth_flow.hpp"

#include <opencv2/core/utility.hpp>

#include <algorithm>
#include <atomic>
#include <cmath>

#include "daemon/core/disparity.hpp"
#include "daemon/core/input_error.hpp"

namespace stereoflow {

DisparityGeometry DisparityGeometry::pinhole(double f_px, double cx_px, double cy_px,
                                             double baseline_m) {
  DisparityGeometry g;
  // OpenCV's Q for a zero-disparity-rectified pair with Tx = -baseline.
  g.Q = cv::Matx44d(1, 0, 0, -cx_px,  //
                    0, 1, 0, -cy_px,  //
                    0, 0, 0, f_px,    //
                    0, 0, 1.0 / baseline_m, 0);
  return g;
}

bool DisparityGeometry::project(const cv::Vec3f& p, float& u, float& v, float& d) const {
  if (p[2] <= 0.f) return false;
  // Inverse of triangulate for the standard Q (Q00 = Q11 = 1, Q22 = 0).
  const double w = Q(2, 3) / p[2];
  d = static_cast<float>((w - Q(3, 3)) / Q(3, 2));
  u = static_cast<float>(p[0] * w / Q(0, 0) - Q(0, 3) / Q(0, 0));
  v = static_cast<float>(p[1] * w / Q(1, 1) - Q(1, 3) / Q(1, 1));
  return true;
}

DepthFlow::DepthFlow(const DisparityGeometry& geometry) : DepthFlow(geometry, Params{}) {}

DepthFlow::DepthFlow(const DisparityGeometry& geometry, const Params& params)
    : geometry_(geometry), params_(params) {
  if (params_.edge_max_spread_px < 0.f)
    throw InputError("depth_flow.edge_max_spread_px", "must be >= 0");
  if (params_.max_depth_m <= 0.f) throw InputError("depth_flow.max_depth_m", "must be > 0");
  if (params_.max_speed_mps <= 0.f) throw InputError("depth_flow.max_speed_mps", "must be > 0");
}

bool DepthFlow::sample_prev(const cv::Mat& disp, float x, float y, float& d) const {
  const int x0 = static_cast<int>(std::floor(x)), y0 = static_cast<int>(std::floor(y));
  const int x1 = std::min(x0 + 1, disp.cols - 1), y1 = std::min(y0 + 1, disp.rows - 1);
  const float ax = x - static_cast<float>(x0), ay = y - static_cast<float>(y0);
  if (params_.sampling == Sampling::kEdgeAware) {
    const float d00 = disp.at<float>(y0, x0), d01 = disp.at<float>(y0, x1);
    const float d10 = disp.at<float>(y1, x0), d11 = disp.at<float>(y1, x1);
    if (is_valid_disparity(d00) && is_valid_disparity(d01) && is_valid_disparity(d10) &&
        is_valid_disparity(d11)) {
      const float lo = std::min(std::min(d00, d01), std::min(d10, d11));
      const float hi = std::max(std::max(d00, d01), std::max(d10, d11));
      if (hi - lo <= params_.edge_max_spread_px) {
        d = (1.f - ay) * ((1.f - ax) * d00 + ax * d01) + ay * ((1.f - ax) * d10 + ax * d11);
        return true;
      }
    }
  }
  const int xn = ax < 0.5f ? x0 : x1, yn = ay < 0.5f ? y0 : y1;
  d = disp.at<float>(yn, xn);
  return is_valid_disparity(d);
}

void DepthFlow::process(const cv::Mat& disparity_t, const cv::Mat& disparity_prev,
                        const cv::Mat& flow_bw, const cv::Mat& flow_valid, double dt_s,
                        DepthFlowField& out, const cv::Mat& disparity_margin,
                        const cv::Mat& flow_margin) const {
  const char* where = "DepthFlow::process";
  if (disparity_t.empty() || disparity_t.type() != CV_32FC1)
    throw InputError(where, "disparity at t must be CV_32FC1");
  if (disparity_prev.size() != disparity_t.size() || disparity_prev.type() != CV_32FC1)
    throw InputError(where, "disparity at t-1 must be CV_32FC1 of the same size");
  if (flow_bw.size() != disparity_t.size() || flow_bw.type() != CV_32FC2)
    throw InputError(where, "flow must be CV_32FC2 of the image size");
  if (!flow_valid.empty() &&
      (flow_valid.size() != disparity_t.size() || flow_valid.type() != CV_8UC1))
    throw InputError(where, "flow validity must be CV_8UC1 of the image size");
  for (const cv::Mat* m : {&disparity_margin, &flow_margin})
    if (!m->empty() && (m->size() != disparity_t.size() || m->type() != CV_8UC1))
      throw InputError(where, "margins must be CV_8UC1 of the image size");
  if (!(dt_s > 0.0)) throw InputError(where, "capture-time difference must be > 0");

  const cv::Size size = disparity_t.size();
  out.motion_px.create(size, CV_32FC3);
  out.position_m.create(size, CV_32FC3);
  out.prev_position_m.create(size, CV_32FC3);
  out.velocity_mps.create(size, CV_32FC3);
  out.valid.create(size, CV_8UC1);
  out.margin.create(size, CV_8UC1);
  out.dt_s = dt_s;

  const float inv_dt = static_cast<float>(1.0 / dt_s);
  const float max_move = static_cast<float>(params_.max_speed_mps * dt_s);
  const float max_move2 = max_move * max_move;
  const float max_dd = params_.max_disparity_change_px;
  // Points beyond max_depth_m have disparities below this.
  const float min_d =
      static_cast<float>(geometry_.focal_px() * geometry_.baseline_m() / params_.max_depth_m);
  const float xmax = static_cast<float>(size.width - 1), ymax = static_cast<float>(size.height - 1);
  const cv::Vec3f zero(0.f, 0.f, 0.f);
  std::atomic<int> n_valid_total{0};
  // Rows are independent: OpenCV's pool splits them (no threads of our own).
  cv::parallel_for_(cv::Range(0, size.height), [&](const cv::Range& rows) {
    int n_valid = 0;
    for (int v = rows.start; v < rows.end; ++v) {
      const float* dt = disparity_t.ptr<float>(v);
      const cv::Vec2f* f = flow_bw.ptr<cv::Vec2f>(v);
      const uint8_t* fv = flow_valid.empty() ? nullptr : flow_valid.ptr<uint8_t>(v);
      cv::Vec3f* mv = out.motion_px.ptr<cv::Vec3f>(v);
      cv::Vec3f* pos = out.position_m.ptr<cv::Vec3f>(v);
      cv::Vec3f* prev = out.prev_position_m.ptr<cv::Vec3f>(v);
      cv::Vec3f* vel = out.velocity_mps.ptr<cv::Vec3f>(v);
      uint8_t* ok = out.valid.ptr<uint8_t>(v);
      const uint8_t* dm = disparity_margin.empty() ? nullptr : disparity_margin.ptr<uint8_t>(v);
      const uint8_t* fm = flow_margin.empty() ? nullptr : flow_margin.ptr<uint8_t>(v);
      uint8_t* margin = out.margin.ptr<uint8_t>(v);
      for (int u = 0; u < size.width; ++u) {
        // Every output is written exactly once per pixel (the field is 15 MB per frame: stores
        // dominate this loop); anything not measured stays zero.
        const float d = dt[u];
        cv::Vec3f p = zero, p0 = zero, m = zero, vl = zero;
        uint8_t good = 0;
        if (is_valid_disparity(d) && d >= min_d) {
          p = geometry_.triangulate(static_cast<float>(u), static_cast<float>(v), d);
          const float xp = static_cast<float>(u) + f[u][0], yp = static_cast<float>(v) + f[u][1];
          float dp = 0.f;
          if ((!fv || fv[u]) && xp >= 0.f && yp >= 0.f && xp <= xmax && yp <= ymax &&
              sample_prev(disparity_prev, xp, yp, dp) && dp >= min_d &&
              std::fabs(d - dp) <= max_dd) {
            const cv::Vec3f q = geometry_.triangulate(xp, yp, dp);
            const cv::Vec3f delta = p - q;
            if (delta.dot(delta) <= max_move2) {
              m = {-f[u][0], -f[u][1], d - dp};
              p0 = q;
              vl = delta * inv_dt;
              good = 255;
              ++n_valid;
            }
          }
        }
        pos[u] = p;
        prev[u] = p0;
        mv[u] = m;
        vel[u] = vl;
        ok[u] = good;
        margin[u] =
            good ? std::min(dm ? dm[u] : uint8_t{255}, fm ? fm[u] : uint8_t{255}) : uint8_t{0};
      }
    }
    n_valid_total += n_valid;
  });
  out.n_valid = n_valid_total.load();
}

}  // namespace stereoflow
