#include "daemon/tools/evaluator.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <utility>
#include <vector>

#include <yaml-cpp/yaml.h>

#include "daemon/core/input_error.hpp"
#include "daemon/core/pose_track.hpp"
#include "daemon/core/rectification.hpp"
#include "daemon/io/calibration_io.hpp"
#include "daemon/io/control_script.hpp"
#include "daemon/io/sequence.hpp"
#include "daemon/tools/results_io.hpp"

namespace stereoflow {
namespace fs = std::filesystem;
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

double quantile(std::vector<double> v, double q) {
  if (v.empty()) return kNaN;
  const size_t k =
      std::min(v.size() - 1, static_cast<size_t>(std::floor(q * (v.size() - 1) + 0.5)));
  std::nth_element(v.begin(), v.begin() + static_cast<long>(k), v.end());
  return v[k];
}

fs::path frame_file(const fs::path& dir, int64_t index) {
  char name[32];
  std::snprintf(name, sizeof(name), "%06lld.csv", static_cast<long long>(index));
  return dir / name;
}

std::string scenario_name(const fs::path& seq_dir) {
  const fs::path p = seq_dir / "scene.yaml";
  if (!fs::exists(p)) return seq_dir.filename().string();
  try {
    const YAML::Node n = YAML::LoadFile(p.string());
    if (n["scenario"]) return n["scenario"].as<std::string>();
  } catch (const YAML::Exception&) {
  }
  return seq_dir.filename().string();
}

// A world point in the rectified left camera's frame at pose T_world_camera.
cv::Vec3d rectified_left(const Rectifier& rect, const cv::Matx44d& T_world_camera,
                         const cv::Point3f& X) {
  const cv::Vec4d c = T_world_camera.inv() * cv::Vec4d(X.x, X.y, X.z, 1.0);
  return rect.R1() * cv::Vec3d(c[0], c[1], c[2]);
}

// Its rectified-left pixel (u, v) and disparity f·B/z.
cv::Vec3d pixel_and_disparity(const Rectifier& rect, const cv::Vec3d& x) {
  const cv::Matx34d& P = rect.P1();
  return {P(0, 0) * x[0] / x[2] + P(0, 2), P(1, 1) * x[1] / x[2] + P(1, 2),
          rect.focal_px() * rect.baseline_m() / x[2]};
}

}  // namespace

FlowLatency flow_latency(const std::vector<FlowStateRow>& rows, bool to_flow, int confirm_rows) {
  FlowLatency out;
  const size_t confirm = static_cast<size_t>(std::max(confirm_rows, 1));
  for (size_t i = 1; i < rows.size(); ++i) {
    if (rows[i].truth_flow != to_flow || rows[i - 1].truth_flow == to_flow) continue;
    const int64_t t0 = rows[i].t_ns;
    size_t end = i;  // the event is watched while the truth stays in its new state
    while (end < rows.size() && rows[end].truth_flow == to_flow) ++end;
    if (end - i < confirm) continue;  // too short to be confirmed at all: not scored
    size_t run = 0;
    bool confirmed = false;
    for (size_t k = i; k < end && !confirmed; ++k) {
      run = rows[k].result_flow == to_flow ? run + 1 : 0;
      if (run == confirm) {
        out.latencies_s.push_back(static_cast<double>(rows[k + 1 - confirm].t_ns - t0) * 1e-9);
        confirmed = true;
      }
    }
    if (!confirmed) {
      const int64_t watched_to = end < rows.size() ? rows[end].t_ns : rows.back().t_ns;
      out.latencies_s.push_back(static_cast<double>(watched_to - t0) * 1e-9);
      ++out.censored;
    }
  }
  out.median_s = quantile(out.latencies_s, 0.5);
  out.p95_s = quantile(out.latencies_s, 0.95);
  return out;
}

