// The fitted opening's rim as world points, for drawing it (snapshot PNG, Foxglove's /scene).
#pragma once

#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/opening_fit.hpp"

namespace stereoflow {

/// The rim of a fitted opening in the world: the polyline scaled by fit.scale about its centre
/// and moved by fit.T_world_container.
std::vector<cv::Point3d> opening_rim_world(const OpeningShape& shape, const OpeningFit& fit);

}  // namespace stereoflow
