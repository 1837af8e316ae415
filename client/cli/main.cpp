// stereoflowctl: diagnostics and control of stereoflowd from a shell.
// Exit codes: 0 success, 1 the daemon failed or could not be reached, 2 bad usage.
#include <cstdio>
#include <iostream>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "commands.hpp"

namespace {

using namespace stereoflow;

// Accepts "x,y,z" with three finite numbers.
const CLI::Validator kVec3 = CLI::Validator(
    [](std::string& s) -> std::string {
      client::Vec3 v;
      return ctl::parse_vec3(s, v) ? std::string()
                                   : "expected x,y,z (three numbers), got '" + s + "'";
    },
    "X,Y,Z");

client::Vec3 vec3(const std::string& s) {
  client::Vec3 v;
  ctl::parse_vec3(s, v);  // validated by kVec3 at parse time
  return v;
}

const char* kApplyHelp = "where the volume acts: both (image planes and 3D points), image, points";

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{
      "stereoflowctl: inspect and steer a running stereoflowd (3D flow of a pouring stream).\n"
      "Endpoints default to the daemon's defaults and can also be set with STEREOFLOW_PUB and\n"
      "STEREOFLOW_CONTROL. Exit codes: 0 success, 1 the daemon failed or did not answer, 2 bad "
      "usage.",
      "stereoflowctl"};
  app.require_subcommand(1);
  app.fallthrough();  // global options may also follow the subcommand

  client::ClientOptions opts;
  int timeout_ms = 1000;
  app.add_option("-p,--pub,--pub-endpoint", opts.pub_endpoint, "the daemon's PUB endpoint")
      ->envname("STEREOFLOW_PUB")
      ->capture_default_str();
  app.add_option("-c,--control,--control-endpoint", opts.control_endpoint,
                 "the daemon's control endpoint")
      ->envname("STEREOFLOW_CONTROL")
      ->capture_default_str();
  app.add_option("-t,--timeout-ms", timeout_ms, "reply timeout per request attempt")
      ->check(CLI::Range(1, 600000))
      ->capture_default_str();
  app.add_option("--server-key", opts.server_public_key_file,
                 "CURVE: the daemon's public key file (its api.security; SERVER.pub of keygen)")
      ->envname("STEREOFLOW_SERVER_KEY");
  app.add_option("--client-key", opts.client_secret_key_file,
                 "CURVE: this client's secret key file (CLIENT.secret of keygen; CLIENT.pub "
                 "authorised by the daemon)")
      ->envname("STEREOFLOW_CLIENT_KEY");

  // keygen
  std::string keygen_base;
  auto* keygen =
      app.add_subcommand("keygen", "write a CURVE key pair: BASE.pub and BASE.secret (mode 0600)");
  keygen->add_option("base", keygen_base, "path without the extension, e.g. /etc/stereoflow/server")
      ->required();

  // status
  bool json = false;
  auto* status = app.add_subcommand("status", "daemon health: cameras, rates, drops, latencies");
  status->add_flag("--json", json, "one JSON object");

  // watch
  double watch_seconds = 0;
  std::string watch_target = "0,0,0";
  auto* watch = app.add_subcommand(
      "watch", "live table of flow on/off, average position, point count and rate");
  watch->add_option("--seconds", watch_seconds, "stop after N seconds (default: until Ctrl-C)");
  watch->add_option("--target", watch_target, "show the average relative to this point (world, m)")
      ->check(kVec3);

  // latest
  bool latest_points = false;
  auto* latest = app.add_subcommand("latest", "the last published flow frame (does not wait)");
  latest->add_flag("--json", json, "one JSON object");
  latest->add_flag("--points", latest_points, "include the flow points");

  // roi
  auto* roi = app.add_subcommand("roi", "set or clear the region of interest (world frame, m)");
  roi->require_subcommand(1);
  std::string apex, axis, apply_s = "both", bmin, bmax;
  double half_angle_deg = 0, length_m = 0;
  auto* cone = roi->add_subcommand("set-cone", "replace the ROI with one cone");
  cone->add_option("--apex", apex, "cone apex x,y,z")->required()->check(kVec3);
  cone->add_option("--axis", axis, "direction from the apex into the cone x,y,z")
      ->required()
      ->check(kVec3);
  cone->add_option("--half-angle-deg", half_angle_deg, "half opening angle, (0, 90) degrees")
      ->required();
  cone->add_option("--length-m", length_m, "length along the axis, metres (> 0)")->required();
  cone->add_option("--apply", apply_s, kApplyHelp)
      ->check(CLI::IsMember({"both", "image", "points"}))
      ->capture_default_str();
  auto* box = roi->add_subcommand("set-box", "replace the ROI with one axis-aligned box");
  box->add_option("--min", bmin, "minimum corner x,y,z")->required()->check(kVec3);
  box->add_option("--max", bmax, "maximum corner x,y,z")->required()->check(kVec3);
  box->add_option("--apply", apply_s, kApplyHelp)
      ->check(CLI::IsMember({"both", "image", "points"}))
      ->capture_default_str();
  std::string frame_s = "world";
  for (auto* sub : {cone, box})
    sub->add_option("--frame", frame_s,
                    "world, or container: follows the source container's poses (container pose)")
        ->check(CLI::IsMember({"world", "container"}))
        ->capture_default_str();
  auto* roi_clear = roi->add_subcommand(
      "clear", "back to the daemon config's static ROI (everything only when it has none)");

