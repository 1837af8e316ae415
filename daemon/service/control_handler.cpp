#include "daemon/service/control_handler.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <ctime>
#include <filesystem>
#include <memory>

#include "daemon/core/opening_fit.hpp"
#include "daemon/core/opening_fit_series.hpp"

#include "daemon/capture/start_clock.hpp"
#include "daemon/core/input_error.hpp"
#include "daemon/service/depth_flow_convert.hpp"
#include "daemon/service/log.hpp"
#include "daemon/service/proto_convert.hpp"
#include "daemon/service/stats.hpp"

namespace stereoflow {
namespace {

namespace fs = std::filesystem;
using Code = v1::Error::Code;

void set_error(v1::Reply& reply, Code code, const std::string& field, const std::string& message) {
  v1::Error* e = reply.mutable_error();
  e->set_code(code);
  e->set_field(field);
  e->set_message(field.empty() ? message : field + ": " + message);
}

void fill_param_info(const Tunable& t, const LiveParams& p, v1::ParamInfo* out) {
  out->set_name(t.name);
  out->set_value(t.get(p));
  out->set_min(t.min);
  out->set_max(t.max);
  out->set_unit(t.unit);
  out->set_integer(t.integer);
  out->set_live(t.live);
  out->set_description(t.description);
}

}  // namespace

std::string recording_dir_for(const std::string& requested, const std::string& root) {
  const fs::path base = fs::path(root).lexically_normal();
  fs::path rel;
  if (requested.empty()) {
    char name[64];
    const std::time_t now = std::time(nullptr);
    std::tm tm{};
    gmtime_r(&now, &tm);
    std::strftime(name, sizeof name, "rec-%Y%m%d-%H%M%S", &tm);
    rel = name;
  } else {
    if (requested.size() > 1024 || requested.find('\0') != std::string::npos)
      throw RequestError(Code::Error_Code_INVALID_ARGUMENT, "start_recording.dir",
                         "not a usable path");
    fs::path p(requested);
    if (p.is_absolute()) {
      const fs::path n = p.lexically_normal();
      const fs::path r = n.lexically_relative(base);
      if (r.empty() || *r.begin() == "..")
        throw RequestError(Code::Error_Code_OUT_OF_RANGE, "start_recording.dir",
                           "must be inside the recordings directory " + base.string());
      rel = r;
    } else {
      rel = p.lexically_normal();
    }
    for (const auto& part : rel) {
      if (part == "..")
        throw RequestError(Code::Error_Code_OUT_OF_RANGE, "start_recording.dir",
                           "must not leave the recordings directory (no '..')");
    }
    if (rel.empty() || rel == ".")
      throw RequestError(Code::Error_Code_INVALID_ARGUMENT, "start_recording.dir",
                         "names no directory");
  }
  return (base / rel).string();
}

void ControlHandler::handle(const void* data, size_t size, std::string& reply_bytes) {
  v1::Reply reply;
  v1::Request request;
  state_.control_requests.fetch_add(1, std::memory_order_relaxed);
  if (size > kMaxRequestBytes) {
    set_error(reply, Code::Error_Code_DECODE, "",
              "request of " + std::to_string(size) + " bytes, at most " +
                  std::to_string(kMaxRequestBytes));
  } else if (!request.ParseFromArray(data, static_cast<int>(size))) {
    set_error(reply, Code::Error_Code_DECODE, "", "the bytes are not a stereoflow.v1.Request");
  } else {
    reply.set_request_id(request.request_id());
    dispatch(request, reply);
  }
  if (reply.has_error()) state_.control_errors.fetch_add(1, std::memory_order_relaxed);
  reply.SerializeToString(&reply_bytes);
}

void ControlHandler::handle(const v1::Request& request, v1::Reply& reply) {
  state_.control_requests.fetch_add(1, std::memory_order_relaxed);
  reply.Clear();
  reply.set_request_id(request.request_id());
  dispatch(request, reply);
  if (reply.has_error()) state_.control_errors.fetch_add(1, std::memory_order_relaxed);
}

void ControlHandler::dispatch(const v1::Request& req, v1::Reply& reply) {
  try {
    switch (req.kind_case()) {
      case v1::Request::kGetStatus:
        state_.status(*reply.mutable_status());
        break;
      case v1::Request::kGetLatestFlow:
        latest_flow(req.get_latest_flow(), reply);
        break;
      case v1::Request::kSetRoi:
        set_roi(req.set_roi(), reply);
        break;
      case v1::Request::kClearRoi: {
        const uint64_t v = state_.clear_roi();
        reply.mutable_clear_roi()->set_roi_version(v);
        logf(LogLevel::kInfo, "control: ROI cleared, back to the configured one (version %llu)",
             static_cast<unsigned long long>(v));
        break;
      }
      case v1::Request::kSetCameraPose:
        set_camera_pose(req.set_camera_pose(), reply);
        break;
      case v1::Request::kSetSourceContainer: {
        auto c = std::make_shared<const SourceContainerModel>(
            source_container_from_proto(req.set_source_container(), "set_source_container"));
        reply.mutable_set_source_container()->set_container_version(
            state_.set_source_container(std::move(c)));
        log_line(LogLevel::kInfo, "control: source container set");
        break;
      }
      case v1::Request::kClearSourceContainer:
        reply.mutable_clear_source_container()->set_container_version(
            state_.set_source_container(nullptr));
        log_line(LogLevel::kInfo, "control: source container cleared");
        break;
      case v1::Request::kSetContainerPose:
        set_container_pose(req.set_container_pose(), reply);
        break;
      case v1::Request::kGetConfig:
        get_config(reply);
        break;
      case v1::Request::kSetParams:
        set_params(req.set_params(), reply);
        break;
      case v1::Request::kPause:
        if (!state_.paused.exchange(true)) log_line(LogLevel::kInfo, "control: paused");
        reply.mutable_pause()->set_paused(true);
        break;
      case v1::Request::kResume:
        if (state_.paused.exchange(false)) log_line(LogLevel::kInfo, "control: resumed");
        reply.mutable_resume()->set_paused(false);
        break;
      case v1::Request::kStartRecording:
        start_recording(req.start_recording(), reply);
        break;
      case v1::Request::kStopRecording:
        stop_recording(reply);
        break;
      case v1::Request::kGetSnapshot:
        get_snapshot(reply);
        break;
      case v1::Request::kFitOpening:
        fit_opening(req.fit_opening(), reply);
        break;
      case v1::Request::kStreamOdometry:
        stream_odometry(req.stream_odometry(), reply);
        break;
      case v1::Request::kGetLatestDepthFlow:
        latest_depth_flow(req.get_latest_depth_flow(), reply);
        break;
      case v1::Request::KIND_NOT_SET:
      default:
        throw RequestError(Code::Error_Code_UNKNOWN_REQUEST, "",
                           req.GetReflection()->GetUnknownFields(req).empty()
                               ? "the request names no kind"
                               : "unknown request kind (a newer client?)");
    }
  } catch (const RequestError& e) {
    reply.clear_result();
    set_error(reply, e.code(), e.field(), e.message());
  } catch (const std::exception& e) {
    // A failure of ours, not of the request: answer it and keep serving.
    reply.clear_result();
    set_error(reply, Code::Error_Code_INTERNAL, "", e.what());
    logf(LogLevel::kError, "control: request kind %d failed: %s", static_cast<int>(req.kind_case()),
         printable(e.what()).c_str());
  }
}

void ControlHandler::latest_flow(const v1::GetLatestFlow& m, v1::Reply& reply) {
  v1::LatestFlow* out = reply.mutable_latest_flow();
  std::string bytes;
  if (state_.latest_flow(bytes) && out->mutable_frame()->ParseFromString(bytes)) {
    out->set_available(true);
    // Without points the cloud says so: count is always the number of points in data
    // (summary.n_points still tells how many there were), as with api.publish_points off.
    if (!m.include_points()) {
      out->mutable_frame()->mutable_points()->clear_data();
      out->mutable_frame()->mutable_points()->set_count(0);
    }
  } else {
    out->set_available(false);
    out->clear_frame();
  }
}

void ControlHandler::set_roi(const v1::SetRoi& m, v1::Reply& reply) {
  Roi roi = roi_from_proto(m, "set_roi");
  const uint64_t v = state_.set_roi(std::move(roi));
  reply.mutable_set_roi()->set_roi_version(v);
  logf(LogLevel::kInfo, "control: ROI version %llu (%d cones, %d boxes, %d exclusions)",
       static_cast<unsigned long long>(v), m.cones_size(), m.boxes_size(), m.exclusions_size());
}

void ControlHandler::set_camera_pose(const v1::SetCameraPose& m, v1::Reply& reply) {
  if (m.t_ns() < 0)
    throw RequestError(Code::Error_Code_OUT_OF_RANGE, "set_camera_pose.t_ns",
                       "must be >= 0 (0 = now)");
  check_not_far_ahead(m.t_ns(), monotonic_now_ns(), "set_camera_pose.t_ns");
  const cv::Matx44d T = pose_from_proto(m.t_world_camera(), "set_camera_pose.t_world_camera");
  reply.mutable_set_camera_pose()->set_poses_held(
      static_cast<uint32_t>(state_.add_pose(m.t_ns(), T)));
}

void ControlHandler::set_container_pose(const v1::SetContainerPose& m, v1::Reply& reply) {
  if (m.t_ns() < 0)
    throw RequestError(Code::Error_Code_OUT_OF_RANGE, "set_container_pose.t_ns",
                       "must be >= 0 (0 = now)");
  const cv::Matx44d T =
      pose_from_proto(m.t_world_container(), "set_container_pose.t_world_container");
  reply.mutable_set_container_pose()->set_poses_held(
      static_cast<uint32_t>(state_.add_container_pose(m.t_ns(), T)));
}

void ControlHandler::stop_recording(v1::Reply& reply) {
  // Also collects a recording that stopped by itself (once).
  const Recorder::Stats s = state_.recorder().stop();
  if (s.dir.empty())
    throw RequestError(Code::Error_Code_FAILED_PRECONDITION, "stop_recording", "not recording");
  v1::RecordingReply* out = reply.mutable_stop_recording();
  out->set_recording(false);
  out->set_dir(s.dir.string());
  out->set_pairs_written(s.written);
  out->set_pairs_dropped(s.dropped);
  out->set_bytes(s.bytes);
  out->set_stopped(s.stopped);
  logf(LogLevel::kInfo, "control: recording stopped: %s, %llu pairs (%llu dropped)",
       printable(s.dir.string()).c_str(), static_cast<unsigned long long>(s.written),
       static_cast<unsigned long long>(s.dropped));
  if (!s.error.empty()) throw RequestError(Code::Error_Code_INTERNAL, "stop_recording", s.error);
}

void ControlHandler::get_snapshot(v1::Reply& reply) {
  if (state_.paused.load())
    throw RequestError(Code::Error_Code_FAILED_PRECONDITION, "get_snapshot",
                       "the daemon is paused");
  v1::SnapshotReply* snap = reply.mutable_snapshot();
  if (!state_.request_snapshot(*snap, state_.config().service.snapshot_timeout_s))
    throw RequestError(Code::Error_Code_UNAVAILABLE, "get_snapshot",
                       "no pair was processed within service.snapshot_timeout_s");
  // With both pipelines the pouring stage delivered it: add the latest depth-flow result.
  std::string df, objects, avoidance;
  if (!snap->has_depth_flow() && state_.latest_depth_flow(df, objects, avoidance)) {
    snap->mutable_depth_flow()->ParseFromString(df);
    snap->mutable_objects()->ParseFromString(objects);
  }
}

void ControlHandler::stream_odometry(const v1::StreamOdometry& m, v1::Reply& reply) {
  if (!runs_depth_flow(state_.config().service.pipeline))
    throw RequestError(Code::Error_Code_FAILED_PRECONDITION, "stream_odometry",
                       "the depth-flow pipeline is not running (service.pipeline is pouring)");
  const std::vector<OdometryInput> samples =
      odometry_from_proto(m, state_.odometry_last_t_ns(), monotonic_now_ns());
  v1::OdometryReply* out = reply.mutable_stream_odometry();
  out->set_accepted(static_cast<uint32_t>(samples.size()));
  out->set_samples_total(state_.add_odometry(samples));
  out->set_last_t_ns(samples.back().t_ns);
}

void ControlHandler::latest_depth_flow(const v1::GetLatestDepthFlow& m, v1::Reply& reply) {
  v1::LatestDepthFlow* out = reply.mutable_latest_depth_flow();
  std::string df, objects, avoidance;
  if (state_.latest_depth_flow(df, objects, avoidance) &&
      out->mutable_depth_flow()->ParseFromString(df) &&
      out->mutable_objects()->ParseFromString(objects) &&
      out->mutable_avoidance()->ParseFromString(avoidance)) {
    out->set_available(true);
    if (!m.include_grid()) out->mutable_depth_flow()->mutable_grid()->clear_data();
  } else {
    out->Clear();
    out->set_available(false);
  }
}

void ControlHandler::get_config(v1::Reply& reply) {
  v1::ConfigReply* out = reply.mutable_config();
  const LiveParams p = state_.params();
  DaemonConfig c = state_.config();
  c.pipeline = p.pipeline;
  c.service.status_period_s = p.status_period_s;
  c.roi = state_.roi();
  out->set_yaml(daemon_config_yaml(c));
  for (const Tunable& t : tunables()) fill_param_info(t, p, out->add_params());
  out->set_params_version(state_.params_version());
}

void ControlHandler::set_params(const v1::SetParams& m, v1::Reply& reply) {
  if (m.params_size() == 0)
    throw RequestError(Code::Error_Code_INVALID_ARGUMENT, "set_params.params",
                       "names no parameter");
  if (m.params_size() > kMaxSetParams)
    throw RequestError(Code::Error_Code_OUT_OF_RANGE, "set_params.params",
                       "at most " + std::to_string(kMaxSetParams) + " entries, got " +
                           std::to_string(m.params_size()));
  LiveParams p = state_.params();
  std::vector<const Tunable*> changed;
  for (int i = 0; i < m.params_size(); ++i) {
    const v1::ParamValue& pv = m.params(i);
    const std::string field = "set_params.params[" + std::to_string(i) + "]";
    std::string suggestion;
    const Tunable* t = find_tunable(pv.name(), &suggestion);
    if (!t)
      throw RequestError(Code::Error_Code_NOT_FOUND, field + ".name",
                         "unknown parameter '" + pv.name() + "'" +
                             (suggestion.empty() ? "" : " (did you mean '" + suggestion + "'?)"));
    const double v = pv.value();
    const TunableCheck check = check_tunable_value(*t, v);
    switch (check.kind) {
      case TunableProblem::kNone:
        break;
      case TunableProblem::kNotFinite:
      case TunableProblem::kNotInteger:
        throw RequestError(Code::Error_Code_INVALID_ARGUMENT, field + ".value", check.message);
      case TunableProblem::kOutOfRange:
        throw RequestError(Code::Error_Code_OUT_OF_RANGE, field + ".value", check.message);
      case TunableProblem::kNotLive:
        throw RequestError(Code::Error_Code_FAILED_PRECONDITION, field + ".name", check.message);
    }
    if (std::find(changed.begin(), changed.end(), t) != changed.end())
      throw RequestError(Code::Error_Code_INVALID_ARGUMENT, field + ".name",
                         std::string("'") + t->name + "' is named twice");
    t->set(p, v);
    changed.push_back(t);
  }
  const std::string err = validate_live_params(p, state_.rectifier());
  if (!err.empty()) throw RequestError(Code::Error_Code_OUT_OF_RANGE, "set_params", err);
  state_.set_params(p);
  v1::ParamsReply* out = reply.mutable_set_params();
  for (const Tunable* t : changed) fill_param_info(*t, p, out->add_params());
  out->set_params_version(state_.params_version());
  logf(LogLevel::kInfo, "control: %d parameter(s) changed (params version %llu)", m.params_size(),
       static_cast<unsigned long long>(state_.params_version()));
}

void ControlHandler::start_recording(const v1::StartRecording& m, v1::Reply& reply) {
  if (state_.recorder().active())
    throw RequestError(Code::Error_Code_FAILED_PRECONDITION, "start_recording",
                       "already recording");
  std::string ext =
      m.image_format().empty() ? state_.config().service.recording_format : m.image_format();
  if (ext != "png" && ext != "jpg")
    throw RequestError(Code::Error_Code_INVALID_ARGUMENT, "start_recording.image_format",
                       "expected png or jpg, got '" + m.image_format() + "'");
  const std::string dir = recording_dir_for(m.dir(), state_.config().service.recordings_dir);
  std::error_code ec;
  if (fs::exists(dir, ec))
    throw RequestError(Code::Error_Code_FAILED_PRECONDITION, "start_recording.dir",
                       "already exists: " + dir);
  // The request's limits may only tighten the configuration's (0: the configuration's).
  const ServiceParams& sp = state_.config().service;
  Recorder::Limits limits;
  limits.min_free_bytes = static_cast<uint64_t>(sp.recording_min_free_bytes);
  limits.max_seconds = sp.recording_max_seconds;
  if (!std::isfinite(m.max_seconds()) || m.max_seconds() < 0)
    throw RequestError(Code::Error_Code_INVALID_ARGUMENT, "start_recording.max_seconds",
                       "must be finite and >= 0");
  if (m.max_seconds() > 0) {
    if (limits.max_seconds > 0 && m.max_seconds() > limits.max_seconds)
      throw RequestError(
          Code::Error_Code_OUT_OF_RANGE, "start_recording.max_seconds",
          "at most service.recording_max_seconds (" + std::to_string(limits.max_seconds) + " s)");
    limits.max_seconds = m.max_seconds();
  }
  limits.max_bytes = static_cast<uint64_t>(sp.recording_max_bytes);
  if (m.max_bytes() > 0) {
    if (limits.max_bytes > 0 && m.max_bytes() > limits.max_bytes)
      throw RequestError(
          Code::Error_Code_OUT_OF_RANGE, "start_recording.max_bytes",
          "at most service.recording_max_bytes (" + std::to_string(limits.max_bytes) + ")");
    limits.max_bytes = m.max_bytes();
  }
  StereoCalibration calib = state_.rectifier().calibration();
  try {
    state_.recorder().start(dir, calib, ext, state_.config_text(), limits);
  } catch (const Recorder::NoSpace& e) {
    throw RequestError(Code::Error_Code_FAILED_PRECONDITION, "start_recording.dir", e.what());
  } catch (const InputError& e) {
    throw RequestError(Code::Error_Code_INTERNAL, "start_recording.dir", e.what());
  }
  v1::RecordingReply* out = reply.mutable_start_recording();
  out->set_recording(true);
  out->set_dir(dir);
  logf(LogLevel::kInfo, "control: recording to %s", printable(dir).c_str());
}

// ---- opening fit: fits on the next processed pair (the snapshot hand-over) ----
void ControlHandler::fit_opening(const v1::FitOpening& m, v1::Reply& reply) {
  const std::string f = "fit_opening";
  auto finite = [&](double v, const std::string& field) {
    if (!std::isfinite(v))
      throw RequestError(Code::Error_Code_INVALID_ARGUMENT, f + "." + field, "must be finite");
    return v;
  };
  auto shape = std::make_shared<ServiceState::Opening>();
  if (m.polyline_size() > 0) {
    if (m.polyline_size() % 3 != 0 || m.polyline_size() < 9 || m.polyline_size() > 3 * 4096)
      throw RequestError(Code::Error_Code_INVALID_ARGUMENT, f + ".polyline",
                         "expected 3..4096 points as x,y,z triplets, got " +
                             std::to_string(m.polyline_size()) + " values");
    for (int i = 0; i < m.polyline_size(); i += 3)
      shape->shape.polyline_m.emplace_back(finite(m.polyline(i), "polyline"),
                                           finite(m.polyline(i + 1), "polyline"),
                                           finite(m.polyline(i + 2), "polyline"));
    shape->shape.axisymmetric = m.axisymmetric();
  } else {
    const double r = finite(m.circle_radius_m(), "circle_radius_m");
    if (!(r > 0 && r < 10))
      throw RequestError(Code::Error_Code_OUT_OF_RANGE, f + ".circle_radius_m",
                         "must be in (0, 10) m when polyline is empty");
    shape->shape = OpeningShape::circle(r);
  }
  const cv::Matx44d T0 = pose_from_proto(m.t_world_container(), f + ".t_world_container");
  OpeningBounds b;
  if (m.bound_translation_m() != 0)
    b.translation_m = finite(m.bound_translation_m(), "bound_translation_m");
  if (m.bound_rotation_rad() != 0)
    b.rotation_rad = finite(m.bound_rotation_rad(), "bound_rotation_rad");
  if (m.bound_scale() != 0) b.scale = std::max(0.0, finite(m.bound_scale(), "bound_scale"));
  if (!(b.translation_m > 0 && b.translation_m <= 1.0))
    throw RequestError(Code::Error_Code_OUT_OF_RANGE, f + ".bound_translation_m",
                       "must be in (0, 1] m");
  if (!(b.rotation_rad > 0 && b.rotation_rad <= CV_PI))
    throw RequestError(Code::Error_Code_OUT_OF_RANGE, f + ".bound_rotation_rad",
                       "must be in (0, pi] rad");
  if (!(b.scale < 0.9))
    throw RequestError(Code::Error_Code_OUT_OF_RANGE, f + ".bound_scale", "must be < 0.9");
  shape->shape.wall_m = finite(m.wall_m(), "wall_m");
  if (!(shape->shape.wall_m >= 0 && shape->shape.wall_m < 0.05))
    throw RequestError(Code::Error_Code_OUT_OF_RANGE, f + ".wall_m", "must be in [0, 0.05) m");
  const uint32_t pairs = std::max<uint32_t>(1, m.pairs());
  if (pairs > 10)
    throw RequestError(Code::Error_Code_OUT_OF_RANGE, f + ".pairs", "must be at most 10");
  if (state_.paused.load())
    throw RequestError(Code::Error_Code_FAILED_PRECONDITION, f, "the daemon is paused");
  std::vector<OpeningFit> fits;
  double ms = 0;
  // Several pairs (FitOpening.pairs): each fitted, then combined with their spread.
  for (uint32_t pair = 0; pair < pairs; ++pair) {
    v1::SnapshotReply snap;
    if (!state_.request_snapshot(snap, state_.config().service.snapshot_timeout_s))
      throw RequestError(Code::Error_Code_UNAVAILABLE, f,
                         "no pair was processed within service.snapshot_timeout_s");
    auto as_mat = [&](const v1::Image& im) {
      if (im.encoding() != "mono8" ||
          im.data().size() != static_cast<size_t>(im.width()) * im.height() || im.width() == 0)
        throw RequestError(Code::Error_Code_INTERNAL, f,
                           "the snapshot has no rectified gray images");
      return cv::Mat(static_cast<int>(im.height()), static_cast<int>(im.width()), CV_8UC1,
                     const_cast<char*>(im.data().data()));
    };
    if (snap.p1_size() != 12 || snap.p2_size() != 12 || snap.t_rectified_world_size() != 16)
      throw RequestError(Code::Error_Code_INTERNAL, f, "the snapshot lacks the rectified geometry");
    cv::Matx34d P1, P2;
    cv::Matx44d T_rect_world;
    for (int i = 0; i < 12; ++i) P1.val[i] = snap.p1(i), P2.val[i] = snap.p2(i);
    for (int i = 0; i < 16; ++i) T_rect_world.val[i] = snap.t_rectified_world(i);
    // The snapshot's "camera" is the rectified left frame: R1 = I, T_world_camera =
    // T_rect_world^-1.
    OpeningFitter fitter(P1, P2, cv::Matx33d::eye(), T_rect_world.inv(), OpeningFitter::Params{});
    const auto t0 = std::chrono::steady_clock::now();
    try {
      fitter.set_images(as_mat(snap.left()), as_mat(snap.right()));
      fits.push_back(fitter.fit(shape->shape, T0, b));
    } catch (const InputError& e) {
      throw RequestError(Code::Error_Code_INVALID_ARGUMENT, f, e.what());
    }
    ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  }
  shape->fit = fits.size() == 1 ? fits.front() : combine_opening_fits(fits);
  const OpeningFit& fit = shape->fit;
  v1::FitOpeningReply* out = reply.mutable_fit_opening();
  out->set_fitted(fit.fitted);
  out->set_reason(fit.reason);
  matx_to_proto(fit.T_world_container, *out->mutable_t_world_container());
  auto vec = [](const cv::Vec3d& v, v1::Vec3* o) {
    o->set_x(v[0]);
    o->set_y(v[1]);
    o->set_z(v[2]);
  };
  vec(fit.centre_m, out->mutable_centre());
  vec(fit.axis, out->mutable_axis());
  out->set_scale(fit.scale);
  out->set_quality(fit.quality);
  out->set_matched_left(fit.matched_left);
  out->set_matched_right(fit.matched_right);
  out->set_evaluations(static_cast<uint32_t>(fit.evaluations));
  out->set_fit_ms(ms);
  out->set_margin(fit.margin);
  vec(fit.competitor_centre_m, out->mutable_competitor());
  out->set_stereo_support(fit.stereo_support);
  out->set_wall_m(fit.wall_m);
  out->set_pairs(static_cast<uint32_t>(fit.pairs));
  out->set_spread_centre_m(fit.spread_centre_m);
  out->set_spread_axis_deg(fit.spread_axis_deg);
  out->set_modes(static_cast<uint32_t>(fit.modes));
  if (fit.fitted) state_.set_opening(std::move(shape));
  logf(LogLevel::kInfo,
       "control: opening %s: centre (%.4f, %.4f, %.4f) m, quality %.2f, margin %.3f, %d pair(s), "
       "%.0f ms%s%s",
       fit.fitted ? "fitted" : "NOT fitted", fit.centre_m[0], fit.centre_m[1], fit.centre_m[2],
       fit.quality, fit.margin, fit.pairs, ms, fit.fitted ? "" : ": ", fit.reason.c_str());
}

}  // namespace stereoflow
