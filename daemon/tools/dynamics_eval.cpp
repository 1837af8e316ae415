#include "daemon/tools/dynamics_eval.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <vector>

#include <yaml-cpp/yaml.h>

#include "daemon/core/input_error.hpp"
#include "daemon/io/dynamics_csv.hpp"
#include "daemon/tools/results_io.hpp"

namespace stereoflow {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

double quantile(std::vector<double> v, double q) {
  if (v.empty()) return kNaN;
  std::sort(v.begin(), v.end());
  const double x = q * static_cast<double>(v.size() - 1);
  const size_t i = static_cast<size_t>(x);
  const double f = x - static_cast<double>(i);
  return i + 1 < v.size() ? v[i] * (1 - f) + v[i + 1] * f : v[i];
}

struct Move {
  double t0, t1;
  cv::Vec2d from, to;
};

std::vector<Move> read_moves(const std::filesystem::path& scene, double min_move_m,
                             int64_t& t0_ns) {
  std::vector<Move> out;
  t0_ns = 0;
  if (!std::filesystem::exists(scene)) return out;
  try {
    const YAML::Node n = YAML::LoadFile(scene.string());
    if (n["t0_ns"]) t0_ns = n["t0_ns"].as<int64_t>();
    const YAML::Node path = n["path"];
    if (!path || !path.IsSequence()) return out;
    for (const YAML::Node& g : path) {
      if (!g["from"] || !g["to"] || !g["t"]) continue;
      Move m{g["t"][0].as<double>(),
             g["t"][1].as<double>(),
             {g["from"][0].as<double>(), g["from"][1].as<double>()},
             {g["to"][0].as<double>(), g["to"][1].as<double>()}};
      if (cv::norm(m.to - m.from) >= min_move_m) out.push_back(m);
    }
  } catch (const YAML::Exception& e) {
    throw InputError(scene.string(), e.what());
  }
  return out;
}

// Time after m.t0 at which the series (time, xy) first passes half way, along the move's
// direction, from its median before the move to its median after; NaN when it cannot tell.
double half_way_time(const std::vector<std::pair<double, cv::Vec2d>>& s, const Move& m) {
  const cv::Vec2d u = (m.to - m.from) * (1.0 / cv::norm(m.to - m.from));
  std::vector<double> before, after;
  for (const auto& [t, p] : s) {
    if (t >= m.t0 - 0.3 && t < m.t0) before.push_back(u.dot(p));
    if (t >= m.t1 + 0.3 && t < m.t1 + 0.6) after.push_back(u.dot(p));
  }
  if (before.size() < 5 || after.size() < 5) return kNaN;
  const double b = quantile(before, 0.5), a = quantile(after, 0.5);
  if (std::abs(a - b) < 0.5 * cv::norm(m.to - m.from)) return kNaN;  // it did not follow
  for (const auto& [t, p] : s)
    if (t >= m.t0 && t < m.t1 + 0.6 && (u.dot(p) - b) / (a - b) >= 0.5) return t;
  return kNaN;
}

}  // namespace

