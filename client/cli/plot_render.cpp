#include "plot_render.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <stdexcept>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace stereoflow::plot {
namespace {

constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;
constexpr double kTickFontScale = 0.45;
constexpr double kLabelFontScale = 0.55;
const cv::Scalar kAxisColor{40, 40, 40};
const cv::Scalar kGridColor{225, 225, 225};
const cv::Scalar kReferenceColor{150, 150, 150};

std::string format_tick(double v, double step) {
  // Enough decimals to tell neighbouring ticks apart, no more.
  int decimals = 0;
  if (step < 1) decimals = std::min(6, static_cast<int>(std::ceil(-std::log10(step) - 1e-9)));
  if (std::abs(v) < step * 1e-6) v = 0;  // avoid "-0.00"
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.*f", decimals, v);
  return buf;
}

std::pair<double, double> fit_range(const std::vector<Series>& series, bool use_x) {
  double lo = std::numeric_limits<double>::infinity();
  double hi = -lo;
  for (const auto& s : series) {
    const size_t n = std::min(s.x.size(), s.y.size());
    for (size_t i = 0; i < n; ++i) {
      if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i])) continue;
      const double v = use_x ? s.x[i] : s.y[i];
      lo = std::min(lo, v);
      hi = std::max(hi, v);
    }
  }
  if (!std::isfinite(lo)) return {0.0, 1.0};
  if (hi - lo < 1e-12) {
    const double pad = std::max(std::abs(lo) * 0.1, 1e-3);
    return {lo - pad, hi + pad};
  }
  if (!use_x) {
    const double pad = (hi - lo) * 0.08;
    return {lo - pad, hi + pad};
  }
  return {lo, hi};
}

void draw_dashed_hline(cv::Mat& img, int y, int x0, int x1, const cv::Scalar& color) {
  for (int x = x0; x < x1; x += 12) cv::line(img, {x, y}, {std::min(x + 6, x1), y}, color, 1);
}

void draw_rotated_label(cv::Mat& img, const std::string& text, cv::Point center) {
  int baseline = 0;
  const cv::Size ts = cv::getTextSize(text, kFont, kLabelFontScale, 1, &baseline);
  cv::Mat tile(ts.height + baseline + 4, ts.width + 4, CV_8UC3, cv::Scalar::all(255));
  cv::putText(tile, text, {2, ts.height + 2}, kFont, kLabelFontScale, kAxisColor, 1, cv::LINE_AA);
  cv::Mat rotated;
  cv::rotate(tile, rotated, cv::ROTATE_90_COUNTERCLOCKWISE);
  cv::Rect dst(center.x - rotated.cols / 2, center.y - rotated.rows / 2, rotated.cols,
               rotated.rows);
  dst &= cv::Rect(0, 0, img.cols, img.rows);
  if (dst.area() == 0) return;
  rotated(cv::Rect(dst.x - (center.x - rotated.cols / 2), dst.y - (center.y - rotated.rows / 2),
                   dst.width, dst.height))
      .copyTo(img(dst));
}

}  // namespace

cv::Point2d PlotFrame::to_pixel(double x, double y) const {
  const double fx = (x - x_min) / (x_max - x_min);
  const double fy = (y - y_min) / (y_max - y_min);
  return {area.x + fx * (area.width - 1), area.y + (1.0 - fy) * (area.height - 1)};
}

std::vector<double> nice_ticks(double lo, double hi, int target) {
  std::vector<double> ticks;
  if (!(hi > lo) || target < 1) return ticks;
  const double raw = (hi - lo) / target;
  const double mag = std::pow(10.0, std::floor(std::log10(raw)));
  double step = mag;
  for (double m : {1.0, 2.0, 5.0, 10.0}) {
    step = m * mag;
    if (step >= raw) break;
  }
  const double first = std::ceil(lo / step - 1e-9) * step;
  for (double v = first; v <= hi + step * 1e-9; v += step) ticks.push_back(v);
  return ticks;
}

