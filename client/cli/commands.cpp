#include "commands.hpp"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <iostream>
#include <sstream>

#include <fcntl.h>
#include <unistd.h>
#include <zmq.h>

#include "interrupt.hpp"
#include "json_out.hpp"

namespace stereoflow::ctl {

using client::Client;

int fail(const std::string& what, const client::Error& e) {
  std::cerr << "stereoflowctl: " << what << ": " << e.to_string() << "\n";
  return kExitFailed;
}

bool parse_vec3(const std::string& s, client::Vec3& out) {
  double v[3];
  std::istringstream in(s);
  for (int i = 0; i < 3; ++i) {
    if (!(in >> v[i]) || !std::isfinite(v[i])) return false;
    if (i < 2 && in.get() != ',') return false;
  }
  in >> std::ws;
  if (!in.eof()) return false;
  out = {v[0], v[1], v[2]};
  return true;
}

bool parse_apply(const std::string& s, client::RoiApply& out) {
  if (s == "both")
    out = client::RoiApply::kBoth;
  else if (s == "image")
    out = client::RoiApply::kImage;
  else if (s == "points")
    out = client::RoiApply::kPoints;
  else
    return false;
  return true;
}

bool parse_param(const std::string& s, std::pair<std::string, double>& out) {
  const auto eq = s.find('=');
  if (eq == std::string::npos || eq == 0 || eq + 1 == s.size()) return false;
  const std::string value = s.substr(eq + 1);
  double v;
  if (value == "true") {
    v = 1;
  } else if (value == "false") {
    v = 0;
  } else {
    char* end = nullptr;
    v = std::strtod(value.c_str(), &end);
    if (end == value.c_str() || *end != '\0') return false;
  }
  out = {s.substr(0, eq), v};
  return true;
}

std::string format_vec3(const client::Vec3& v, int decimals) {
  char buf[96];
  std::snprintf(buf, sizeof buf, "%+.*f %+.*f %+.*f", decimals, v.x, decimals, v.y, decimals, v.z);
  return buf;
}

namespace {

void vec3_json(JsonWriter& j, const client::Vec3& v) {
  j.begin_array().value(v.x).value(v.y).value(v.z).end_array();
}

void rect_json(JsonWriter& j, const client::ImageRect& r) {
  j.begin_object().key("x").value(r.x).key("y").value(r.y).key("width").value(r.width);
  j.key("height").value(r.height).end_object();
}

void latency_json(JsonWriter& j, const client::LatencyStat& l) {
  j.begin_object().key("name").value(l.name).key("p50_ms").value(l.p50_ms);
  j.key("p99_ms").value(l.p99_ms).key("max_ms").value(l.max_ms).key("count").value(l.count);
  j.end_object();
}

std::string latency_text(const client::LatencyStat& l) {
  char buf[128];
  std::snprintf(buf, sizeof buf, "p50 %.2f  p99 %.2f  max %.2f ms  (n=%llu)", l.p50_ms, l.p99_ms,
                l.max_ms, static_cast<unsigned long long>(l.count));
  return buf;
}

}  // namespace

std::string frame_json(const client::FlowFrame& f, bool with_points) {
  JsonWriter j;
  const auto& h = f.header;
  const auto& s = f.summary;
  j.begin_object();
  j.key("header").begin_object();
  j.key("sequence").value(h.sequence).key("t_left_ns").value(h.t_left_ns);
  j.key("t_right_ns").value(h.t_right_ns).key("t_done_ns").value(h.t_done_ns);
  j.key("frame_id").value(h.frame_id).key("camera_id").value(h.camera_id);
  j.key("roi_version").value(h.roi_version).key("params_version").value(h.params_version);
  j.key("left_sequence").value(h.left_sequence).key("right_sequence").value(h.right_sequence);
  j.key("paired").value(h.paired);
  j.end_object();
  j.key("summary").begin_object();
  j.key("flow").value(s.flow).key("n_points").value(s.n_points);
  j.key("n_points_avg").value(s.n_points_avg);
  j.key("avg");
  if (s.n_points_avg > 0)
    vec3_json(j, s.avg);
  else
    j.null();
  j.key("covariance").begin_array();
  for (double c : s.covariance) j.value(c);
  j.end_array();
  j.key("principal_axis");
  vec3_json(j, s.principal_axis);
  j.key("width_m").value(s.width_m).key("length_m").value(s.length_m);
  j.key("image_extent_left");
  rect_json(j, s.image_extent_left);
  j.key("image_extent_right");
  rect_json(j, s.image_extent_right);
  // Relative to the fitted receiving opening (fit-opening): only once one is fitted, and the
  // position only with an average to relate.
  j.key("opening_fitted").value(s.opening_fitted);
  if (s.opening_fitted) {
    const bool avg = s.n_points_avg > 0;
    j.key("avg_rel_opening");
    if (avg)
      vec3_json(j, s.avg_rel_opening);
    else
      j.null();
    j.key("inside_opening");
    if (avg)
      j.value(s.inside_opening);
    else
      j.null();
    j.key("avg_height_above_opening_m");
    if (avg)
      j.value(s.avg_height_above_opening_m);
    else
      j.null();
  }
  // The stream model: landing point and speeds only where they are meaningful.
  const client::FlowDynamics& d = s.dynamics;
  const bool ballistic = d.fit == "ballistic";
  j.key("flow_dynamics").begin_object();
  j.key("fit").value(d.fit).key("n_points").value(d.n_points).key("n_inliers").value(d.n_inliers);
  j.key("inlier_share").value(d.inlier_share).key("residual_rms_m").value(d.residual_rms_m);
  j.key("exit_velocity");
  if (ballistic)
    vec3_json(j, d.exit_velocity);
  else
    j.null();
  j.key("exit_speed_mps");
  if (ballistic)
    j.value(d.exit_speed_mps);
  else
    j.null();
  j.key("landing_point");
  if (d.landing_valid)
    vec3_json(j, d.landing_point);
  else
    j.null();
  j.key("landing_sigma_m");
  if (d.landing_valid)
    j.value(d.landing_sigma_m);
  else
    j.null();
  j.key("landing_plane").value(d.landing_plane);
  j.key("landing_inside_opening");
  if (d.landing_valid && d.landing_plane == "opening")
    j.value(d.landing_inside_opening);
  else
    j.null();
  j.key("speed_source").value(d.speed_source);
  j.key("flow_speed_mps");
  if (d.speed_source != "none")
    j.value(d.flow_speed_mps);
  else
    j.null();
  j.key("rate_m3ps");
  if (d.rate_valid)
    j.value(d.rate_m3ps);
  else
    j.null();
  j.end_object();
  j.end_object();
  j.key("point_count").value(static_cast<uint64_t>(f.points.size()));
  if (with_points) {
    j.key("points").begin_array();
    for (const auto& p : f.points) {
      j.begin_array().value(static_cast<double>(p.x)).value(static_cast<double>(p.y));
      j.value(static_cast<double>(p.z)).end_array();
    }
    j.end_array();
  }
  j.end_object();
  return j.str();
}

std::string status_json(const client::Status& s) {
  JsonWriter j;
  j.begin_object();
  j.key("sequence").value(s.sequence).key("t_ns").value(s.t_ns).key("uptime_s").value(s.uptime_s);
  j.key("version").value(s.version);
  j.key("cameras").begin_array();
  for (const auto& c : s.cameras) {
    j.begin_object().key("side").value(c.side).key("name").value(c.name).key("up").value(c.up);
    j.key("state").value(c.state).key("fps").value(c.fps).key("frames").value(c.frames);
    j.key("source_drops").value(c.source_drops).key("queue_drops").value(c.queue_drops);
    j.key("flow_drops").value(c.flow_drops).end_object();
  }
  j.end_array();
  j.key("pair_skew");
  latency_json(j, s.pair_skew);
  j.key("stages").begin_array();
  for (const auto& st : s.stages) latency_json(j, st);
  j.end_array();
  j.key("capture_to_publish");
  latency_json(j, s.capture_to_publish);
  j.key("pairs_per_s").value(s.pairs_per_s).key("pairs").value(s.pairs);
  j.key("pairs_skipped").value(s.pairs_skipped).key("publish_drops").value(s.publish_drops);
  j.key("cpu_percent").value(s.cpu_percent).key("rss_kb").value(s.rss_kb);
  j.key("heap_in_use_kb").value(s.heap_in_use_kb).key("heap_held_kb").value(s.heap_held_kb);
  j.key("paused").value(s.paused).key("recording").value(s.recording);
  j.key("recording_dir").value(s.recording_dir);
  j.key("roi_version").value(s.roi_version).key("params_version").value(s.params_version);
  j.key("control_requests").value(s.control_requests);
  j.key("control_errors").value(s.control_errors);
  j.key("pipeline").value(s.pipeline);
  j.key("depth_flow_updates")
      .value(s.depth_flow_updates)
      .key("depth_flow_per_s")
      .value(s.depth_flow_per_s);
  j.key("depth_flow_drops").value(s.depth_flow_drops);
  j.key("depth_flow_capture_to_publish");
  latency_json(j, s.depth_flow_capture_to_publish);
  j.key("odometry_samples")
      .value(s.odometry_samples)
      .key("ego_motion_source")
      .value(s.ego_motion_source);
  j.key("objects").value(static_cast<uint64_t>(s.objects));
  const client::EgoMotionStatus& e = s.ego_motion;
  j.key("ego_motion").begin_object();
  j.key("updates").value(e.updates).key("odometry_updates").value(e.odometry_updates);
  j.key("refined_updates")
      .value(e.refined_updates)
      .key("estimated_updates")
      .value(e.estimated_updates);
  j.key("correction_m_p50")
      .value(e.correction_m_p50)
      .key("correction_m_p99")
      .value(e.correction_m_p99);
  j.key("correction_m_max").value(e.correction_m_max);
  j.key("correction_deg_p50")
      .value(e.correction_deg_p50)
      .key("correction_deg_p99")
      .value(e.correction_deg_p99);
  j.key("correction_deg_max").value(e.correction_deg_max);
  j.key("last_correction_m")
      .value(e.last_correction_m)
      .key("last_correction_deg")
      .value(e.last_correction_deg);
  j.end_object();
  j.end_object();
  return j.str();
}

int cmd_status(Client& c, bool json) {
  const auto r = c.status();
  if (!r) return fail("status", r.error());
  const auto& s = r.value();
  if (json) {
    std::cout << status_json(s) << "\n";
    return kExitOk;
  }
  std::printf("stereoflowd %s  up %.1f s  %s%s\n", s.version.c_str(), s.uptime_s,
              s.paused ? "PAUSED" : "running", s.recording ? "  RECORDING" : "");
  if (s.recording) std::printf("  recording to   %s\n", s.recording_dir.c_str());
  for (const auto& cam : s.cameras) {
    std::printf(
        "  camera %-5s  %-4s %-9s  %6.1f fps  frames %llu  drops source %llu queue %llu "
        "flow %llu  (%s)\n",
        cam.side.c_str(), cam.up ? "up" : "DOWN", cam.state.c_str(), cam.fps,
        static_cast<unsigned long long>(cam.frames),
        static_cast<unsigned long long>(cam.source_drops),
        static_cast<unsigned long long>(cam.queue_drops),
        static_cast<unsigned long long>(cam.flow_drops), cam.name.c_str());
  }
  std::printf("  pairs          %.1f /s  total %llu  skipped %llu  publish drops %llu\n",
              s.pairs_per_s, static_cast<unsigned long long>(s.pairs),
              static_cast<unsigned long long>(s.pairs_skipped),
              static_cast<unsigned long long>(s.publish_drops));
  if (s.pipeline == "depth_flow" || s.pipeline == "both") {
    std::printf(
        "  depth flow     %.1f /s  total %llu  queue drops %llu  objects %u  ego-motion %s  "
        "odometry %llu\n",
        s.depth_flow_per_s, static_cast<unsigned long long>(s.depth_flow_updates),
        static_cast<unsigned long long>(s.depth_flow_drops), s.objects, s.ego_motion_source.c_str(),
        static_cast<unsigned long long>(s.odometry_samples));
    std::printf("  capture->df    %s\n", latency_text(s.depth_flow_capture_to_publish).c_str());
    const client::EgoMotionStatus& e = s.ego_motion;
    std::printf(
        "  ego-motion     updates %llu  odometry %llu  refined %llu  estimated %llu  correction "
        "p50/p99/max %.2f/%.2f/%.2f mm  %.3f/%.3f/%.3f deg  last %.2f mm %.3f deg\n",
        static_cast<unsigned long long>(e.updates),
        static_cast<unsigned long long>(e.odometry_updates),
        static_cast<unsigned long long>(e.refined_updates),
        static_cast<unsigned long long>(e.estimated_updates), e.correction_m_p50 * 1e3,
        e.correction_m_p99 * 1e3, e.correction_m_max * 1e3, e.correction_deg_p50,
        e.correction_deg_p99, e.correction_deg_max, e.last_correction_m * 1e3,
        e.last_correction_deg);
  }
  std::printf("  pair skew      %s\n", latency_text(s.pair_skew).c_str());
  std::printf("  capture->pub   %s\n", latency_text(s.capture_to_publish).c_str());
  for (const auto& st : s.stages) {
    std::printf("  stage %-21s %s\n", st.name.c_str(), latency_text(st).c_str());
  }
  std::printf("  cpu            %.1f %%  rss %lld kB  heap in use %lld kB  held %lld kB\n",
              s.cpu_percent, static_cast<long long>(s.rss_kb),
              static_cast<long long>(s.heap_in_use_kb), static_cast<long long>(s.heap_held_kb));
  std::printf("  roi version %llu  params version %llu  control requests %llu (errors %llu)\n",
              static_cast<unsigned long long>(s.roi_version),
              static_cast<unsigned long long>(s.params_version),
              static_cast<unsigned long long>(s.control_requests),
              static_cast<unsigned long long>(s.control_errors));
  return kExitOk;
}

int cmd_latest(Client& c, bool json, bool points) {
  const auto r = c.latest(points || json);
  if (!r) return fail("latest", r.error());
  if (!r.value()) {
    if (json) {
      std::cout << "{\"available\":false}\n";
    } else {
      std::cout << "no flow frame published yet\n";
    }
    return kExitOk;
  }
  const auto& f = *r.value();
  if (json) {
    // Points travel only when asked for: a frame can hold thousands.
    std::cout << frame_json(f, points) << "\n";
    return kExitOk;
  }
  const auto& s = f.summary;
  std::printf("sequence %llu  t_left %lld ns  roi version %llu  frame %s\n",
              static_cast<unsigned long long>(f.header.sequence),
              static_cast<long long>(f.header.t_left_ns),
              static_cast<unsigned long long>(f.header.roi_version), f.header.frame_id.c_str());
  std::printf("flow %s  points %u (avg over %u)\n", s.flow ? "yes" : "no", s.n_points,
              s.n_points_avg);
  if (s.n_points_avg > 0) {
    std::printf("avg %s m  width %.4f m  length %.4f m  axis %s\n", format_vec3(s.avg).c_str(),
                s.width_m, s.length_m, format_vec3(s.principal_axis, 3).c_str());
  }
  if (s.opening_fitted && s.n_points_avg > 0) {
    std::printf("opening: avg - centre %s m  %s  height above rim %.4f m\n",
                format_vec3(s.avg_rel_opening).c_str(), s.inside_opening ? "inside" : "outside",
                s.avg_height_above_opening_m);
  } else if (s.opening_fitted) {
    std::printf("opening: fitted (no average flow position to relate)\n");
  }
  if (points) {
    for (const auto& p : f.points) std::printf("%.5f,%.5f,%.5f\n", p.x, p.y, p.z);
  }
  return kExitOk;
}

int cmd_set_roi(Client& c, const client::Roi& roi) {
  const auto r = c.set_roi(roi);
  if (!r) return fail("roi", r.error());
  std::printf("roi version %llu\n", static_cast<unsigned long long>(r.value()));
  return kExitOk;
}

int cmd_clear_roi(Client& c) {
  const auto r = c.clear_roi();
  if (!r) return fail("roi clear", r.error());
  std::printf("roi version %llu\n", static_cast<unsigned long long>(r.value()));
  return kExitOk;
}

namespace {
// Sends one 4x4 pose with `send`; `what` names the command in messages.
template <typename Send>
int send_pose(const char* what, const std::vector<double>& values, Send&& send) {
  if (values.size() != 16) {
    std::cerr << "stereoflowctl: " << what << ": expected 16 numbers (row-major 4x4), got "
              << values.size() << "\n";
    return kExitUsage;
  }
  client::Transform4d T;
  std::copy(values.begin(), values.end(), T.begin());
  const auto r = send(T);
  if (!r) return fail(what, r.error());
  std::printf("pose accepted; %u poses held\n", r.value());
  return kExitOk;
}
}  // namespace

int cmd_pose_set(Client& c, int64_t t_ns, const std::vector<double>& values) {
  return send_pose("pose set", values,
                   [&](const client::Transform4d& T) { return c.set_camera_pose(t_ns, T); });
}

int cmd_container_pose(Client& c, int64_t t_ns, const std::vector<double>& values) {
  return send_pose("container pose", values,
                   [&](const client::Transform4d& T) { return c.set_container_pose(t_ns, T); });
}

int cmd_container_set(Client& c, const client::SourceContainer& container) {
  const auto r = c.set_source_container(container);
  if (!r) return fail("container set", r.error());
  std::printf("container version %llu\n", static_cast<unsigned long long>(r.value()));
  return kExitOk;
}

int cmd_container_clear(Client& c) {
  const auto r = c.clear_source_container();
  if (!r) return fail("container clear", r.error());
  std::printf("container version %llu\n", static_cast<unsigned long long>(r.value()));
  return kExitOk;
}

int cmd_params_get(Client& c, const std::vector<std::string>& names, bool yaml) {
  const auto r = c.get_config();
  if (!r) return fail("params get", r.error());
  if (yaml) {
    std::cout << r->yaml;
    if (!r->yaml.empty() && r->yaml.back() != '\n') std::cout << "\n";
    return kExitOk;
  }
  int shown = 0;
  for (const auto& p : r->params) {
    if (!names.empty() && std::find(names.begin(), names.end(), p.name) == names.end()) continue;
    ++shown;
    std::printf("%-36s %12g %-6s [%g, %g]%s%s  %s\n", p.name.c_str(), p.value, p.unit.c_str(),
                p.min, p.max, p.integer ? " integer" : "", p.live ? "" : " (restart)",
                p.description.c_str());
  }
  if (!names.empty() && shown < static_cast<int>(names.size())) {
    std::cerr << "stereoflowctl: params get: unknown parameter name(s)\n";
    return kExitFailed;
  }
  std::printf("params version %llu\n", static_cast<unsigned long long>(r->params_version));
  return kExitOk;
}

int cmd_params_set(Client& c, const std::vector<std::string>& assignments) {
  std::vector<std::pair<std::string, double>> params;
  for (const auto& a : assignments) {
    std::pair<std::string, double> p;
    if (!parse_param(a, p)) {
      std::cerr << "stereoflowctl: params set: \"" << a << "\" is not key=number\n";
      return kExitUsage;
    }
    params.push_back(p);
  }
  const auto r = c.set_params(params);
  if (!r) return fail("params set", r.error());
  for (const auto& p : r->params) std::printf("%s = %g\n", p.name.c_str(), p.value);
  std::printf("params version %llu\n", static_cast<unsigned long long>(r->params_version));
  return kExitOk;
}

int cmd_pause(Client& c, bool pause) {
  const auto r = pause ? c.pause() : c.resume();
  if (!r) return fail(pause ? "pause" : "resume", r.error());
  std::printf("%s\n", r.value() ? "paused" : "running");
  return kExitOk;
}

int cmd_record(Client& c, const std::string& dir, double seconds, const std::string& format,
               double max_seconds, uint64_t max_bytes) {
  const auto start = c.start_recording(dir, format, max_seconds, max_bytes);
  if (!start) return fail("record", start.error());
  std::printf("recording to %s\n", start->dir.c_str());
  std::fflush(stdout);
  install_interrupt_handler();
  wait_or_interrupted(seconds);
  const auto stop = c.stop_recording();
  if (!stop) return fail("record (stop)", stop.error());
  std::printf("recorded %llu pairs (%llu dropped) into %s\n",
              static_cast<unsigned long long>(stop->pairs_written),
              static_cast<unsigned long long>(stop->pairs_dropped),
              stop->dir.empty() ? start->dir.c_str() : stop->dir.c_str());
  return kExitOk;
}

namespace {
// Creates `path` with `mode` (never an existing file) holding `text`; false with `err` set.
bool write_new_file(const std::string& path, const std::string& text, mode_t mode,
                    std::string& err) {
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, mode);
  if (fd < 0) {
    err = path + ": " + std::strerror(errno);
    return false;
  }
  const bool ok = ::write(fd, text.data(), text.size()) == static_cast<ssize_t>(text.size());
  if (::close(fd) != 0 || !ok) {
    err = path + ": write failed";
    return false;
  }
  return true;
}
}  // namespace