EvalReport evaluate_run(const fs::path& seq_dir, const fs::path& out_dir, const EvalOptions& opt) {
  EvalReport rep;
  rep.scenario = scenario_name(seq_dir);
  const std::vector<TruthRow> truth = read_truth(seq_dir / "truth.csv");
  const std::vector<ResultRow> results = read_results(out_dir / "results.csv");
  const StereoCalibration calib = load_calibration(seq_dir / "calib.yaml");
  PoseTrack poses(calib.T_world_camera);
  const Rectifier rect(calib);
  std::vector<ControlEntry> control;
  if (fs::exists(seq_dir / "control.yaml")) control = load_control_script(seq_dir / "control.yaml");
  ControlScriptPlayer player(control);

  std::vector<size_t> by_index;  // truth row for each result row
  {
    size_t j = 0;
    for (const ResultRow& r : results) {
      while (j < truth.size() && truth[j].index < r.index) ++j;
      if (j == truth.size() || truth[j].index != r.index)
        throw InputError((out_dir / "results.csv").string(),
                         "row with index " + std::to_string(r.index) + " has no truth row");
      if (truth[j].t_ns != r.t_ns)
        throw InputError((out_dir / "results.csv").string(),
                         "index " + std::to_string(r.index) + ": t_ns differs from truth.csv");
      by_index.push_back(j);
    }
  }
  // Times at which the true flow state changes.
  std::vector<int64_t> changes;
  for (size_t i = 1; i < truth.size(); ++i)
    if (truth[i].flow != truth[i - 1].flow) changes.push_back(truth[i].t_ns);
  const auto near_change = [&](int64_t t) {
    const int64_t w = static_cast<int64_t>(opt.transition_exclusion_s * 1e9);
    auto it = std::lower_bound(changes.begin(), changes.end(), t - w);
    return it != changes.end() && *it <= t + w;
  };

  int detected = 0, false_pos = 0;
  std::vector<double> horiz, vert, bias, precision, image_err, range_err, range_abs, disp_err,
      disp_abs;
  std::FILE* point_csv = nullptr;
  if (!opt.point_errors_csv.empty()) {
    point_csv = std::fopen(opt.point_errors_csv.c_str(), "w");
    if (point_csv == nullptr)
      throw InputError(opt.point_errors_csv.string(), "cannot open for writing");
    std::fputs(
        "index,t_ns,u_px,v_px,disparity_px,disparity_error_px,range_error_m,truth_du_dt_px_s\n",
        point_csv);
  }
  // The previous truth frame's points (rectified-left pixel and disparity) for the truth's
  // horizontal image velocity.
  std::vector<cv::Vec3d> prev_px, cur_px;
  int64_t prev_index = -2, prev_t_ns = 0;
  size_t truth_pts_total = 0, truth_pts_covered = 0;
  const bool points =
      fs::is_directory(out_dir / "points") && fs::is_directory(seq_dir / "truth_points");
  rep.has_points = points;
  std::vector<cv::Point3f> rp, tp;
  std::vector<FlowStateRow> states;
  states.reserve(results.size());
  for (size_t k = 0; k < results.size(); ++k) {
    const ResultRow& r = results[k];
    const TruthRow& t = truth[by_index[k]];
    states.push_back({t.t_ns, t.flow, r.flow});
    player.apply_due(r.t_ns, [&](const ControlEntry& e) {
      // The pose track; a flow stage's own pose (its falling direction) is not.
      if (e.is_pose_track_sample()) poses.add(e.t_ns, e.T_world_camera);
    });
    ++rep.frames;
    if (near_change(t.t_ns)) {
      ++rep.excluded;
    } else if (t.flow) {
      ++rep.truth_flow_frames;
      detected += r.flow;
    } else {
      ++rep.truth_no_flow_frames;
      false_pos += r.flow;
    }
    if (r.flow && t.flow) {
      ++rep.position_frames;
      const cv::Vec3d e = r.avg - t.avg;
      horiz.push_back(std::hypot(e[0], e[1]));
      vert.push_back(std::abs(e[2]));
      const cv::Matx44d T = poses.at(r.t_ns);
      const cv::Vec3d axis(T(0, 2), T(1, 2), T(2, 2));
      bias.push_back(e.dot(axis));
    }
    if (points && t.flow && r.flow) {
      const fs::path rf = frame_file(out_dir / "points", r.index);
      const fs::path tf = frame_file(seq_dir / "truth_points", t.index);
      if (!fs::exists(rf) || !fs::exists(tf)) continue;
      rp = read_points_csv(rf);
      tp = read_points_csv(tf);
      if (tp.empty()) continue;
      const cv::Matx44d T = poses.at(r.t_ns);
      const cv::Point3f C(static_cast<float>(T(0, 3)), static_cast<float>(T(1, 3)),
                          static_cast<float>(T(2, 3)));
      cur_px.clear();
      for (const auto& q : tp)
        cur_px.push_back(pixel_and_disparity(rect, rectified_left(rect, T, q)));
      const bool has_prev = prev_index == t.index - 1 && t.t_ns > prev_t_ns;
      for (const auto& p : rp) {
        double best = 1e30, best_cos = -2, range_q = 0;
        size_t j_best = 0;
        const cv::Point3f a = p - C;
        const double range_p = cv::norm(a);
        for (size_t j = 0; j < tp.size(); ++j) {
          const cv::Point3f& q = tp[j];
          best = std::min(best, static_cast<double>(cv::norm(p - q)));
          const cv::Point3f b = q - C;
          const double nb = cv::norm(b), c = a.dot(b) / (range_p * nb);
          if (c > best_cos) {
            best_cos = c;
            range_q = nb;
            j_best = j;
          }
        }
        precision.push_back(best);
        image_err.push_back(std::acos(std::clamp(best_cos, -1.0, 1.0)) * range_p);
        range_err.push_back(range_p - range_q);
        range_abs.push_back(std::abs(range_p - range_q));
        const cv::Vec3d pp = pixel_and_disparity(rect, rectified_left(rect, T, p));
        const cv::Vec3d& qp = cur_px[j_best];
        const double de = pp[2] - qp[2];
        disp_err.push_back(de);
        disp_abs.push_back(std::abs(de));
        if (point_csv != nullptr) {
          // The truth's sideways image motion at that row: the previous frame's truth point on
          // the same row (within half a pixel) nearest in u.
          double du_dt = kNaN;
          if (has_prev) {
            double best_du = 1e30;
            for (const auto& o : prev_px)
              if (std::abs(o[1] - qp[1]) <= 0.5 && std::abs(o[0] - qp[0]) < std::abs(best_du))
                best_du = qp[0] - o[0];
            if (best_du < 1e29) du_dt = best_du / (static_cast<double>(t.t_ns - prev_t_ns) * 1e-9);
          }
          std::fprintf(point_csv, "%lld,%lld,%.2f,%.2f,%.3f,%.4f,%.5f,%.1f\n",
                       static_cast<long long>(r.index), static_cast<long long>(r.t_ns), pp[0],
                       pp[1], pp[2], de, range_p - range_q, du_dt);
        }
      }
      prev_px.swap(cur_px);
      prev_index = t.index;
      prev_t_ns = t.t_ns;
      const double r2 = opt.coverage_radius_m * opt.coverage_radius_m;
      for (const auto& q : tp) {
        ++truth_pts_total;
        for (const auto& p : rp) {
          const cv::Point3f d = p - q;
          if (d.dot(d) <= r2) {
            ++truth_pts_covered;
            break;
          }
        }
      }
    }
  }
  rep.flow_on = flow_latency(states, true, opt.latency_confirm_rows);
  rep.flow_off = flow_latency(states, false, opt.latency_confirm_rows);
  rep.recall = rep.truth_flow_frames ? static_cast<double>(detected) / rep.truth_flow_frames : kNaN;
  rep.false_positive_rate =
      rep.truth_no_flow_frames ? static_cast<double>(false_pos) / rep.truth_no_flow_frames : kNaN;
  rep.horizontal_median_m = quantile(horiz, 0.5);
  rep.horizontal_p95_m = quantile(horiz, 0.95);
  rep.vertical_median_m = quantile(vert, 0.5);
  rep.vertical_p95_m = quantile(vert, 0.95);
  rep.depth_bias_median_m = quantile(bias, 0.5);
  rep.points_scored = static_cast<int>(precision.size());
  rep.point_precision_median_m = quantile(precision, 0.5);
  rep.point_precision_p95_m = quantile(precision, 0.95);
  rep.point_image_error_median_m = quantile(image_err, 0.5);
  rep.point_range_error_median_m = quantile(range_err, 0.5);
  rep.point_range_error_median_abs_m = quantile(range_abs, 0.5);
  rep.point_disparity_error_median_px = quantile(disp_err, 0.5);
  rep.point_disparity_error_median_abs_px = quantile(disp_abs, 0.5);
  if (point_csv != nullptr && std::fclose(point_csv) != 0)
    throw InputError(opt.point_errors_csv.string(), "write failed");
  rep.coverage = truth_pts_total ? static_cast<double>(truth_pts_covered) / truth_pts_total : kNaN;
  return rep;
}

