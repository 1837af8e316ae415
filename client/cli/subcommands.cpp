#include "subcommands.hpp"

#include <algorithm>
#include <cstdio>
#include <iostream>
#include <memory>
#include <string>

#include "commands.hpp"

namespace stereoflow::ctl {
namespace {

using Subcommands = std::vector<Subcommand>;
using ClientRef = std::function<client::Client&()>;

// Accepts "x,y,z" with three finite numbers.
const CLI::Validator kVec3 = CLI::Validator(
    [](std::string& s) -> std::string {
      client::Vec3 v;
      return parse_vec3(s, v) ? std::string() : "expected x,y,z (three numbers), got '" + s + "'";
    },
    "X,Y,Z");

client::Vec3 vec3(const std::string& s) {
  client::Vec3 v;
  parse_vec3(s, v);  // validated by kVec3 at parse time
  return v;
}

const char* kApplyHelp = "where the volume acts: both (image planes and 3D points), image, points";

void add_keygen(CLI::App& app, Subcommands& out) {
  auto base = std::make_shared<std::string>();
  auto* keygen =
      app.add_subcommand("keygen", "write a CURVE key pair: BASE.pub and BASE.secret (mode 0600)");
  keygen->add_option("base", *base, "path without the extension, e.g. /etc/stereoflow/server")
      ->required();
  out.push_back({keygen, [base](const ClientRef&) { return cmd_keygen(*base); }});
}

// status, watch and latest share one --json flag, as they always have.
void add_status_watch_latest(CLI::App& app, Subcommands& out) {
  auto json = std::make_shared<bool>(false);
  auto* status = app.add_subcommand("status", "daemon health: cameras, rates, drops, latencies");
  status->add_flag("--json", *json, "one JSON object");
  out.push_back({status, [json](const ClientRef& c) { return cmd_status(c(), *json); }});

  struct Watch {
    double seconds = 0;
    std::string target = "0,0,0";
  };
  auto w = std::make_shared<Watch>();
  auto* watch = app.add_subcommand(
      "watch", "live table of flow on/off, average position, point count and rate");
  watch->add_option("--seconds", w->seconds, "stop after N seconds (default: until Ctrl-C)");
  watch->add_option("--target", w->target, "show the average relative to this point (world, m)")
      ->check(kVec3);
  out.push_back(
      {watch, [w](const ClientRef& c) { return cmd_watch(c(), w->seconds, vec3(w->target)); }});

  auto points = std::make_shared<bool>(false);
  auto* latest = app.add_subcommand("latest", "the last published flow frame (does not wait)");
  latest->add_flag("--json", *json, "one JSON object");
  latest->add_flag("--points", *points, "include the flow points");
  out.push_back(
      {latest, [json, points](const ClientRef& c) { return cmd_latest(c(), *json, *points); }});
}

void add_roi(CLI::App& app, Subcommands& out) {
  struct Args {
    std::string apex, axis, apply = "both", bmin, bmax, frame = "world";
    double half_angle_deg = 0, length_m = 0;
  };
  auto a = std::make_shared<Args>();
  auto* roi = app.add_subcommand("roi", "set or clear the region of interest (world frame, m)");
  roi->require_subcommand(1);
  auto* cone = roi->add_subcommand("set-cone", "replace the ROI with one cone");
  cone->add_option("--apex", a->apex, "cone apex x,y,z")->required()->check(kVec3);
  cone->add_option("--axis", a->axis, "direction from the apex into the cone x,y,z")
      ->required()
      ->check(kVec3);
  cone->add_option("--half-angle-deg", a->half_angle_deg, "half opening angle, (0, 90) degrees")
      ->required();
  cone->add_option("--length-m", a->length_m, "length along the axis, metres (> 0)")->required();
  cone->add_option("--apply", a->apply, kApplyHelp)
      ->check(CLI::IsMember({"both", "image", "points"}))
      ->capture_default_str();
  auto* box = roi->add_subcommand("set-box", "replace the ROI with one axis-aligned box");
  box->add_option("--min", a->bmin, "minimum corner x,y,z")->required()->check(kVec3);
  box->add_option("--max", a->bmax, "maximum corner x,y,z")->required()->check(kVec3);
  box->add_option("--apply", a->apply, kApplyHelp)
      ->check(CLI::IsMember({"both", "image", "points"}))
      ->capture_default_str();
  for (auto* sub : {cone, box})
    sub->add_option("--frame", a->frame,
                    "world, or container: follows the source container's poses (container pose)")
        ->check(CLI::IsMember({"world", "container"}))
        ->capture_default_str();
  auto* clear = roi->add_subcommand(
      "clear", "back to the daemon config's static ROI (everything only when it has none)");

  auto set = [a](bool is_cone) {
    return [a, is_cone](const ClientRef& c) {
      client::Roi r;
      parse_apply(a->apply, r.apply);
      const auto frame =
          a->frame == "container" ? client::RoiFrame::kContainer : client::RoiFrame::kWorld;
      if (is_cone)
        r.cones.push_back(
            {vec3(a->apex), vec3(a->axis), a->half_angle_deg, a->length_m, std::nullopt, frame});
      else
        r.boxes.push_back({vec3(a->bmin), vec3(a->bmax), std::nullopt, frame});
      return cmd_set_roi(c(), r);
    };
  };
  out.push_back({clear, [](const ClientRef& c) { return cmd_clear_roi(c()); }});
  out.push_back({cone, set(true)});
  out.push_back({box, set(false)});
}

void add_container(CLI::App& app, Subcommands& out) {
  struct Args {
    std::vector<double> box, cylinder, prism, z, pose;
    std::string spout, exit;
    double margin_px = -1, margin_m = -1, keep = -1, keep_len = -1;
    int64_t pose_t_ns = 0;
  };
  auto a = std::make_shared<Args>();
  auto* container = app.add_subcommand("container",
                                       "the source container the robot pours from, removed from "
                                       "the images and points (container frame, m)");
  container->require_subcommand(1);
  auto* set =
      container->add_subcommand("set", "set the container: one of --box, --cylinder, --prism");
  auto* shape = set->add_option_group("shape");
  shape->add_option("--box", a->box, "min x,y,z then max x,y,z")->delimiter(',')->expected(6);
  shape
      ->add_option("--cylinder", a->cylinder,
                   "radius_m,z_min_m,z_max_m about the container's z axis")
      ->delimiter(',')
      ->expected(3);
  shape
      ->add_option("--prism", a->prism, "convex outline x1,y1,x2,y2,... (3..64 vertices), with --z")
      ->delimiter(',')
      ->expected(6, 128);
  shape->require_option(1);
  set->add_option("--z", a->z, "z_min_m,z_max_m of a prism")->delimiter(',')->expected(2);
  set->add_option("--spout", a->spout, "spout x,y,z")->required()->check(kVec3);
  set->add_option("--margin-px", a->margin_px, "silhouette growth in the images (default 3)");
  set->add_option("--margin-m", a->margin_m, "shape growth, metres (default 0.005)");
  set->add_option("--keep-radius-m", a->keep,
                  "radius of the kept tube below the spout (default 0.01)");
  set->add_option("--keep-length-m", a->keep_len,
                  "its length along the stream's arc (default 0.03)");
  set->add_option("--exit-velocity", a->exit,
                  "the stream's velocity at the spout x,y,z, m/s (default 0)")
      ->check(kVec3);
  auto* clear = container->add_subcommand("clear", "no container from the next frame on");
  auto* pose = container->add_subcommand(
      "pose", "send a container pose: 16 numbers, row-major 4x4, X_world = T * X_container");
  pose->add_option("values", a->pose, "16 numbers")->required()->expected(16);
  pose->add_option("--t-ns", a->pose_t_ns, "capture-clock time the pose is valid at (0 = now)")
      ->capture_default_str();

  out.push_back({clear, [](const ClientRef& c) { return cmd_container_clear(c()); }});
  out.push_back(
      {pose, [a](const ClientRef& c) { return cmd_container_pose(c(), a->pose_t_ns, a->pose); }});
  out.push_back({set, [a](const ClientRef& c) {
                   client::SourceContainer sc;
                   if (!a->box.empty()) {
                     sc.box_min = {a->box[0], a->box[1], a->box[2]};
                     sc.box_max = {a->box[3], a->box[4], a->box[5]};
                   } else if (!a->cylinder.empty()) {
                     sc.shape = client::SourceContainer::Shape::kCylinder;
                     sc.radius_m = a->cylinder[0];
                     sc.z_min_m = a->cylinder[1];
                     sc.z_max_m = a->cylinder[2];
                   } else {
                     sc.shape = client::SourceContainer::Shape::kPrism;
                     if (a->prism.size() % 2 != 0 || a->z.size() != 2) {
                       std::cerr << "stereoflowctl: container set: --prism needs x,y pairs and "
                                    "--z z_min_m,z_max_m\n";
                       return kExitUsage;
                     }
                     for (size_t i = 0; i < a->prism.size(); i += 2)
                       sc.polygon.push_back({a->prism[i], a->prism[i + 1]});
                     sc.z_min_m = a->z[0];
                     sc.z_max_m = a->z[1];
                   }
                   sc.spout = vec3(a->spout);
                   if (a->margin_px >= 0) sc.margin_px = a->margin_px;
                   if (a->margin_m >= 0) sc.margin_m = a->margin_m;
                   if (a->keep >= 0) sc.keep_radius_m = a->keep;
                   if (a->keep_len >= 0) sc.keep_length_m = a->keep_len;
                   if (!a->exit.empty()) sc.exit_velocity = vec3(a->exit);
                   return cmd_container_set(c(), sc);
                 }});
}

void add_pose(CLI::App& app, Subcommands& out) {
  struct Args {
    std::vector<double> values;
    int64_t t_ns = 0;
  };
  auto a = std::make_shared<Args>();
  auto* pose = app.add_subcommand("pose", "camera pose T_world_camera");
  pose->require_subcommand(1);
  auto* set = pose->add_subcommand(
      "set", "send a pose: 16 numbers, row-major 4x4, X_world = T * X_left_camera");
  set->add_option("values", a->values, "16 numbers")->required()->expected(16);
  set->add_option("--t-ns", a->t_ns, "capture-clock time the pose is valid at (0 = now)")
      ->capture_default_str();
  out.push_back({set, [a](const ClientRef& c) { return cmd_pose_set(c(), a->t_ns, a->values); }});
}

void add_params(CLI::App& app, Subcommands& out) {
  struct Args {
    std::vector<std::string> names, sets;
    bool yaml = false;
  };
  auto a = std::make_shared<Args>();
  auto* params = app.add_subcommand("params", "runtime tunables");
  params->require_subcommand(1);
  auto* get = params->add_subcommand("get", "list tunables (value, range, unit)");
  get->add_option("names", a->names, "only these names");
  get->add_flag("--yaml", a->yaml, "print the whole effective configuration as YAML");
  auto* set = params->add_subcommand("set", "change tunables, all or nothing");
  set->add_option("assignments", a->sets, "name=value ...")->required();
  out.push_back({get, [a](const ClientRef& c) { return cmd_params_get(c(), a->names, a->yaml); }});
  out.push_back({set, [a](const ClientRef& c) { return cmd_params_set(c(), a->sets); }});
}

void add_pause_resume(CLI::App& app, Subcommands& out) {
  auto* pause = app.add_subcommand("pause", "pause processing (capture keeps running)");
  auto* resume = app.add_subcommand("resume", "resume processing");
  out.push_back({pause, [](const ClientRef& c) { return cmd_pause(c(), true); }});
  out.push_back({resume, [](const ClientRef& c) { return cmd_pause(c(), false); }});
}

void add_record(CLI::App& app, Subcommands& out) {
  struct Args {
    std::string dir, format = "png";
    double seconds = 10, max_seconds = 0;
    uint64_t max_bytes = 0;
  };
  auto a = std::make_shared<Args>();
  auto* record = app.add_subcommand(
      "record", "record raw frames, timestamps and control requests into a sequence directory");
  record
      ->add_option("dir", a->dir,
                   "directory to create (relative: under the daemon's recordings dir)")
      ->required();
  record->add_option("--seconds", a->seconds, "how long (<= 0: until Ctrl-C)")
      ->capture_default_str();
  record->add_option("--format", a->format, "image format")
      ->check(CLI::IsMember({"png", "jpg"}))
      ->capture_default_str();
  record
      ->add_option(
          "--max-seconds", a->max_seconds,
          "the daemon stops the recording after this long (0: its service.recording_max_seconds)")
      ->check(CLI::NonNegativeNumber);
  record->add_option("--max-bytes", a->max_bytes,
                     "... after writing this many bytes (0: its service.recording_max_bytes)");
  out.push_back({record, [a](const ClientRef& c) {
                   return cmd_record(c(), a->dir, a->seconds, a->format, a->max_seconds,
                                     a->max_bytes);
                 }});
}

void add_fit_opening(CLI::App& app, Subcommands& out) {
  struct Args {
    client::OpeningRequest opening;
    std::vector<double> centre, pose;
  };
  auto a = std::make_shared<Args>();
  client::OpeningRequest& o = a->opening;
  auto* fit = app.add_subcommand("fit-opening",
                                 "fit the receiving container's opening (a circle) to the next "
                                 "pair; later flow summaries are then relative to it");
  fit->add_option("--radius", o.circle_radius_m, "rim radius, metres")->capture_default_str();
  fit->add_option("--centre", a->centre, "initial rim centre x y z (world, metres; axis up)")
      ->expected(3);
  fit->add_option("--pose", a->pose, "initial T_world_container instead: 16 numbers, row-major")
      ->expected(16)
      ->excludes("--centre");
  fit->add_option("--bound-translation", o.bound_translation_m, "± metres per axis")
      ->capture_default_str();
  fit->add_option("--bound-rotation", o.bound_rotation_rad, "± radians")->capture_default_str();
  fit->add_option("--bound-scale", o.bound_scale, "± relative rim size (< 0: fixed)")
      ->capture_default_str();
  fit->add_option("--wall", o.wall_m, "rim wall thickness, metres (0: estimated)")
      ->capture_default_str();
  o.pairs = 3;  // the CLI fits three pairs and reports their spread
  fit->add_option("--pairs", o.pairs, "successive pairs to fit and combine (1..10)")
      ->capture_default_str();
  out.push_back(
      {fit, [a](const ClientRef& c) {
         client::OpeningRequest& o = a->opening;
         if (a->pose.size() == 16) {
           std::copy(a->pose.begin(), a->pose.end(), o.t_world_container.begin());
         } else if (a->centre.size() == 3) {
           o.t_world_container[3] = a->centre[0];
           o.t_world_container[7] = a->centre[1];
           o.t_world_container[11] = a->centre[2];
         } else {
           std::cerr << "stereoflowctl: fit-opening: give --centre x y z or --pose (16 numbers)\n";
           return kExitUsage;
         }
         return cmd_fit_opening(c(), o);
       }});
}

void add_snapshot(CLI::App& app, Subcommands& out) {
  struct Args {
    std::string file, view = "auto";
  };
  auto a = std::make_shared<Args>();
  auto* snapshot = app.add_subcommand(
      "snapshot",
      "PNG of the next pair: camera views, flow images, flow points, ROI outline, "
      "3D views (paper Fig. 3)");
  snapshot->add_option("file", a->file, "output PNG")->required();
  snapshot
      ->add_option(
          "--view", a->view,
          "pouring (Fig. 3), depth-flow (motion vectors and tracked objects on the left image), "
          "or auto (depth-flow when the daemon runs that pipeline alone)")
      ->capture_default_str();
  out.push_back(
      {snapshot, [a](const ClientRef& c) { return cmd_snapshot(c(), a->file, a->view); }});
}

void add_watch_objects(CLI::App& app, Subcommands& out) {
  auto seconds = std::make_shared<double>(0);
  auto* watch_objects = app.add_subcommand(
      "watch-objects",
      "live table of the tracked moving objects and the avoidance direction (depth flow)");
  watch_objects->add_option("--seconds", *seconds, "stop after N seconds (default: until Ctrl-C)");
  out.push_back(
      {watch_objects, [seconds](const ClientRef& c) { return cmd_watch_objects(c(), *seconds); }});
}

void add_plot(CLI::App& app, Subcommands& out) {
  struct Args {
    PlotArgs plot;
    std::string target = "0,0,0", size = "960x540";
  };
  auto a = std::make_shared<Args>();
  PlotArgs& p = a->plot;
  auto* plot = app.add_subcommand(
      "plot", "PNG of the average flow x and y over time relative to a target (paper Fig. 4)");
  plot->add_option("file", p.file, "output PNG")->required();
  plot->add_option("--seconds", p.seconds, "collect live summaries this long")
      ->capture_default_str();
  plot->add_option("--results", p.results_csv,
                   "plot a results.csv of stereoflow-run instead of live data")
      ->check(CLI::ExistingFile);
  plot->add_option("--target", a->target, "e.g. the receiver opening's centre x,y,z (m)")
      ->check(kVec3)
      ->capture_default_str();
  plot->add_option("--radius-m", p.radius_m, "draw the receiver rim at +-R");
  plot->add_flag("--z", p.include_z, "also plot z");
  plot->add_option("--size", a->size, "image size WxH")->capture_default_str();
  plot->add_option("--title", p.title, "plot title");
  plot->add_option(
          "--what", p.what,
          "avg (the average flow position), landing (the stream model's landing point) or speed "
          "(its flow and exit speed); landing and speed are live only")
      ->check(CLI::IsMember({"avg", "landing", "speed"}))
      ->capture_default_str();
  out.push_back(
      {plot, [a](const ClientRef& c) {
         PlotArgs& p = a->plot;
         if (std::sscanf(a->size.c_str(), "%dx%d", &p.width, &p.height) != 2 || p.width < 200 ||
             p.height < 150) {
           std::cerr << "stereoflowctl: plot: --size must be WxH with W >= 200 and H >= 150\n";
           return kExitUsage;
         }
         p.target = vec3(a->target);
         return cmd_plot(c(), p);
       }});
}

}  // namespace

std::vector<Subcommand> add_subcommands(CLI::App& app) {
  Subcommands out;
  add_keygen(app, out);
  add_status_watch_latest(app, out);
  add_roi(app, out);
  add_container(app, out);
  add_pose(app, out);
  add_params(app, out);
  add_pause_resume(app, out);
  add_record(app, out);
  add_fit_opening(app, out);
  add_snapshot(app, out);
  add_watch_objects(app, out);
  add_plot(app, out);
  return out;
}

}  // namespace stereoflow::ctl