int cmd_keygen(const std::string& base) {
  char pub[41] = {}, secret[41] = {};
  if (!zmq_has("curve") || zmq_curve_keypair(pub, secret) != 0) {
    std::cerr << "stereoflowctl: keygen: this libzmq is built without CURVE (libsodium)\n";
    return kExitFailed;
  }
  const std::string pub_file = base + ".pub", secret_file = base + ".secret";
  std::string err;
  // The secret first: a public key without its secret is useless, the reverse is recoverable.
  if (!write_new_file(
          secret_file,
          "# stereoflow CURVE secret key: keep it private\n" + std::string(secret) + "\n", 0600,
          err) ||
      !write_new_file(pub_file, "# stereoflow CURVE public key\n" + std::string(pub) + "\n", 0644,
                      err)) {
    std::cerr << "stereoflowctl: keygen: " << err << "\n";
    return kExitFailed;
  }
  std::printf("wrote %s (public, %s) and %s (secret)\n", pub_file.c_str(), pub,
              secret_file.c_str());
  return kExitOk;
}

int cmd_fit_opening(Client& c, const client::OpeningRequest& request) {
  const auto r = c.fit_opening(request);
  if (!r) return fail("fit-opening", r.error());
  const client::OpeningResult& f = r.value();
  std::printf("%s  centre (%.4f, %.4f, %.4f) m  axis (%.3f, %.3f, %.3f)  scale %.3f\n",
              f.fitted ? "fitted" : "NOT fitted", f.centre.x, f.centre.y, f.centre.z, f.axis.x,
              f.axis.y, f.axis.z, f.scale);
  std::printf("quality %.3f  matched %.0f%% / %.0f%%  %u evaluations  %.0f ms\n", f.quality,
              100 * f.matched_left, 100 * f.matched_right, f.evaluations, f.fit_ms);
  std::printf(
      "margin %.3f (%u candidate poses)  stereo support %.0f%%  wall %.1f mm  %u pair(s), spread "
      "%.2f mm / %.2f deg\n",
      f.margin, f.modes, 100 * f.stereo_support, 1000 * f.wall_m, f.pairs, 1000 * f.spread_centre_m,
      f.spread_axis_deg);
  if (!f.fitted) {
    std::printf("reason: %s\n", f.reason.c_str());
    return 1;
  }
  return kExitOk;
}

}  // namespace stereoflow::ctl
