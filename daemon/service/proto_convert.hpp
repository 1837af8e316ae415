// Conversions between the wire messages (proto/stereoflow/v1) and the pipeline's types, with
// the validation every incoming request goes through: errors name the field path.
#pragma once

#include <stdexcept>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/flow_summary.hpp"
#include "daemon/core/roi.hpp"
#include "daemon/core/source_container.hpp"
#include "daemon/core/stream_speed.hpp"
#include "stereoflow/v1/control.pb.h"
#include "stereoflow/v1/flow.pb.h"

namespace stereoflow {

/// A request that cannot be accepted: becomes Reply.error.
class RequestError : public std::runtime_error {
 public:
  RequestError(v1::Error::Code code, std::string field, const std::string& message)
      : std::runtime_error(field.empty() ? message : field + ": " + message),
        code_(code),
        field_(std::move(field)),
        message_(message) {}
  v1::Error::Code code() const { return code_; }
  const std::string& field() const { return field_; }
  const std::string& message() const { return message_; }

 private:
  v1::Error::Code code_;
  std::string field_;
  std::string message_;
};

/// Most volumes of each kind one SetRoi may carry (bounds the per-frame cost).
constexpr int kMaxRoiVolumes = 64;
/// Most entries one SetParams may carry (each tunable at most once; there are fewer).
constexpr int kMaxSetParams = 64;
/// Pose and odometry time stamps may be at most this far ahead of the daemon's clock
/// (CLOCK_MONOTONIC): a sample far in the future would make every later one "older" and be
/// refused, locking the stream out.
constexpr int64_t kMaxTimeAheadNs = 10'000'000'000LL;

/// Throws RequestError (OUT_OF_RANGE, `field`) when `t_ns` is later than `now_ns` +
/// kMaxTimeAheadNs.
void check_not_far_ahead(int64_t t_ns, int64_t now_ns, const std::string& field);

/// `text` with control characters and bytes >= 0x7f escaped (\n, \xNN), at most `max_len`
/// characters of it: request strings go through this before they are logged.
std::string printable(const std::string& text, size_t max_len = 200);

/// Converts and validates a SetRoi (field paths start with `path`, e.g. "set_roi"): required
/// vectors present, every number finite, enum values known, then roi_validate. Throws
/// RequestError. The version is left 0 (the caller assigns it).
Roi roi_from_proto(const v1::SetRoi& m, const std::string& path);
/// The ROI as a SetRoi (every volume with its own apply).
void roi_to_proto(const Roi& roi, v1::SetRoi& out);

/// Converts and validates a SetSourceContainer (a shape required, finite numbers, then
/// source_container_validate; absent margins take their defaults). Throws RequestError.
SourceContainerModel source_container_from_proto(const v1::SetSourceContainer& m,
                                                 const std::string& path);
void source_container_to_proto(const SourceContainerModel& c, v1::SetSourceContainer& out);

/// Validates a row-major 4x4 rigid transform (16 finite values, last row 0 0 0 1, orthonormal
/// rotation with det +1 within 1e-3, translation within `max_translation_m`). Throws
/// RequestError naming `path`.
cv::Matx44d pose_from_proto(const google::protobuf::RepeatedField<double>& m,
                            const std::string& path, double max_translation_m = 1e3);
void matx_to_proto(const cv::Matx44d& T, google::protobuf::RepeatedField<double>& out);

void summary_to_proto(const FlowSummary& s, v1::FlowSummary& out);
/// Every field of `out` (landing_plane "" and landing_inside_opening false: the caller that
/// knows the plane sets them).
void dynamics_to_proto(const FlowDynamics& d, v1::FlowDynamics& out);

/// Points as a PointCloud blob (x, y, z FLOAT32, stride 12, little-endian). Reuses `out`'s
/// string capacity.
void points_to_proto(const std::vector<cv::Point3f>& points, v1::PointCloud& out);

}  // namespace stereoflow
