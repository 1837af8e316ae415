// stereoflowctl's commands, one function each, driven by main.cpp's command line. Every
// command talks to the daemon only through stereoflow::Client.
#pragma once

#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "stereoflow/client.hpp"

namespace stereoflow::ctl {

/// Exit codes: 0 success, 1 the daemon failed or could not be reached, 2 bad usage.
constexpr int kExitOk = 0;
constexpr int kExitFailed = 1;
constexpr int kExitUsage = 2;

/// Prints a failed call as "stereoflowctl: <what>: CODE: message (field f)" to stderr, exit 1.
int fail(const std::string& what, const client::Error& e);

/// "x,y,z" -> Vec3; false when not three finite numbers.
bool parse_vec3(const std::string& s, client::Vec3& out);
/// "both" | "image" | "points".
bool parse_apply(const std::string& s, client::RoiApply& out);
/// "key=value" with a numeric value ("true"/"false" count as 1/0).
bool parse_param(const std::string& s, std::pair<std::string, double>& out);

std::string format_vec3(const client::Vec3& v, int decimals = 4);

/// JSON of a flow frame (header, summary, optionally points), one object.
std::string frame_json(const client::FlowFrame& f, bool with_points);
/// JSON of a status message.
std::string status_json(const client::Status& s);

int cmd_status(client::Client& c, bool json);
int cmd_latest(client::Client& c, bool json, bool points);
int cmd_set_roi(client::Client& c, const client::Roi& roi);
int cmd_clear_roi(client::Client& c);
int cmd_pose_set(client::Client& c, int64_t t_ns, const std::vector<double>& values);
int cmd_container_set(client::Client& c, const client::SourceContainer& container);
int cmd_container_clear(client::Client& c);
int cmd_container_pose(client::Client& c, int64_t t_ns, const std::vector<double>& values);
int cmd_params_get(client::Client& c, const std::vector<std::string>& names, bool yaml);
int cmd_params_set(client::Client& c, const std::vector<std::string>& assignments);
int cmd_pause(client::Client& c, bool pause);
/// Records for `seconds` (<= 0: until interrupted or a limit stops it); max_seconds / max_bytes
/// as StartRecording's (0: the daemon's limits).
int cmd_record(client::Client& c, const std::string& dir, double seconds, const std::string& format,
               double max_seconds = 0, uint64_t max_bytes = 0);
/// Writes a CURVE key pair, BASE.pub (0644) and BASE.secret (0600), as Z85 text (docs/service.md);
/// refuses to overwrite either. Exit 0, 1 when a file cannot be written.
int cmd_keygen(const std::string& base);

/// Live table (flow on/off, average position, count, rate), refreshed in place on a terminal,
/// one line per refresh otherwise. Stops after `seconds` (<= 0: until interrupted).
int cmd_watch(client::Client& c, double seconds, const client::Vec3& target);

/// A PNG of the next processed pair. `view`: "pouring" (the paper's Fig. 3 view), "depth-flow"
/// (motion vectors on the left image, tracked objects' boxes and ids) or "auto" (depth-flow
/// when the snapshot has no flow images, i.e. the daemon runs the depth-flow pipeline alone).
int cmd_snapshot(client::Client& c, const std::string& file, const std::string& view = "auto");

/// Live table of the tracked moving objects (id, position, velocity, speed, size, points,
/// confidence) and the avoidance direction; like watch. Stops after `seconds` (<= 0: until
/// interrupted); exit 1 when no objects message arrived.
int cmd_watch_objects(client::Client& c, double seconds);
/// fit-opening: exit 0 when fitted, 1 when the fit failed (reason printed).
int cmd_fit_opening(client::Client& c, const client::OpeningRequest& request);

struct PlotArgs {
  std::string file;
  std::string results_csv;  ///< empty: collect live summaries for `seconds`
  double seconds = 10;
  client::Vec3 target{0, 0, 0};
  double radius_m = 0;
  bool include_z = false;
  int width = 960, height = 540;
  std::string title;
  /// "avg": the average flow position; "landing": the stream model's landing point (the
  /// parcel leaving now); "speed": its flow speed at the landing plane and its exit speed.
  /// "landing" and "speed" are live only.
  std::string what = "avg";
};
/// The paper's Fig. 4 plot (average flow x and y over time relative to the target) as a PNG.
/// `c` is only used for live collection.
int cmd_plot(client::Client& c, const PlotArgs& args);

}  // namespace stereoflow::ctl