std::string format_report(const EvalReport& r) {
  char buf[2048];
  auto mm = [](double m) { return m * 1000.0; };
  std::snprintf(buf, sizeof(buf),
                "scenario            %s\n"
                "frames              %d scored, %d near a flow change excluded\n"
                "flow recall         %.3f  (%d truth-flow frames)\n"
                "false positive rate %.3f  (%d truth-no-flow frames)\n"
                "average position    %d frames with flow in both\n"
                "  horizontal error  median %.1f mm, p95 %.1f mm\n"
                "  vertical error    median %.1f mm, p95 %.1f mm\n"
                "  depth bias        median %+.1f mm (along the optical axis, + = too far)\n",
                r.scenario.c_str(), r.frames, r.excluded, r.recall, r.truth_flow_frames,
                r.false_positive_rate, r.truth_no_flow_frames, r.position_frames,
                mm(r.horizontal_median_m), mm(r.horizontal_p95_m), mm(r.vertical_median_m),
                mm(r.vertical_p95_m), mm(r.depth_bias_median_m));
  std::string s = buf;
  for (const auto& [label, lat] :
       {std::pair<const char*, const FlowLatency*>{"flow-on latency ", &r.flow_on},
        {"flow-off latency", &r.flow_off}}) {
    if (lat->latencies_s.empty()) {
      std::snprintf(buf, sizeof(buf), "%s    no event\n", label);
    } else {
      std::snprintf(
          buf, sizeof(buf), "%s    median %.0f ms, p95 %.0f ms (%zu events, %d censored)\n", label,
          1000 * lat->median_s, 1000 * lat->p95_s, lat->latencies_s.size(), lat->censored);
    }
    s += buf;
  }
  if (r.has_points) {
    std::snprintf(buf, sizeof(buf),
                  "point precision     median %.1f mm, p95 %.1f mm (%d points)\n"
                  "  against the truth point nearest in the image: image error median %.1f mm,\n"
                  "  range error median %+.1f mm, median |range error| %.1f mm\n"
                  "  disparity error median %+.2f px, median |disparity error| %.2f px\n"
                  "coverage            %.3f of truth points have a flow point within 1 cm\n",
                  mm(r.point_precision_median_m), mm(r.point_precision_p95_m), r.points_scored,
                  mm(r.point_image_error_median_m), mm(r.point_range_error_median_m),
                  mm(r.point_range_error_median_abs_m), r.point_disparity_error_median_px,
                  r.point_disparity_error_median_abs_px, r.coverage);
    s += buf;
  } else {
    s += "point precision     not scored (run stereoflow-run with --points)\n";
  }
  return s;
}

