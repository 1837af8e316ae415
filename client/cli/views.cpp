// stereoflowctl snapshot (paper Fig. 3) and plot (paper Fig. 4): fetch or collect, then render
// with stereoflow_plot.
#include <cmath>
#include <cstdio>
#include <exception>
#include <iostream>
#include <limits>
#include <mutex>

#include "commands.hpp"
#include "daemon/tools/results_io.hpp"
#include "depth_flow_render.hpp"
#include "interrupt.hpp"
#include "plot_render.hpp"
#include "snapshot_render.hpp"

namespace stereoflow::ctl {
namespace {

cv::Mat to_mat(const client::Image& img) {
  if (img.empty() || img.channels != 1) return {};
  cv::Mat m(img.height, img.width, CV_8UC1);
  std::copy(img.pixels.begin(), img.pixels.end(), m.data);
  return m;
}

cv::Vec3d vec(const client::Vec3& v) { return {v.x, v.y, v.z}; }

void add_outline(const client::Roi& roi, std::vector<plot::Segment3d>& edges,
                 std::vector<plot::Segment3d>& excluded) {
  for (const auto& c : roi.cones) {
    const auto e = plot::cone_outline(vec(c.apex), vec(c.axis), c.half_angle_deg, c.length_m);
    edges.insert(edges.end(), e.begin(), e.end());
  }
  for (const auto& b : roi.boxes) {
    const auto e = plot::box_outline(vec(b.min), vec(b.max));
    edges.insert(edges.end(), e.begin(), e.end());
  }
  for (const auto& b : roi.exclusions) {
    const auto e = plot::box_outline(vec(b.min), vec(b.max));
    excluded.insert(excluded.end(), e.begin(), e.end());
  }
}

std::vector<plot::TrajectorySample> read_results_csv(const std::string& path) {
  std::vector<plot::TrajectorySample> out;
  for (const auto& row : read_results(path)) {
    out.push_back({static_cast<double>(row.t_ns) * 1e-9, row.flow, row.avg});
  }
  return out;
}

// Writes the PNG; a failure is reported as "stereoflowctl: <what>: ..." on stderr.
bool write_png_reporting(const std::string& file, const cv::Mat& img, const char* what) {
  try {
    plot::write_png(file, img);
    return true;
  } catch (const std::exception& e) {
    std::cerr << "stereoflowctl: " << what << ": " << e.what() << "\n";
    return false;
  }
}

int write_depth_flow_view(const client::Snapshot& snap, const std::string& file) {
  const client::DepthFlowUpdate& df = *snap.depth_flow;
  plot::DepthFlowScene scene;
  scene.left = to_mat(snap.left);
  scene.image_size = {df.image_width, df.image_height};
  scene.vectors.reserve(df.grid.size());
  for (const auto& g : df.grid) {
    scene.vectors.push_back(
        {{g.u, g.v}, {g.du, g.dv}, std::sqrt(g.vx * g.vx + g.vy * g.vy + g.vz * g.vz)});
  }
  size_t n_objects = 0;
  if (snap.objects) {
    for (const auto& o : snap.objects->objects) {
      const double speed = std::sqrt(o.velocity.x * o.velocity.x + o.velocity.y * o.velocity.y +
                                     o.velocity.z * o.velocity.z);
      const double dist = std::sqrt(o.centroid.x * o.centroid.x + o.centroid.y * o.centroid.y +
                                    o.centroid.z * o.centroid.z);
      scene.objects.push_back({static_cast<int>(o.id),
                               {o.bbox.x, o.bbox.y, o.bbox.width, o.bbox.height},
                               static_cast<float>(speed),
                               static_cast<float>(dist),
                               o.confirmed});
    }
    n_objects = snap.objects->objects.size();
  }
  char caption[200];
  std::snprintf(caption, sizeof caption,
                "depth flow seq %llu  %zu vectors  ego-motion %s  %zu objects",
                static_cast<unsigned long long>(df.header.sequence), df.grid.size(),
                df.ego_motion_source.c_str(), n_objects);
  scene.caption = caption;
  cv::Mat out;
  plot::render_depth_flow_view(scene, out);
  if (!write_png_reporting(file, out, "snapshot")) return kExitFailed;
  std::printf("wrote %s (%dx%d): depth flow sequence %llu, %zu vectors, %zu objects\n",
              file.c_str(), out.cols, out.rows, static_cast<unsigned long long>(df.header.sequence),
              df.grid.size(), n_objects);
  return kExitOk;
}

}  // namespace

int cmd_snapshot(client::Client& c, const std::string& file, const std::string& view) {
  if (view != "auto" && view != "pouring" && view != "depth-flow") {
    std::cerr << "stereoflowctl: snapshot: --view must be auto, pouring or depth-flow\n";
    return kExitUsage;
  }
  // A busy or just-started daemon may process no pair within its snapshot timeout: ask again.
  auto r = c.snapshot();
  for (int attempt = 1; attempt < 3 && !r && r.error().code == client::ErrorCode::kUnavailable;
       ++attempt) {
    r = c.snapshot();
  }
  if (!r) return fail("snapshot", r.error());
  if (!r.value()) {
    std::cerr << "stereoflowctl: snapshot: the daemon had no processed pair to show\n";
    return kExitFailed;
  }
  const auto& snap = *r.value();
  const bool depth_view =
      view == "depth-flow" || (view == "auto" && snap.depth_flow && snap.flow_left.empty());
  if (depth_view) {
    if (!snap.depth_flow) {
      std::cerr << "stereoflowctl: snapshot: the daemon published no depth flow (service.pipeline "
                   "is pouring, or "
                   "no depth-flow update yet)\n";
      return kExitFailed;
    }
    return write_depth_flow_view(snap, file);
  }
  plot::SnapshotScene scene;
  scene.left = to_mat(snap.left);
  scene.right = to_mat(snap.right);
  scene.flow_left = to_mat(snap.flow_left);
  scene.flow_right = to_mat(snap.flow_right);
  scene.points_world.reserve(snap.frame.points.size());
  for (const auto& p : snap.frame.points) scene.points_world.emplace_back(p.x, p.y, p.z);
  scene.p_left = cv::Matx34d(snap.p_left.data());
  scene.p_right = cv::Matx34d(snap.p_right.data());
  scene.t_rectified_world = cv::Matx44d(snap.t_rectified_world.data());
  add_outline(snap.roi, scene.roi_edges, scene.exclusion_edges);
  for (size_t i = 0; i < snap.opening.size(); ++i) {  // the fitted rim, closed
    const auto& a = snap.opening[i];
    const auto& b = snap.opening[(i + 1) % snap.opening.size()];
    scene.opening_edges.push_back({{a.x, a.y, a.z}, {b.x, b.y, b.z}});
  }
  const auto& s = snap.frame.summary;
  scene.flow = s.flow && s.n_points_avg > 0;
  scene.avg = vec(s.avg);
  char caption[160];
  std::snprintf(caption, sizeof caption, "seq %llu  flow %s  %u points  roi v%llu",
                static_cast<unsigned long long>(snap.frame.header.sequence), s.flow ? "on" : "off",
                s.n_points, static_cast<unsigned long long>(snap.frame.header.roi_version));
  scene.caption = caption;
  cv::Mat out;
  plot::render_snapshot(scene, out);
  if (!write_png_reporting(file, out, "snapshot")) return kExitFailed;
  std::printf("wrote %s (%dx%d): sequence %llu, %zu points\n", file.c_str(), out.cols, out.rows,
              static_cast<unsigned long long>(snap.frame.header.sequence),
              snap.frame.points.size());
  return kExitOk;
}

int cmd_plot(client::Client& c, const PlotArgs& args) {
  std::vector<plot::TrajectorySample> samples;
  if (args.what != "avg" && !args.results_csv.empty()) {
    std::cerr << "stereoflowctl: plot: --what " << args.what << " is live only (no --results)\n";
    return kExitFailed;
  }
  if (!args.results_csv.empty()) {
    try {
      samples = read_results_csv(args.results_csv);
    } catch (const std::exception& e) {
      std::cerr << "stereoflowctl: plot: " << e.what() << "\n";
      return kExitFailed;
    }
  } else {
    std::mutex m;
    client::Subscription sub;
    sub.on_summary = [&](const client::SummaryMessage& msg) {
      plot::TrajectorySample s;
      s.t_s = static_cast<double>(msg.header.t_left_ns) * 1e-9;
      const client::FlowDynamics& d = msg.summary.dynamics;
      if (args.what == "landing") {
        s.flow = d.landing_valid;
        s.avg = vec(d.landing_point);
      } else if (args.what == "speed") {  // x: flow speed, y: exit speed
        s.flow = d.speed_source != "none";
        s.avg = {d.flow_speed_mps, d.exit_speed_mps, 0};
      } else {
        s.flow = msg.summary.flow && msg.summary.n_points_avg > 0;
        s.avg = vec(msg.summary.avg);
      }
      std::lock_guard lock(m);
      samples.push_back(s);
    };
    const auto r = c.subscribe(sub);
    if (!r) return fail("plot", r.error());
    install_interrupt_handler();
    wait_or_interrupted(args.seconds);
    c.unsubscribe();
  }
  if (samples.empty()) {
    std::cerr << "stereoflowctl: plot: no samples ("
              << (args.results_csv.empty()
                      ? "no flow.summary received from " + c.options().pub_endpoint
                      : args.results_csv + " has no rows")
              << ")\n";
    return kExitFailed;
  }
  if (args.what == "speed") {
    // Two speed series over time, gaps where the model has no speed.
    const double nan = std::numeric_limits<double>::quiet_NaN();
    plot::Series flow{"flow speed at the landing plane", plot::trajectory_color_x(), {}, {}};
    plot::Series exit{"exit speed", plot::trajectory_color_y(), {}, {}};
    const double t0 = samples.front().t_s;
    for (const auto& s : samples) {
      flow.x.push_back(s.t_s - t0);
      exit.x.push_back(s.t_s - t0);
      flow.y.push_back(s.flow ? s.avg[0] : nan);
      exit.y.push_back(s.flow && s.avg[1] > 0 ? s.avg[1] : nan);
    }
    plot::PlotOptions po;
    po.size = {args.width, args.height};
    po.title = args.title.empty() ? "stream speed" : args.title;
    po.y_label = "speed [m/s]";
    cv::Mat out;
    plot::render_line_plot({flow, exit}, po, out);
    if (!write_png_reporting(args.file, out, "plot")) return kExitFailed;
    std::printf("wrote %s (%dx%d): %zu samples\n", args.file.c_str(), out.cols, out.rows,
                samples.size());
    return kExitOk;
  }
  plot::TrajectoryPlotOptions po;
  po.plot.size = {args.width, args.height};
  po.plot.title = !args.title.empty()      ? args.title
                  : args.what == "landing" ? "predicted landing point relative to the target"
                                           : "average flow position relative to the target";
  po.plot.y_label = "position - target [m]";
  po.target = vec(args.target);
  po.radius_m = args.radius_m;
  po.include_z = args.include_z;
  cv::Mat out;
  plot::render_trajectory_plot(samples, po, out);
  if (!write_png_reporting(args.file, out, "plot")) return kExitFailed;
  size_t with_flow = 0;
  for (const auto& s : samples) with_flow += s.flow ? 1 : 0;
  std::printf("wrote %s (%dx%d): %zu samples, %zu with flow\n", args.file.c_str(), out.cols,
              out.rows, samples.size(), with_flow);
  return kExitOk;
}

}  // namespace stereoflow::ctl