DynamicsReport evaluate_dynamics(const std::filesystem::path& seq_dir,
                                 const std::filesystem::path& out_dir,
                                 const DynamicsEvalOptions& opt) {
  DynamicsReport r;
  const auto truth_path = seq_dir / "truth_dynamics.csv", dyn_path = out_dir / "dynamics.csv";
  if (!std::filesystem::exists(truth_path) || !std::filesystem::exists(dyn_path)) return r;
  r.scored = true;
  const std::vector<TruthDynamicsRow> truth = read_truth_dynamics(truth_path);
  const std::vector<DynamicsRow> dyn = read_dynamics(dyn_path);
  std::map<int64_t, const DynamicsRow*> by_index;
  for (const DynamicsRow& d : dyn) by_index[d.index] = &d;

  std::vector<double> landing, crossing, sigma, exit_err, speed_err, rate_err, rate_ratio;
  int64_t on_since = -1;
  for (const TruthDynamicsRow& t : truth) {
    if (!t.stream) {
      on_since = -1;
      continue;
    }
    if (on_since < 0) on_since = t.t_ns;
    if ((t.t_ns - on_since) * 1e-9 < opt.settle_s) continue;
    const auto it = by_index.find(t.index);
    if (it == by_index.end()) continue;
    const DynamicsRow& d = *it->second;
    ++r.stream_frames;
    r.ballistic_frames += d.fit == "ballistic";
    r.vertical_frames += d.fit == "vertical";
    r.not_ballistic_frames += d.fit == "not_ballistic";
    r.too_short_frames += d.fit == "too_short";
    if (d.landing) {
      landing.push_back(std::hypot(d.landing_point[0] - t.landing_point[0],
                                   d.landing_point[1] - t.landing_point[1]));
      sigma.push_back(d.landing_sigma_m);
      if (t.crossing)
        crossing.push_back(std::hypot(d.crossing_point[0] - t.crossing_point[0],
                                      d.crossing_point[1] - t.crossing_point[1]));
    }
    const double v_exit = cv::norm(t.exit_velocity);
    if (d.exit_speed_mps > 0 && v_exit > 0)
      exit_err.push_back(std::abs(d.exit_speed_mps / v_exit - 1));
    if (d.flow_speed_mps > 0 && t.rim_speed_mps > 0) {
      speed_err.push_back(std::abs(d.flow_speed_mps / t.rim_speed_mps - 1));
      r.texture_frames += d.speed_source == "texture";
    }
    if (d.rate_m3ps > 0 && t.rate_m3ps > 0) {
      rate_err.push_back(std::abs(d.rate_m3ps / t.rate_m3ps - 1));
      rate_ratio.push_back(d.rate_m3ps / t.rate_m3ps);
    }
  }
  r.landing_frames = static_cast<int>(landing.size());
  r.landing_median_m = quantile(landing, 0.5);
  r.landing_p95_m = quantile(landing, 0.95);
  r.landing_sigma_median_m = quantile(sigma, 0.5);
  r.crossing_frames = static_cast<int>(crossing.size());
  r.crossing_median_m = quantile(crossing, 0.5);
  r.crossing_p95_m = quantile(crossing, 0.95);
  r.exit_frames = static_cast<int>(exit_err.size());
  r.exit_speed_error_median = quantile(exit_err, 0.5);
  r.exit_speed_error_p95 = quantile(exit_err, 0.95);
  r.speed_frames = static_cast<int>(speed_err.size());
  r.flow_speed_error_median = quantile(speed_err, 0.5);
  r.rate_frames = static_cast<int>(rate_err.size());
  r.rate_error_median = quantile(rate_err, 0.5);
  r.rate_ratio_median = quantile(rate_ratio, 0.5);

  // Lead: for every path move, when the predicted landing and the average each pass half way.
  int64_t t0_ns = 0;
  const std::vector<Move> moves = read_moves(seq_dir / "scene.yaml", opt.min_move_m, t0_ns);
  std::vector<double> leads;
  if (!moves.empty() && std::filesystem::exists(out_dir / "results.csv")) {
    std::vector<std::pair<double, cv::Vec2d>> land, avg;
    for (const DynamicsRow& d : dyn)
      if (d.landing)
        land.push_back({(d.t_ns - t0_ns) * 1e-9, {d.landing_point[0], d.landing_point[1]}});
    for (const ResultRow& a : read_results(out_dir / "results.csv"))
      if (a.flow) avg.push_back({(a.t_ns - t0_ns) * 1e-9, {a.avg[0], a.avg[1]}});
    for (const Move& m : moves) {
      const double tl = half_way_time(land, m), ta = half_way_time(avg, m);
      if (std::isfinite(tl) && std::isfinite(ta)) leads.push_back(ta - tl);
    }
  }
  r.lead_events = static_cast<int>(leads.size());
  r.lead_median_s = quantile(leads, 0.5);
  r.lead_min_s = leads.empty() ? kNaN : *std::min_element(leads.begin(), leads.end());
  return r;
}