std::string report_json(const EvalReport& r) {
  char buf[2048];
  auto num = [](double v) { return std::isfinite(v) ? v : -1.0; };
  std::snprintf(buf, sizeof(buf),
                "{\"scenario\":\"%s\",\"frames\":%d,\"excluded\":%d,\"truth_flow_frames\":%d,"
                "\"truth_no_flow_frames\":%d,\"recall\":%.4f,\"false_positive_rate\":%.4f,"
                "\"position_frames\":%d,\"horizontal_median_m\":%.5f,\"horizontal_p95_m\":%.5f,"
                "\"vertical_median_m\":%.5f,\"vertical_p95_m\":%.5f,\"depth_bias_median_m\":%.5f,"
                "\"has_points\":%s,\"points_scored\":%d,\"point_precision_median_m\":%.5f,"
                "\"point_precision_p95_m\":%.5f,\"point_image_error_median_m\":%.5f,"
                "\"point_range_error_median_m\":%.5f,\"point_range_error_median_abs_m\":%.5f,"
                "\"point_disparity_error_median_px\":%.4f,\"point_disparity_error_median_abs_px\":%"
                ".4f,\"coverage\":%.4f}",
                r.scenario.c_str(), r.frames, r.excluded, r.truth_flow_frames,
                r.truth_no_flow_frames, num(r.recall), num(r.false_positive_rate),
                r.position_frames, num(r.horizontal_median_m), num(r.horizontal_p95_m),
                num(r.vertical_median_m), num(r.vertical_p95_m), num(r.depth_bias_median_m),
                r.has_points ? "true" : "false", r.points_scored, num(r.point_precision_median_m),
                num(r.point_precision_p95_m), num(r.point_image_error_median_m),
                num(r.point_range_error_median_m), num(r.point_range_error_median_abs_m),
                num(r.point_disparity_error_median_px), num(r.point_disparity_error_median_abs_px),
                num(r.coverage));
  std::string s = buf;
  s.pop_back();  // the closing brace: the latencies follow
  for (const auto& [key, lat] : {std::pair<const char*, const FlowLatency*>{"flow_on", &r.flow_on},
                                 {"flow_off", &r.flow_off}}) {
    s += std::string(",\"") + key + "_latency_s\":[";
    for (size_t i = 0; i < lat->latencies_s.size(); ++i) {
      std::snprintf(buf, sizeof(buf), "%s%.4f", i ? "," : "", lat->latencies_s[i]);
      s += buf;
    }
    std::snprintf(buf, sizeof(buf),
                  "],\"%s_events\":%zu,\"%s_censored\":%d,\"%s_latency_median_s\":%.4f,"
                  "\"%s_latency_p95_s\":%.4f",
                  key, lat->latencies_s.size(), key, lat->censored, key, num(lat->median_s), key,
                  num(lat->p95_s));
    s += buf;
  }
  return s + "}";
}

}  // namespace stereoflow
