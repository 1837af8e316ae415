// Protobuf schemas as self-describing data, for MCAP files and the Foxglove WebSocket server.
#pragma once

#include <string>

namespace stereoflow {

/// The serialized FileDescriptorSet of a message type compiled into this program (e.g.
/// "foxglove.PointCloud"): its file and every file it imports, each after its imports.
/// Throws std::runtime_error for an unknown type.
std::string file_descriptor_set(const std::string& full_message_name);

}  // namespace stereoflow
