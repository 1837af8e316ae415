#include "daemon/tools/trajectory_plot.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include <opencv2/imgproc.hpp>

namespace stereoflow {
namespace {

const cv::Scalar kMeasured(200, 90, 20);   // blue-ish (BGR)
const cv::Scalar kTruth(60, 160, 60);      // green
const cv::Scalar kAxis(40, 40, 40);
const cv::Scalar kGrid(225, 225, 225);

double nice_step(double range) {
  const double raw = range / 5.0;
  const double p = std::pow(10.0, std::floor(std::log10(raw)));
  for (double m : {1.0, 2.0, 5.0, 10.0})
    if (m * p >= raw) return m * p;
  return 10 * p;
}

void draw_series(cv::Mat& img, const cv::Rect& box, const std::vector<TrajectorySample>& s,
                 int axis, const cv::Vec3d& ref, double t0, double t1, double lo, double hi,
                 const cv::Scalar& color, int thickness) {
  const auto px = [&](double t, double v) {
    const double x = box.x + (t - t0) / (t1 - t0) * box.width;
    const double y = box.y + box.height - (v - lo) / (hi - lo) * box.height;
    return cv::Point(static_cast<int>(std::lround(x)), static_cast<int>(std::lround(y)));
  };
  bool have_prev = false;
  cv::Point prev;
  for (const auto& q : s) {
    if (!q.valid) {
      have_prev = false;
      continue;
    }
    const double v = std::clamp((q.p[axis] - ref[axis]) * 1000.0, lo, hi);
    const cv::Point p = px(q.t_s, v);
    if (have_prev) cv::line(img, prev, p, color, thickness, cv::LINE_AA);
    else cv::circle(img, p, thickness, color, cv::FILLED, cv::LINE_AA);
    prev = p;
    have_prev = true;
  }
}

}  // namespace

cv::Mat render_trajectory_plot(const std::vector<TrajectorySample>& measured,
                               const std::vector<TrajectorySample>& truth,
                               const TrajectoryPlotOptions& opt) {
  cv::Mat img(opt.size, CV_8UC3, cv::Scalar(255, 255, 255));
  double t0 = 1e300, t1 = -1e300, range = opt.range_m * 1000.0;
  const bool auto_range = range <= 0;
  for (const auto* s : {&measured, &truth})
    for (const auto& q : *s) {
      t0 = std::min(t0, q.t_s);
      t1 = std::max(t1, q.t_s);
      if (auto_range && q.valid)
        for (int a = 0; a < 2; ++a) range = std::max(range, std::abs(q.p[a] - opt.reference[a]) * 1000.0);
    }
  if (!(t1 > t0)) {
    t0 = 0;
    t1 = 1;
  }
  if (!(range > 0)) range = 10;
  range = std::ceil(range * 1.15 / 5.0) * 5.0;
  const int left = 80, right = 20, top = 75, gap = 60, bottom = 50;
  const int ph = (opt.size.height - top - gap - bottom) / 2;
  const int pw = opt.size.width - left - right;
  cv::putText(img, opt.title, {left, 30}, cv::FONT_HERSHEY_SIMPLEX, 0.7, kAxis, 2, cv::LINE_AA);
  // Legend.
  int lx = opt.size.width - right - 330;
  cv::line(img, {lx, 50}, {lx + 30, 50}, kMeasured, 2, cv::LINE_AA);
  cv::putText(img, "measured", {lx + 36, 55}, cv::FONT_HERSHEY_SIMPLEX, 0.5, kAxis, 1, cv::LINE_AA);
  if (!truth.empty()) {
    lx += 140;
    cv::line(img, {lx, 50}, {lx + 30, 50}, kTruth, 4, cv::LINE_AA);
    cv::putText(img, "ground truth", {lx + 36, 55}, cv::FONT_HERSHEY_SIMPLEX, 0.5, kAxis, 1, cv::LINE_AA);
  }
  const char* names[2] = {"x [mm]", "y [mm]"};
  const double tstep = nice_step(t1 - t0), vstep = nice_step(2 * range);
  for (int a = 0; a < 2; ++a) {
    const cv::Rect box(left, top + a * (ph + gap), pw, ph);
    char buf[64];
    for (double v = -std::floor(range / vstep) * vstep; v <= range + 1e-9; v += vstep) {
      const int y = static_cast<int>(box.y + box.height - (v + range) / (2 * range) * box.height);
      cv::line(img, {box.x, y}, {box.x + box.width, y}, std::abs(v) < 1e-9 ? cv::Scalar(170, 170, 170) : kGrid, 1);
      std::snprintf(buf, sizeof(buf), "%g", v);
      cv::putText(img, buf, {box.x - 55, y + 5}, cv::FONT_HERSHEY_SIMPLEX, 0.45, kAxis, 1, cv::LINE_AA);
    }
    for (double t = std::ceil(t0 / tstep) * tstep; t <= t1 + 1e-9; t += tstep) {
      const int x = static_cast<int>(box.x + (t - t0) / (t1 - t0) * box.width);
      cv::line(img, {x, box.y}, {x, box.y + box.height}, kGrid, 1);
      std::snprintf(buf, sizeof(buf), "%g", t);
      cv::putText(img, buf, {x - 10, box.y + box.height + 18}, cv::FONT_HERSHEY_SIMPLEX, 0.45, kAxis, 1, cv::LINE_AA);
    }
    cv::rectangle(img, box, kAxis, 1);
    cv::putText(img, names[a], {box.x, box.y - 8}, cv::FONT_HERSHEY_SIMPLEX, 0.5, kAxis, 1, cv::LINE_AA);
    draw_series(img, box, truth, a, opt.reference, t0, t1, -range, range, kTruth, 4);
    draw_series(img, box, measured, a, opt.reference, t0, t1, -range, range, kMeasured, 2);
  }
  cv::putText(img, "time [s]", {left + pw / 2 - 30, opt.size.height - 10}, cv::FONT_HERSHEY_SIMPLEX,
              0.5, kAxis, 1, cv::LINE_AA);
  return img;
}

}  // namespace stereoflow
