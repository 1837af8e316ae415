#include "daemon/service/daemon_config.hpp"

#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>

#include <yaml-cpp/yaml.h>

#include "daemon/core/input_error.hpp"
#include "daemon/io/path_check.hpp"
#include "daemon/io/pipeline_config.hpp"
#include "daemon/io/yaml_util.hpp"
#include "daemon/service/curve_security.hpp"
#include "daemon/service/log.hpp"
#include "daemon/sim/pouring_scene.hpp"
#include "daemon/sim/walking_scene.hpp"

namespace stereoflow {

const char* pipeline_mode_name(PipelineMode m) {
  switch (m) {
    case PipelineMode::kDepthFlow:
      return "depth_flow";
    case PipelineMode::kBoth:
      return "both";
    case PipelineMode::kPouring:
      break;
  }
  return "pouring";
}

namespace {

std::string join_errors(const std::vector<std::string>& errors) {
  std::string s;
  for (const auto& e : errors) s += (s.empty() ? "" : "\n") + e;
  return s;
}

/// Runs one parse step and records its error instead of stopping at the first one.
class Collector {
 public:
  void operator()(const std::function<void()>& step) {
    try {
      step();
    } catch (const InputError& e) {
      errors.push_back(e.what());
    } catch (const YAML::Exception& e) {
      errors.push_back(e.what());
    } catch (const std::exception& e) {  // e.g. std::filesystem_error: an error, never an abort
      errors.push_back(e.what());
    }
  }
  std::vector<std::string> errors;
};

bool is_endpoint(const std::string& e) {
  return (e.rfind("tcp://", 0) == 0 && e.size() > 6) || (e.rfind("ipc://", 0) == 0 && e.size() > 6);
}

// The shortest reopen delay: 0 would retry a missing camera in a tight loop (100 % of a core).
constexpr double kMinReconnectS = 0.05;

void parse_camera(const YAML::Node& n, const std::string& file, const std::string& path,
                  SourceConfig& c, Collector& col) {
  if (!n) return;
  if (!n.IsMap()) {
    col([&] { throw InputError(yaml_where(file, n, path), "expected a map of keys"); });
    return;
  }
  col([&] {
    yaml_reject_unknown(
        n,
        {"source", "device", "width", "height", "fps", "pixel_format", "buffer_count", "controls",
         "stall_timeout_s", "reconnect_min_s", "reconnect_max_s", "sequence_dir", "realtime",
         "loop", "timestamps", "scenario", "seed", "slow_motion", "right_offset_ms"},
        file, path);
  });
  col([&] {
    std::string kind = "synthetic";
    yaml_read(n, "source", kind, file, path);
    c.kind =
        parse_source_kind(kind, yaml_where(file, n["source"] ? n["source"] : n, path + ".source"));
  });
  col([&] { yaml_read(n, "device", c.device, file, path); });
  col([&] { yaml_read(n, "width", c.width, file, path, 16, 8192); });
  col([&] { yaml_read(n, "height", c.height, file, path, 16, 8192); });
  col([&] { yaml_read(n, "fps", c.fps, file, path, 0.1, 1000.0); });
  col([&] {
    yaml_read(n, "pixel_format", c.pixel_format, file, path);
    if (c.pixel_format != "auto" && c.pixel_format != "MJPG" && c.pixel_format != "YUYV" &&
        c.pixel_format != "GREY")
      throw InputError(yaml_where(file, n["pixel_format"], path + ".pixel_format"),
                       "expected auto, MJPG, YUYV or GREY, got '" + c.pixel_format + "'");
  });
  col([&] { yaml_read(n, "buffer_count", c.buffer_count, file, path, 2, 32); });
  col([&] {
    const YAML::Node ctl = n["controls"];
    if (!ctl) return;
    if (!ctl.IsMap())
      throw InputError(yaml_where(file, ctl, path + ".controls"),
                       "expected a map of control: value");
    for (const auto& kv : ctl) {
      const std::string key = kv.first.as<std::string>();
      if (!kv.second.IsScalar())
        throw InputError(yaml_where(file, kv.second, path + ".controls." + key),
                         "expected an integer, true/false or a menu item name");
      c.controls[key] = kv.second.Scalar();
    }
  });
  col([&] { yaml_read(n, "stall_timeout_s", c.stall_timeout_s, file, path, 0.01, 60.0); });
  col([&] {
    yaml_read(n, "reconnect_min_s", c.reconnect_min_s, file, path, kMinReconnectS, 600.0);
  });
  col([&] {
    yaml_read(n, "reconnect_max_s", c.reconnect_max_s, file, path, kMinReconnectS, 600.0);
  });
  col([&] {
    std::string dir;
    yaml_read(n, "sequence_dir", dir, file, path);
    if (!dir.empty()) c.sequence_dir = dir;
  });
  col([&] { yaml_read(n, "realtime", c.realtime, file, path); });
  col([&] { yaml_read(n, "loop", c.loop, file, path); });
  col([&] {
    if (!n["timestamps"]) return;
    std::string t;
    yaml_read(n, "timestamps", t, file, path);
    c.replay_timestamps =
        parse_replay_timestamps(t, yaml_where(file, n["timestamps"], path + ".timestamps"));
  });
  col([&] { yaml_read(n, "scenario", c.scenario, file, path); });
  col([&] {
    int seed = static_cast<int>(c.seed);
    yaml_read(n, "seed", seed, file, path, 0, 2147483647L);
    c.seed = static_cast<uint64_t>(seed);
  });
  col([&] { yaml_read(n, "slow_motion", c.slow_motion, file, path, 1.0, 100.0); });
  col([&] { yaml_read(n, "right_offset_ms", c.right_offset_ms, file, path, -1.0, 16.6); });
}

// A synthetic camera without a scenario shows the walking-people scene when only the
// depth-flow pipeline runs (the pouring scene has a fixed camera and no people). The walking
// scene is ray cast: unless width, height or fps are given it renders 320x240 at 10 frames/s,
// which two capture threads sustain beside the depth-flow stage on two cores.
void synthetic_defaults(const YAML::Node& n, PipelineMode mode, SourceConfig& c) {
  if (c.kind != SourceKind::kSynthetic) return;
  const bool given = n && n.IsMap() && n["scenario"];
  if (!given && mode == PipelineMode::kDepthFlow) c.scenario = "walking";
  if (!is_walking_scenario(c.scenario)) return;
  const bool map = n && n.IsMap();
  if (!map || !n["width"]) c.width = 320;
  if (!map || !n["height"]) c.height = 240;
  if (!map || !n["fps"]) c.fps = 10.0;
}

// What each source kind needs, checked after both cameras are parsed.
void check_camera(const YAML::Node& n, const std::string& file, const std::string& path,
                  const SourceConfig& c, Collector& col) {
  const YAML::Node at = n ? n : YAML::Node();
  col([&] {
    if (c.reconnect_max_s < c.reconnect_min_s)
      throw InputError(yaml_where(file, at, path + ".reconnect_max_s"),
                       "must be >= reconnect_min_s");
    switch (c.kind) {
      case SourceKind::kV4l2:
        if (c.device.empty())
          throw InputError(yaml_where(file, at, path + ".device"),
                           "a v4l2 camera needs a device (/dev/videoN, /dev/v4l/by-id/..., "
                           "/dev/v4l/by-path/...)");
        break;
      case SourceKind::kReplay:
        if (c.sequence_dir.empty())
          throw InputError(yaml_where(file, at, path + ".sequence_dir"),
                           "a replay needs a sequence directory");
        if (const std::string why = directory_problem(c.sequence_dir); !why.empty())
          throw InputError(yaml_where(file, at, path + ".sequence_dir"),
                           c.sequence_dir.string() + ": " + why);
        break;
      case SourceKind::kSynthetic: {
        auto names = pouring_scenario_names();
        for (const std::string& w : walking_scenario_names()) names.push_back(w);
        bool ok = false;
        std::string list;
        for (const auto& s : names) {
          ok = ok || s == c.scenario;
          list += (list.empty() ? "" : ", ") + s;
        }
        if (!ok)
          throw InputError(yaml_where(file, at, path + ".scenario"),
                           "unknown scenario '" + c.scenario + "' (expected one of " + list + ")");
        break;
      }
    }
  });
}

// cameras: both cameras, the synthetic defaults, and what the pair must share.
void parse_cameras(const YAML::Node& root, const std::string& file, DaemonConfig& c,
                   Collector& col) {
  const YAML::Node cams = root["cameras"];
  if (cams) {
    col([&] { yaml_reject_unknown(cams, {"left", "right", "calibration"}, file, "cameras"); });
    if (cams.IsMap()) {
      col([&] { yaml_read(cams, "calibration", c.cameras.calibration, file, "cameras"); });
      parse_camera(cams["left"], file, "cameras.left", c.cameras.left, col);
      parse_camera(cams["right"], file, "cameras.right", c.cameras.right, col);
    }
  }
  // Subscripting a scalar or a sequence throws (fuzzing found `cameras: word` escaping as a
  // YAML exception): a `cameras` that is not a map was reported above, its cameras are then the
  // defaults.
  const bool cams_map = cams && cams.IsMap();
  synthetic_defaults(cams_map ? cams["left"] : YAML::Node(), c.service.pipeline, c.cameras.left);
  synthetic_defaults(cams_map ? cams["right"] : YAML::Node(), c.service.pipeline, c.cameras.right);
  check_camera(cams_map ? cams["left"] : YAML::Node(), file, "cameras.left", c.cameras.left, col);
  check_camera(cams_map ? cams["right"] : YAML::Node(), file, "cameras.right", c.cameras.right,
               col);
  col([&] {
    const SourceConfig& l = c.cameras.left;
    const SourceConfig& r = c.cameras.right;
    const YAML::Node at = cams_map && cams["right"] ? cams["right"] : root;
    if (l.kind == SourceKind::kSynthetic && r.kind == SourceKind::kSynthetic &&
        (l.scenario != r.scenario || l.seed != r.seed))
      throw InputError(yaml_where(file, at, "cameras.right.scenario"),
                       "both synthetic cameras must show the same scene (same scenario and seed)");
    if (l.kind == SourceKind::kSynthetic && r.kind == SourceKind::kSynthetic &&
        l.slow_motion != r.slow_motion)
      throw InputError(yaml_where(file, at, "cameras.right.slow_motion"),
                       "both synthetic cameras must play at the same speed (same slow_motion)");
    if (l.kind == SourceKind::kSynthetic && r.kind == SourceKind::kSynthetic &&
        l.right_offset_ms != r.right_offset_ms)
      throw InputError(yaml_where(file, at, "cameras.right.right_offset_ms"),
                       "both synthetic cameras must have the same right_offset_ms");
    if (l.kind == SourceKind::kReplay && r.kind == SourceKind::kReplay &&
        l.sequence_dir != r.sequence_dir)
      throw InputError(yaml_where(file, at, "cameras.right.sequence_dir"),
                       "both replay cameras must read the same sequence directory");
    if ((l.kind == SourceKind::kV4l2 || r.kind == SourceKind::kV4l2) &&
        c.cameras.calibration.empty())
      throw InputError(yaml_where(file, cams ? cams : root, "cameras.calibration"),
                       "v4l2 cameras need a calibration file (calib.yaml)");
    if (c.cameras.calibration.empty()) return;
    if (const std::string why = file_problem(c.cameras.calibration); !why.empty())
      throw InputError(yaml_where(file, cams ? cams : root, "cameras.calibration"),
                       c.cameras.calibration + ": " + why);
  });
}

// api: the endpoints and CURVE; an endpoint other hosts can reach needs CURVE.
void parse_api(const YAML::Node& root, const std::string& file, DaemonConfig& c, Collector& col) {
  const YAML::Node api = root["api"];
  if (api) {
    col([&] {
      yaml_reject_unknown(
          api, {"pub_endpoint", "control_endpoint", "pub_hwm", "publish_points", "security"}, file,
          "api");
    });
    for (const char* key : {"pub_endpoint", "control_endpoint"}) {
      col([&] {
        std::string& e =
            std::string(key) == "pub_endpoint" ? c.api.pub_endpoint : c.api.control_endpoint;
        yaml_read(api, key, e, file, "api");
        if (!is_endpoint(e))
          throw InputError(yaml_where(file, api[key], std::string("api.") + key),
                           "expected tcp://HOST:PORT or ipc://PATH, got '" + e + "'");
      });
    }
    col([&] { yaml_read(api, "pub_hwm", c.api.pub_hwm, file, "api", 1, 1000000); });
    col([&] { yaml_read(api, "publish_points", c.api.publish_points, file, "api"); });
    col([&] {
      if (c.api.pub_endpoint == c.api.control_endpoint)
        throw InputError(yaml_where(file, api, "api.control_endpoint"),
                         "must differ from api.pub_endpoint");
    });
    const YAML::Node sec = api.IsMap() ? api["security"] : YAML::Node();
    if (sec) {
      col([&] {
        yaml_reject_unknown(sec, {"server_secret_key_file", "authorized_keys_dir"}, file,
                            "api.security");
        ApiConfig::Security& s = c.api.security;
        yaml_read(sec, "server_secret_key_file", s.server_secret_key_file, file, "api.security");
        yaml_read(sec, "authorized_keys_dir", s.authorized_keys_dir, file, "api.security");
        if (s.server_secret_key_file.empty() != s.authorized_keys_dir.empty())
          throw InputError(yaml_where(file, sec, "api.security"),
                           "set both server_secret_key_file and authorized_keys_dir, or neither");
        if (!s.enabled()) return;
        if (!zmq_has("curve"))
          throw InputError(yaml_where(file, sec, "api.security"),
                           "this libzmq is built without CURVE (libsodium)");
        try {
          read_curve_key_file(s.server_secret_key_file);
          read_authorized_keys(s.authorized_keys_dir);
        } catch (const InputError& e) {
          throw InputError(yaml_where(file, sec, "api.security"), e.what());
        }
      });
    }
  }
  // Without CURVE anyone who reaches a socket may control the daemon and read its images: only
  // this host may reach them then.
  for (const char* key : {"pub_endpoint", "control_endpoint"}) {
    col([&] {
      const std::string& e =
          std::string(key) == "pub_endpoint" ? c.api.pub_endpoint : c.api.control_endpoint;
      if (c.api.security.enabled() || is_local_endpoint(e)) return;
      throw InputError(
          yaml_where(file, api && api.IsMap() && api[key] ? api[key] : root,
                     std::string("api.") + key),
          e + " is reachable from other hosts, and api.security is not set: make a server key "
              "pair and one per client (stereoflowctl keygen /etc/stereoflow/server; "
              "stereoflowctl keygen planner), put each client's .pub file in a directory (e.g. "
              "/etc/stereoflow/clients) and set api.security.server_secret_key_file: "
              "/etc/stereoflow/server.secret and api.security.authorized_keys_dir: "
              "/etc/stereoflow/clients (docs/service.md); or bind tcp://127.0.0.1 or ipc://");
    });
  }
}

// foxglove: the optional Foxglove WebSocket server.
void parse_foxglove(const YAML::Node& root, const std::string& file, DaemonConfig& c,
                    Collector& col) {
  if (const YAML::Node fg = root["foxglove"]) {
    col([&] {
      yaml_reject_unknown(fg,
                          {"enabled", "address", "port", "client_buffer_kib", "max_clients",
                           "image_rate_hz", "image_overlay", "jpeg_quality"},
                          file, "foxglove");
    });
    FoxgloveConfig& f = c.foxglove;
    col([&] { yaml_read(fg, "enabled", f.enabled, file, "foxglove"); });
    col([&] {
      yaml_read(fg, "address", f.address, file, "foxglove");
      if (f.address.empty() ||
          f.address.find_first_not_of("0123456789.:abcdefABCDEF") != std::string::npos)
        throw InputError(
            yaml_where(file, fg["address"], "foxglove.address"),
            "expected an IP address (127.0.0.1 for this machine only), got '" + f.address + "'");
    });
    col([&] { yaml_read(fg, "port", f.port, file, "foxglove", 0, 65535); });
    col([&] {
      yaml_read(fg, "client_buffer_kib", f.client_buffer_kib, file, "foxglove", 64, 1 << 20);
    });
    col([&] { yaml_read(fg, "max_clients", f.max_clients, file, "foxglove", 1, 64); });
    col([&] { yaml_read(fg, "image_rate_hz", f.image_rate_hz, file, "foxglove", 0.0, 60.0); });
    col([&] { yaml_read(fg, "image_overlay", f.image_overlay, file, "foxglove"); });
    col([&] { yaml_read(fg, "jpeg_quality", f.jpeg_quality, file, "foxglove", 1, 100); });
  }
}

// service: every key but `pipeline`, which is read first.
void parse_service(const YAML::Node& svc, const std::string& file, DaemonConfig& c,
                   Collector& col) {
  if (svc) {
    col([&] {
      yaml_reject_unknown(
          svc,
          {"pipeline", "camera_id", "queue_depth", "status_period_s", "recordings_dir",
           "recorder_queue", "recording_format", "recording_max_seconds", "recording_max_bytes",
           "recording_min_free_bytes", "pair_wait_ms", "log_level", "snapshot_timeout_s"},
          file, "service");
    });
    ServiceParams& s = c.service;
    col([&] {
      yaml_read(svc, "camera_id", s.camera_id, file, "service");
      if (s.camera_id.empty())
        throw InputError(yaml_where(file, svc["camera_id"], "service.camera_id"),
                         "must not be empty");
    });
    col([&] { yaml_read(svc, "queue_depth", s.queue_depth, file, "service", 1, 64); });
    col([&] { yaml_read(svc, "status_period_s", s.status_period_s, file, "service", 0.05, 60.0); });
    col([&] {
      yaml_read(svc, "recordings_dir", s.recordings_dir, file, "service");
      if (s.recordings_dir.empty())
        throw InputError(yaml_where(file, svc["recordings_dir"], "service.recordings_dir"),
                         "must not be empty");
    });
    col([&] { yaml_read(svc, "recorder_queue", s.recorder_queue, file, "service", 2, 10000); });
    col([&] {
      yaml_read(svc, "recording_max_seconds", s.recording_max_seconds, file, "service", 0.0, 1e7);
    });
    col([&] {
      yaml_read(svc, "recording_max_bytes", s.recording_max_bytes, file, "service", 0.0, 1e15);
    });
    col([&] {
      yaml_read(svc, "recording_min_free_bytes", s.recording_min_free_bytes, file, "service", 0.0,
                1e15);
    });
    col([&] {
      yaml_read(svc, "recording_format", s.recording_format, file, "service");
      if (s.recording_format != "png" && s.recording_format != "jpg")
        throw InputError(yaml_where(file, svc["recording_format"], "service.recording_format"),
                         "expected png or jpg, got '" + s.recording_format + "'");
    });
    col([&] { yaml_read(svc, "pair_wait_ms", s.pair_wait_ms, file, "service", 1.0, 5000.0); });
    col([&] {
      if (!svc["log_level"]) return;
      std::string t;
      yaml_read(svc, "log_level", t, file, "service");
      if (!parse_log_level(t, s.log_level))
        throw InputError(yaml_where(file, svc["log_level"], "service.log_level"),
                         "expected error, warning, notice, info or debug, got '" + t + "'");
    });
    col([&] {
      yaml_read(svc, "snapshot_timeout_s", s.snapshot_timeout_s, file, "service", 0.0, 10.0);
    });
  }
}

}  // namespace

ConfigError::ConfigError(std::vector<std::string> errors)
    : std::runtime_error(join_errors(errors)), errors_(std::move(errors)) {}

DaemonConfig parse_daemon_config(const std::string& yaml_text, const std::string& file) {
  DaemonConfig c;
  c.file = file;
  c.text = yaml_text;
  YAML::Node root;
  try {
    root = YAML::Load(yaml_text);
  } catch (const YAML::Exception& e) {
    throw ConfigError({file + ":" + std::to_string(e.mark.line + 1) + ": " + e.msg});
  }
  if (!root || root.IsNull()) return c;  // an empty file is all defaults
  if (!root.IsMap()) throw ConfigError({file + ": expected a map of sections at the top level"});

  Collector col;
  // Unknown top-level sections are reported by parse_pipeline_config (it knows every section).

  // Read first: the synthetic cameras' default scene depends on it.
  const YAML::Node svc = root["service"];
  if (svc && svc.IsMap()) {
    col([&] {
      read_enum(svc, "pipeline", c.service.pipeline,
                {{"pouring", PipelineMode::kPouring},
                 {"depth_flow", PipelineMode::kDepthFlow},
                 {"both", PipelineMode::kBoth}},
                file, "service");
    });
  }

  parse_cameras(root, file, c, col);
  parse_api(root, file, c, col);
  parse_foxglove(root, file, c, col);
  parse_service(svc, file, c, col);

  col([&] { c.depth_flow = parse_depth_flow_config(root["depth_flow"], file); });
  col([&] {
    PipelineConfig pc = parse_pipeline_config(root, file);
    c.pipeline = pc.pouring;
    c.roi = pc.roi;
  });

  if (!col.errors.empty()) throw ConfigError(std::move(col.errors));
  return c;
}

DaemonConfig load_daemon_config(const std::string& path) {
  std::ifstream f(path);
  if (!f) throw ConfigError({path + ": cannot read the configuration file"});
  std::stringstream ss;
  ss << f.rdbuf();
  return parse_daemon_config(ss.str(), path);
}

namespace {
const char* kind_name(SourceKind k) {
  switch (k) {
    case SourceKind::kSynthetic:
      return "synthetic";
    case SourceKind::kV4l2:
      return "v4l2";
    case SourceKind::kReplay:
      return "replay";
  }
  return "synthetic";
}

void emit_camera(YAML::Emitter& e, const SourceConfig& c) {
  e << YAML::BeginMap;
  e << YAML::Key << "source" << YAML::Value << kind_name(c.kind);
  e << YAML::Key << "device" << YAML::Value << c.device;
  e << YAML::Key << "width" << YAML::Value << c.width;
  e << YAML::Key << "height" << YAML::Value << c.height;
  e << YAML::Key << "fps" << YAML::Value << c.fps;
  e << YAML::Key << "pixel_format" << YAML::Value << c.pixel_format;
  e << YAML::Key << "buffer_count" << YAML::Value << c.buffer_count;
  e << YAML::Key << "controls" << YAML::Value << YAML::BeginMap;
  for (const auto& kv : c.controls) e << YAML::Key << kv.first << YAML::Value << kv.second;
  e << YAML::EndMap;
  e << YAML::Key << "stall_timeout_s" << YAML::Value << c.stall_timeout_s;
  e << YAML::Key << "reconnect_min_s" << YAML::Value << c.reconnect_min_s;
  e << YAML::Key << "reconnect_max_s" << YAML::Value << c.reconnect_max_s;
  e << YAML::Key << "sequence_dir" << YAML::Value << c.sequence_dir.string();
  e << YAML::Key << "realtime" << YAML::Value << c.realtime;
  e << YAML::Key << "loop" << YAML::Value << c.loop;
  e << YAML::Key << "timestamps" << YAML::Value
    << (c.replay_timestamps == ReplayTimestamps::kRecorded ? "recorded" : "monotonic");
  e << YAML::Key << "scenario" << YAML::Value << c.scenario;
  e << YAML::Key << "seed" << YAML::Value << c.seed;
  if (c.slow_motion != 1.0) e << YAML::Key << "slow_motion" << YAML::Value << c.slow_motion;
  if (c.right_offset_ms >= 0)
    e << YAML::Key << "right_offset_ms" << YAML::Value << c.right_offset_ms;
  e << YAML::EndMap;
}
}  // namespace

std::string daemon_config_yaml(const DaemonConfig& c) {
  YAML::Emitter e;
  e << YAML::BeginMap;
  e << YAML::Key << "cameras" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "calibration" << YAML::Value << c.cameras.calibration;
  e << YAML::Key << "left" << YAML::Value;
  emit_camera(e, c.cameras.left);
  e << YAML::Key << "right" << YAML::Value;
  emit_camera(e, c.cameras.right);
  e << YAML::EndMap;
  e << YAML::Key << "api" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "pub_endpoint" << YAML::Value << c.api.pub_endpoint;
  e << YAML::Key << "control_endpoint" << YAML::Value << c.api.control_endpoint;
  e << YAML::Key << "pub_hwm" << YAML::Value << c.api.pub_hwm;
  e << YAML::Key << "publish_points" << YAML::Value << c.api.publish_points;
  e << YAML::Key << "security" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "server_secret_key_file" << YAML::Value
    << c.api.security.server_secret_key_file;
  e << YAML::Key << "authorized_keys_dir" << YAML::Value << c.api.security.authorized_keys_dir;
  e << YAML::EndMap;
  e << YAML::EndMap;
  e << YAML::Key << "foxglove" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "enabled" << YAML::Value << c.foxglove.enabled;
  e << YAML::Key << "address" << YAML::Value << c.foxglove.address;
  e << YAML::Key << "port" << YAML::Value << c.foxglove.port;
  e << YAML::Key << "client_buffer_kib" << YAML::Value << c.foxglove.client_buffer_kib;
  e << YAML::Key << "max_clients" << YAML::Value << c.foxglove.max_clients;
  e << YAML::Key << "image_rate_hz" << YAML::Value << c.foxglove.image_rate_hz;
  e << YAML::Key << "image_overlay" << YAML::Value << c.foxglove.image_overlay;
  e << YAML::Key << "jpeg_quality" << YAML::Value << c.foxglove.jpeg_quality;
  e << YAML::EndMap;
  const ServiceParams& s = c.service;
  e << YAML::Key << "service" << YAML::Value << YAML::BeginMap;
  e << YAML::Key << "pipeline" << YAML::Value << pipeline_mode_name(s.pipeline);
  e << YAML::Key << "camera_id" << YAML::Value << s.camera_id;
  e << YAML::Key << "queue_depth" << YAML::Value << s.queue_depth;
  e << YAML::Key << "status_period_s" << YAML::Value << s.status_period_s;
  e << YAML::Key << "recordings_dir" << YAML::Value << s.recordings_dir;
  e << YAML::Key << "recorder_queue" << YAML::Value << s.recorder_queue;
  e << YAML::Key << "recording_max_seconds" << YAML::Value << s.recording_max_seconds;
  e << YAML::Key << "recording_max_bytes" << YAML::Value << s.recording_max_bytes;
  e << YAML::Key << "recording_min_free_bytes" << YAML::Value << s.recording_min_free_bytes;
  e << YAML::Key << "recording_format" << YAML::Value << s.recording_format;
  e << YAML::Key << "pair_wait_ms" << YAML::Value << s.pair_wait_ms;
  e << YAML::Key << "log_level" << YAML::Value << log_level_name(s.log_level);
  e << YAML::Key << "snapshot_timeout_s" << YAML::Value << s.snapshot_timeout_s;
  e << YAML::EndMap;
  e << YAML::Key << "roi" << YAML::Value;
  emit_roi(e, c.roi);
  e << YAML::Key << "depth_flow" << YAML::Value;
  emit_depth_flow_config(e, c.depth_flow);
  e << YAML::EndMap;
  return e.c_str();
}

}  // namespace stereoflow