  // source container
  auto* container = app.add_subcommand("container",
                                       "the source container the robot pours from, removed from "
                                       "the images and points (container frame, m)");
  container->require_subcommand(1);
  std::vector<double> c_box, c_cylinder, c_prism, c_z, c_pose;
  std::string c_spout, c_exit;
  double c_margin_px = -1, c_margin_m = -1, c_keep = -1, c_keep_len = -1;
  int64_t c_pose_t_ns = 0;
  auto* container_set =
      container->add_subcommand("set", "set the container: one of --box, --cylinder, --prism");
  auto* shape = container_set->add_option_group("shape");
  shape->add_option("--box", c_box, "min x,y,z then max x,y,z")->delimiter(',')->expected(6);
  shape
      ->add_option("--cylinder", c_cylinder,
                   "radius_m,z_min_m,z_max_m about the container's z axis")
      ->delimiter(',')
      ->expected(3);
  shape->add_option("--prism", c_prism, "convex outline x1,y1,x2,y2,... (3..64 vertices), with --z")
      ->delimiter(',')
      ->expected(6, 128);
  shape->require_option(1);
  container_set->add_option("--z", c_z, "z_min_m,z_max_m of a prism")->delimiter(',')->expected(2);
  container_set->add_option("--spout", c_spout, "spout x,y,z")->required()->check(kVec3);
  container_set->add_option("--margin-px", c_margin_px,
                            "silhouette growth in the images (default 3)");
  container_set->add_option("--margin-m", c_margin_m, "shape growth, metres (default 0.005)");
  container_set->add_option("--keep-radius-m", c_keep,
                            "radius of the kept tube below the spout (default 0.01)");
  container_set->add_option("--keep-length-m", c_keep_len,
                            "its length along the stream's arc (default 0.03)");
  container_set
      ->add_option("--exit-velocity", c_exit,
                   "the stream's velocity at the spout x,y,z, m/s (default 0)")
      ->check(kVec3);
  auto* container_clear = container->add_subcommand("clear", "no container from the next frame on");
  auto* container_pose = container->add_subcommand(
      "pose", "send a container pose: 16 numbers, row-major 4x4, X_world = T * X_container");
  container_pose->add_option("values", c_pose, "16 numbers")->required()->expected(16);
  container_pose
      ->add_option("--t-ns", c_pose_t_ns, "capture-clock time the pose is valid at (0 = now)")
      ->capture_default_str();

  // pose
  auto* pose = app.add_subcommand("pose", "camera pose T_world_camera");
  pose->require_subcommand(1);
  std::vector<double> pose_values;
  int64_t pose_t_ns = 0;
  auto* pose_set = pose->add_subcommand(
      "set", "send a pose: 16 numbers, row-major 4x4, X_world = T * X_left_camera");
  pose_set->add_option("values", pose_values, "16 numbers")->required()->expected(16);
  pose_set->add_option("--t-ns", pose_t_ns, "capture-clock time the pose is valid at (0 = now)")
      ->capture_default_str();

  // params
  auto* params = app.add_subcommand("params", "runtime tunables");
  params->require_subcommand(1);
  std::vector<std::string> param_names, param_sets;
  bool params_yaml = false;
  auto* params_get = params->add_subcommand("get", "list tunables (value, range, unit)");
  params_get->add_option("names", param_names, "only these names");
  params_get->add_flag("--yaml", params_yaml, "print the whole effective configuration as YAML");
  auto* params_set = params->add_subcommand("set", "change tunables, all or nothing");
  params_set->add_option("assignments", param_sets, "name=value ...")->required();

  auto* pause = app.add_subcommand("pause", "pause processing (capture keeps running)");
  auto* resume = app.add_subcommand("resume", "resume processing");