PlotFrame render_line_plot(const std::vector<Series>& series, const PlotOptions& options,
                           cv::Mat& out) {
  const cv::Size size(std::max(options.size.width, 200), std::max(options.size.height, 150));
  out.create(size, CV_8UC3);
  out.setTo(cv::Scalar::all(255));

  PlotFrame frame;
  auto [x0, x1] = options.x_range ? *options.x_range : fit_range(series, true);
  auto [y0, y1] = options.y_range ? *options.y_range : fit_range(series, false);
  if (!options.y_range) {
    for (double r : options.y_reference_lines) {
      y0 = std::min(y0, r - (y1 - y0) * 0.05);
      y1 = std::max(y1, r + (y1 - y0) * 0.05);
    }
  }
  if (!(x1 > x0)) x1 = x0 + 1;
  if (!(y1 > y0)) y1 = y0 + 1;
  frame.x_min = x0;
  frame.x_max = x1;
  frame.y_min = y0;
  frame.y_max = y1;

  const int left = 90, right = 20, top = options.title.empty() ? 20 : 44, bottom = 62;
  frame.area = cv::Rect(left, top, size.width - left - right, size.height - top - bottom);

  const auto xticks = nice_ticks(x0, x1, std::max(2, frame.area.width / 110));
  const auto yticks = nice_ticks(y0, y1, std::max(2, frame.area.height / 60));
  const double xstep = xticks.size() > 1 ? xticks[1] - xticks[0] : (x1 - x0);
  const double ystep = yticks.size() > 1 ? yticks[1] - yticks[0] : (y1 - y0);
  const int ax_bottom = frame.area.y + frame.area.height - 1;
  const int ax_right = frame.area.x + frame.area.width - 1;

  // Grid first, so curves and axes draw over it.
  for (double t : xticks) {
    const int px = cvRound(frame.to_pixel(t, y0).x);
    cv::line(out, {px, frame.area.y}, {px, ax_bottom}, kGridColor, 1);
  }
  for (double t : yticks) {
    const int py = cvRound(frame.to_pixel(x0, t).y);
    cv::line(out, {frame.area.x, py}, {ax_right, py}, kGridColor, 1);
  }
  for (double r : options.y_reference_lines) {
    if (r < y0 || r > y1) continue;
    draw_dashed_hline(out, cvRound(frame.to_pixel(x0, r).y), frame.area.x, ax_right,
                      kReferenceColor);
  }

  // Curves, clipped to the data area; a non-finite sample ends a segment.
  cv::Mat data = out(frame.area);
  const cv::Point2d origin(frame.area.x, frame.area.y);
  const int thick = std::max(1, options.line_thickness_px);
  for (const auto& s : series) {
    const size_t n = std::min(s.x.size(), s.y.size());
    for (size_t i = 0; i < n; ++i) {
      if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i])) continue;
      const cv::Point2d p = frame.to_pixel(s.x[i], s.y[i]) - origin;
      const bool has_prev = i > 0 && std::isfinite(s.x[i - 1]) && std::isfinite(s.y[i - 1]);
      const bool has_next = i + 1 < n && std::isfinite(s.x[i + 1]) && std::isfinite(s.y[i + 1]);
      if (has_next) {
        const cv::Point2d q = frame.to_pixel(s.x[i + 1], s.y[i + 1]) - origin;
        cv::line(data, cv::Point(cvRound(p.x), cvRound(p.y)), cv::Point(cvRound(q.x), cvRound(q.y)),
                 s.color, thick, cv::LINE_AA);
      } else if (!has_prev) {
        cv::circle(data, cv::Point(cvRound(p.x), cvRound(p.y)), thick + 1, s.color, cv::FILLED,
                   cv::LINE_AA);
      }
    }
  }

  // Axes box, ticks and labels.
  cv::rectangle(out, frame.area, kAxisColor, 1);
  int baseline = 0;
  for (double t : xticks) {
    const int px = cvRound(frame.to_pixel(t, y0).x);
    cv::line(out, {px, ax_bottom}, {px, ax_bottom + 5}, kAxisColor, 1);
    const std::string txt = format_tick(t, xstep);
    const cv::Size ts = cv::getTextSize(txt, kFont, kTickFontScale, 1, &baseline);
    cv::putText(out, txt, {px - ts.width / 2, ax_bottom + 8 + ts.height}, kFont, kTickFontScale,
                kAxisColor, 1, cv::LINE_AA);
  }
  for (double t : yticks) {
    const int py = cvRound(frame.to_pixel(x0, t).y);
    cv::line(out, {frame.area.x - 5, py}, {frame.area.x, py}, kAxisColor, 1);
    const std::string txt = format_tick(t, ystep);
    const cv::Size ts = cv::getTextSize(txt, kFont, kTickFontScale, 1, &baseline);
    cv::putText(out, txt, {frame.area.x - 8 - ts.width, py + ts.height / 2}, kFont, kTickFontScale,
                kAxisColor, 1, cv::LINE_AA);
  }
  if (!options.x_label.empty()) {
    const cv::Size ts = cv::getTextSize(options.x_label, kFont, kLabelFontScale, 1, &baseline);
    cv::putText(out, options.x_label,
                {frame.area.x + frame.area.width / 2 - ts.width / 2, size.height - 12}, kFont,
                kLabelFontScale, kAxisColor, 1, cv::LINE_AA);
  }
  if (!options.y_label.empty()) {
    draw_rotated_label(out, options.y_label, {16, frame.area.y + frame.area.height / 2});
  }
  if (!options.title.empty()) {
    const cv::Size ts = cv::getTextSize(options.title, kFont, 0.65, 1, &baseline);
    cv::putText(out, options.title, {size.width / 2 - ts.width / 2, 28}, kFont, 0.65, kAxisColor, 1,
                cv::LINE_AA);
  }

  // Legend in the top-right corner of the data area.
  std::vector<const Series*> labelled;
  for (const auto& s : series)
    if (!s.label.empty()) labelled.push_back(&s);
  if (!labelled.empty()) {
    int w = 0;
    for (const Series* s : labelled)
      w = std::max(w, cv::getTextSize(s->label, kFont, kLabelFontScale, 1, &baseline).width);
    const int row = 22;
    cv::Rect box(ax_right - (w + 56) - 8, frame.area.y + 8, w + 56,
                 static_cast<int>(labelled.size()) * row + 8);
    cv::rectangle(out, box, cv::Scalar::all(255), cv::FILLED);
    cv::rectangle(out, box, kAxisColor, 1);
    for (size_t i = 0; i < labelled.size(); ++i) {
      const int cy = box.y + 4 + row / 2 + static_cast<int>(i) * row;
      cv::line(out, {box.x + 8, cy}, {box.x + 38, cy}, labelled[i]->color, thick, cv::LINE_AA);
      cv::putText(out, labelled[i]->label, {box.x + 46, cy + 5}, kFont, kLabelFontScale, kAxisColor,
                  1, cv::LINE_AA);
    }
  }
  return frame;
}