std::string format_dynamics_report(const DynamicsReport& r) {
  if (!r.scored) return "stream model        not scored (no truth_dynamics.csv or dynamics.csv)\n";
  char buf[1536];
  std::snprintf(
      buf, sizeof buf,
      "stream frames       %d (ballistic %d, vertical %d, not ballistic %d, too short %d)\n"
      "landing             %d frames, median %.1f mm, p95 %.1f mm (reported 1-sigma median %.1f "
      "mm)\n"
      "crossing now        %d frames, median %.1f mm, p95 %.1f mm\n"
      "landing lead        %d moves, median %.0f ms, min %.0f ms (average half-way - landing "
      "half-way)\n"
      "exit speed error    %d frames, median %.1f %%, p95 %.1f %%\n"
      "flow speed error    %d frames (%d from texture), median %.1f %%\n"
      "rate error          %d frames, median %.1f %% (estimate / truth median %.2f)\n",
      r.stream_frames, r.ballistic_frames, r.vertical_frames, r.not_ballistic_frames,
      r.too_short_frames, r.landing_frames, 1e3 * r.landing_median_m, 1e3 * r.landing_p95_m,
      1e3 * r.landing_sigma_median_m, r.crossing_frames, 1e3 * r.crossing_median_m,
      1e3 * r.crossing_p95_m, r.lead_events, 1e3 * r.lead_median_s, 1e3 * r.lead_min_s,
      r.exit_frames, 100 * r.exit_speed_error_median, 100 * r.exit_speed_error_p95, r.speed_frames,
      r.texture_frames, 100 * r.flow_speed_error_median, r.rate_frames, 100 * r.rate_error_median,
      r.rate_ratio_median);
  return buf;
}

std::string dynamics_json_fields(const DynamicsReport& r) {
  auto num = [](double v) {
    if (!std::isfinite(v)) return std::string("-1");
    char b[32];
    std::snprintf(b, sizeof b, "%.6g", v);
    return std::string(b);
  };
  std::string s;
  auto add = [&](const char* k, const std::string& v) {
    s += (s.empty() ? "" : ", ") + std::string("\"") + k + "\": " + v;
  };
  add("dynamics_scored", r.scored ? "true" : "false");
  add("stream_frames", std::to_string(r.stream_frames));
  add("ballistic_frames", std::to_string(r.ballistic_frames));
  add("landing_frames", std::to_string(r.landing_frames));
  add("landing_median_m", num(r.landing_median_m));
  add("landing_p95_m", num(r.landing_p95_m));
  add("landing_sigma_median_m", num(r.landing_sigma_median_m));
  add("crossing_frames", std::to_string(r.crossing_frames));
  add("crossing_median_m", num(r.crossing_median_m));
  add("crossing_p95_m", num(r.crossing_p95_m));
  add("lead_events", std::to_string(r.lead_events));
  add("lead_median_s", num(r.lead_median_s));
  add("lead_min_s", num(r.lead_min_s));
  add("exit_frames", std::to_string(r.exit_frames));
  add("exit_speed_error_median", num(r.exit_speed_error_median));
  add("exit_speed_error_p95", num(r.exit_speed_error_p95));
  add("speed_frames", std::to_string(r.speed_frames));
  add("texture_frames", std::to_string(r.texture_frames));
  add("flow_speed_error_median", num(r.flow_speed_error_median));
  add("rate_frames", std::to_string(r.rate_frames));
  add("rate_error_median", num(r.rate_error_median));
  add("rate_ratio_median", num(r.rate_ratio_median));
  return s;
}

}  // namespace stereoflow