  // record
  std::string record_dir, record_format = "png";
  double record_seconds = 10;
  auto* record = app.add_subcommand(
      "record", "record raw frames, timestamps and control requests into a sequence directory");
  record
      ->add_option("dir", record_dir,
                   "directory to create (relative: under the daemon's recordings dir)")
      ->required();
  record->add_option("--seconds", record_seconds, "how long (<= 0: until Ctrl-C)")
      ->capture_default_str();
  record->add_option("--format", record_format, "image format")
      ->check(CLI::IsMember({"png", "jpg"}))
      ->capture_default_str();
  double record_max_seconds = 0;
  uint64_t record_max_bytes = 0;
  record
      ->add_option(
          "--max-seconds", record_max_seconds,
          "the daemon stops the recording after this long (0: its service.recording_max_seconds)")
      ->check(CLI::NonNegativeNumber);
  record->add_option("--max-bytes", record_max_bytes,
                     "... after writing this many bytes (0: its service.recording_max_bytes)");

  // fit-opening
  client::OpeningRequest opening;
  std::vector<double> opening_centre, opening_pose;
  auto* fit_opening =
      app.add_subcommand("fit-opening",
                         "fit the receiving container's opening (a circle) to the next pair; later "
                         "flow summaries are then relative to it");
  fit_opening->add_option("--radius", opening.circle_radius_m, "rim radius, metres")
      ->capture_default_str();
  fit_opening
      ->add_option("--centre", opening_centre, "initial rim centre x y z (world, metres; axis up)")
      ->expected(3);
  fit_opening
      ->add_option("--pose", opening_pose,
                   "initial T_world_container instead: 16 numbers, row-major")
      ->expected(16)
      ->excludes("--centre");
  fit_opening->add_option("--bound-translation", opening.bound_translation_m, "± metres per axis")
      ->capture_default_str();
  fit_opening->add_option("--bound-rotation", opening.bound_rotation_rad, "± radians")
      ->capture_default_str();
  fit_opening->add_option("--bound-scale", opening.bound_scale, "± relative rim size (< 0: fixed)")
      ->capture_default_str();
  fit_opening->add_option("--wall", opening.wall_m, "rim wall thickness, metres (0: estimated)")
      ->capture_default_str();
  opening.pairs = 3;  // the CLI fits three pairs and reports their spread
  fit_opening->add_option("--pairs", opening.pairs, "successive pairs to fit and combine (1..10)")
      ->capture_default_str();

  // snapshot
  std::string snapshot_file;
  auto* snapshot = app.add_subcommand(
      "snapshot",
      "PNG of the next pair: camera views, flow images, flow points, ROI outline, "
      "3D views (paper Fig. 3)");
  snapshot->add_option("file", snapshot_file, "output PNG")->required();
  std::string snapshot_view = "auto";
  snapshot
      ->add_option(
          "--view", snapshot_view,
          "pouring (Fig. 3), depth-flow (motion vectors and tracked objects on the left image), "
          "or auto (depth-flow when the daemon runs that pipeline alone)")
      ->capture_default_str();

  // watch-objects
  double watch_objects_seconds = 0;
  auto* watch_objects = app.add_subcommand(
      "watch-objects",
      "live table of the tracked moving objects and the avoidance direction (depth flow)");
  watch_objects->add_option("--seconds", watch_objects_seconds,
                            "stop after N seconds (default: until Ctrl-C)");