cv::Scalar trajectory_color_x() { return {200, 90, 20}; }
cv::Scalar trajectory_color_y() { return {30, 30, 210}; }
cv::Scalar trajectory_color_z() { return {40, 160, 40}; }

PlotFrame render_trajectory_plot(const std::vector<TrajectorySample>& samples,
                                 const TrajectoryPlotOptions& options, cv::Mat& out) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double t0 = (options.relative_time && !samples.empty()) ? samples.front().t_s : 0.0;
  std::vector<Series> series(options.include_z ? 3 : 2);
  series[0].label = "x";
  series[0].color = trajectory_color_x();
  series[1].label = "y";
  series[1].color = trajectory_color_y();
  if (options.include_z) {
    series[2].label = "z";
    series[2].color = trajectory_color_z();
  }
  for (auto& s : series) {
    s.x.reserve(samples.size());
    s.y.reserve(samples.size());
  }
  for (const auto& smp : samples) {
    for (size_t k = 0; k < series.size(); ++k) {
      const bool ok = smp.flow && std::isfinite(smp.avg[static_cast<int>(k)]);
      series[k].x.push_back(smp.t_s - t0);
      series[k].y.push_back(ok ? smp.avg[static_cast<int>(k)] - options.target[static_cast<int>(k)]
                               : nan);
    }
  }
  PlotOptions po = options.plot;
  if (options.radius_m > 0) {
    po.y_reference_lines.push_back(options.radius_m);
    po.y_reference_lines.push_back(-options.radius_m);
  }
  if (!po.x_range && !samples.empty()) {
    // The time axis spans all samples, including flow-free stretches at either end.
    const double a = samples.front().t_s - t0, b = samples.back().t_s - t0;
    po.x_range = std::make_pair(a, b > a ? b : a + 1.0);
  }
  return render_line_plot(series, po, out);
}

void write_png(const std::filesystem::path& path, const cv::Mat& image) {
  // Encode explicitly: the file is PNG whatever its name ends with.
  std::vector<uchar> bytes;
  try {
    if (!cv::imencode(".png", image, bytes)) throw std::runtime_error("encoder refused the image");
  } catch (const cv::Exception& e) {
    throw std::runtime_error(path.string() + ": cannot encode PNG: " + e.what());
  }
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  f.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
  if (!f) throw std::runtime_error(path.string() + ": cannot write file");
}

}  // namespace stereoflow::plot
