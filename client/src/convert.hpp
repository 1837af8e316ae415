// Translation between the wire messages (stereoflow.v1) and the client's plain types. Private
// to the client library: the public headers never see protobuf.
#pragma once

#include <string>

#include "stereoflow/client_types.hpp"
#include "stereoflow/v1/control.pb.h"
#include "stereoflow/v1/depth_flow.pb.h"
#include "stereoflow/v1/flow.pb.h"
#include "stereoflow/v1/status.pb.h"

namespace stereoflow::client::detail {

FlowHeader from_proto(const v1::Header& h);
FlowSummary from_proto(const v1::FlowSummary& s);
Status from_proto(const v1::Status& s);
ParamInfo from_proto(const v1::ParamInfo& p);
RecordingState from_proto(const v1::RecordingReply& r);
Roi from_proto(const v1::SetRoi& r);

/// Decodes a PointCloud by its declared fields (x, y, z as FLOAT32 or FLOAT64 at any offset),
/// not by assuming the daemon's layout. Returns false with `error` set when the blob does not
/// match its description.
bool decode_points(const v1::PointCloud& cloud, std::vector<Point3f>& out, std::string& error);

/// Reads the named fields (FLOAT32 or FLOAT64, any offset) of every point into `out`
/// (count * n_names floats, point-major). False with `error` (prefixed by `what`) when the blob
/// does not match its description.
bool decode_fields(const v1::PointCloud& cloud, const char* const* names, size_t n_names,
                   const char* what, std::vector<float>& out, size_t& count, std::string& error);

/// Depth-flow messages; the grid decoded by its declared fields.
bool from_proto(const v1::DepthFlowFrame& f, DepthFlowUpdate& out, std::string& error);
ObjectsMessage from_proto(const v1::ObjectsFrame& f);
AvoidanceMessage from_proto(const v1::AvoidanceMsg& a);

/// A FlowFrame; false with `error` set when its points do not decode.
bool from_proto(const v1::FlowFrame& f, FlowFrame& out, std::string& error);

void to_proto(const Roi& roi, v1::SetRoi& out);
void to_proto(const SourceContainer& c, v1::SetSourceContainer& out);

/// A mono8 Image (an image that was not sent decodes as empty); `what` names it in errors.
bool from_proto(const v1::Image& img, Image& out, const char* what, std::string& error);
/// A SnapshotReply; false with `error` set when an image or matrix is malformed.
bool from_proto(const v1::SnapshotReply& s, Snapshot& out, std::string& error);

/// The client-side code for a wire Error.Code (numbers are shared).
ErrorCode from_proto(v1::Error::Code code);

}  // namespace stereoflow::client::detail