  // plot
  ctl::PlotArgs plot_args;
  std::string plot_target = "0,0,0", plot_size = "960x540";
  auto* plot = app.add_subcommand(
      "plot", "PNG of the average flow x and y over time relative to a target (paper Fig. 4)");
  plot->add_option("file", plot_args.file, "output PNG")->required();
  plot->add_option("--seconds", plot_args.seconds, "collect live summaries this long")
      ->capture_default_str();
  plot->add_option("--results", plot_args.results_csv,
                   "plot a results.csv of stereoflow-run instead of live data")
      ->check(CLI::ExistingFile);
  plot->add_option("--target", plot_target, "e.g. the receiver opening's centre x,y,z (m)")
      ->check(kVec3)
      ->capture_default_str();
  plot->add_option("--radius-m", plot_args.radius_m, "draw the receiver rim at +-R");
  plot->add_flag("--z", plot_args.include_z, "also plot z");
  plot->add_option("--size", plot_size, "image size WxH")->capture_default_str();
  plot->add_option("--title", plot_args.title, "plot title");
  plot->add_option(
          "--what", plot_args.what,
          "avg (the average flow position), landing (the stream model's landing point) or speed "
          "(its flow and exit speed); landing and speed are live only")
      ->check(CLI::IsMember({"avg", "landing", "speed"}))
      ->capture_default_str();

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int rc = app.exit(e);
    return rc == 0 ? ctl::kExitOk : ctl::kExitUsage;
  }

  if (*keygen) return ctl::cmd_keygen(keygen_base);
  opts.request_timeout = std::chrono::milliseconds(timeout_ms);
  client::Client c(opts);

  if (*status) return ctl::cmd_status(c, json);
  if (*watch) return ctl::cmd_watch(c, watch_seconds, vec3(watch_target));
  if (*latest) return ctl::cmd_latest(c, json, latest_points);
  if (*roi) {
    if (*roi_clear) return ctl::cmd_clear_roi(c);
    client::Roi r;
    ctl::parse_apply(apply_s, r.apply);
    const auto frame =
        frame_s == "container" ? client::RoiFrame::kContainer : client::RoiFrame::kWorld;
    if (*cone)
      r.cones.push_back({vec3(apex), vec3(axis), half_angle_deg, length_m, std::nullopt, frame});
    if (*box) r.boxes.push_back({vec3(bmin), vec3(bmax), std::nullopt, frame});
    return ctl::cmd_set_roi(c, r);
  }
  if (*container_clear) return ctl::cmd_container_clear(c);
  if (*container_pose) return ctl::cmd_container_pose(c, c_pose_t_ns, c_pose);
  if (*container_set) {
    client::SourceContainer sc;
    if (!c_box.empty()) {
      sc.box_min = {c_box[0], c_box[1], c_box[2]};
      sc.box_max = {c_box[3], c_box[4], c_box[5]};
    } else if (!c_cylinder.empty()) {
      sc.shape = client::SourceContainer::Shape::kCylinder;
      sc.radius_m = c_cylinder[0];
      sc.z_min_m = c_cylinder[1];
      sc.z_max_m = c_cylinder[2];
    } else {
      sc.shape = client::SourceContainer::Shape::kPrism;
      if (c_prism.size() % 2 != 0 || c_z.size() != 2) {
        std::cerr
            << "stereoflowctl: container set: --prism needs x,y pairs and --z z_min_m,z_max_m\n";
        return ctl::kExitUsage;
      }
      for (size_t i = 0; i < c_prism.size(); i += 2)
        sc.polygon.push_back({c_prism[i], c_prism[i + 1]});
      sc.z_min_m = c_z[0];
      sc.z_max_m = c_z[1];
    }
    sc.spout = vec3(c_spout);
    if (c_margin_px >= 0) sc.margin_px = c_margin_px;
    if (c_margin_m >= 0) sc.margin_m = c_margin_m;
    if (c_keep >= 0) sc.keep_radius_m = c_keep;
    if (c_keep_len >= 0) sc.keep_length_m = c_keep_len;
    if (!c_exit.empty()) sc.exit_velocity = vec3(c_exit);
    return ctl::cmd_container_set(c, sc);
  }
  if (*pose_set) return ctl::cmd_pose_set(c, pose_t_ns, pose_values);
  if (*params_get) return ctl::cmd_params_get(c, param_names, params_yaml);
  if (*params_set) return ctl::cmd_params_set(c, param_sets);
  if (*pause) return ctl::cmd_pause(c, true);
  if (*resume) return ctl::cmd_pause(c, false);
  if (*record)
    return ctl::cmd_record(c, record_dir, record_seconds, record_format, record_max_seconds,
                           record_max_bytes);
  if (*snapshot) return ctl::cmd_snapshot(c, snapshot_file, snapshot_view);
  if (*watch_objects) return ctl::cmd_watch_objects(c, watch_objects_seconds);
  if (*fit_opening) {
    if (opening_pose.size() == 16) {
      std::copy(opening_pose.begin(), opening_pose.end(), opening.t_world_container.begin());
    } else if (opening_centre.size() == 3) {
      opening.t_world_container[3] = opening_centre[0];
      opening.t_world_container[7] = opening_centre[1];
      opening.t_world_container[11] = opening_centre[2];
    } else {
      std::cerr << "stereoflowctl: fit-opening: give --centre x y z or --pose (16 numbers)\n";
      return ctl::kExitUsage;
    }
    return ctl::cmd_fit_opening(c, opening);
  }
  if (*plot) {
    if (std::sscanf(plot_size.c_str(), "%dx%d", &plot_args.width, &plot_args.height) != 2 ||
        plot_args.width < 200 || plot_args.height < 150) {
      std::cerr << "stereoflowctl: plot: --size must be WxH with W >= 200 and H >= 150\n";
      return ctl::kExitUsage;
    }
    plot_args.target = vec3(plot_target);
    return ctl::cmd_plot(c, plot_args);
  }
  return ctl::kExitUsage;
}
