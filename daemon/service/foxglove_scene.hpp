// The Foxglove /scene channel (foxglove.SceneUpdate, docs/protocol.md "Foxglove WebSocket"):
// the ROI volumes, exclusions, source container and fitted opening in force (read from the
// ServiceState, rebuilt only when one of their versions changes), plus the average flow
// position and the predicted landing point of one summary. Used on the Foxglove thread only.
#pragma once

#include <cstdint>
#include <memory>
#include <string>

#include "daemon/service/service_state.hpp"
#include "foxglove/SceneUpdate.pb.h"
#include "stereoflow/v1/flow.pb.h"

namespace stereoflow {

class FoxgloveScene {
 public:
  explicit FoxgloveScene(const ServiceState& state) : state_(state) {}

  /// True when the ROI, the source container or the opening changed since the last update().
  bool changed() const;
  /// The whole scene at `t_ns` (the volumes in force; with `summary`, its average position
  /// and landing point) serialized into `out`.
  void update(int64_t t_ns, const v1::FlowSummary* summary, std::string& out);

  /// Entity ids: "roi" (cones and boxes), "exclusions", "source_container", "opening",
  /// "flow" (average position, landing point).
  static constexpr const char* kFrame = "world";

 private:
  void rebuild_volumes(int64_t t_ns);

  const ServiceState& state_;
  uint64_t roi_v_ = ~uint64_t{0}, container_v_ = ~uint64_t{0};
  std::shared_ptr<const ServiceState::Opening> opening_;
  bool built_ = false;
  foxglove::SceneUpdate volumes_;  // the static part, rebuilt on change
  foxglove::SceneUpdate flow_;     // reused per update
  std::string volumes_bytes_, flow_bytes_;
};

}  // namespace stereoflow
