// A matched point pair on the rectified images, the output of flow stereo.
#pragma once

#include <vector>

namespace stereoflow {

/// A pixel of the rectified left image and its disparity: the right image's match is at
/// (u - disparity, v). Sub-pixel where the stereo stage refines.
struct StereoMatch {
  float u = 0.f;
  float v = 0.f;
  float disparity = 0.f;
};

using StereoMatches = std::vector<StereoMatch>;

}  // namespace stereoflow
