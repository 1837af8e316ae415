// Procedural surface texture for the walking-people scene: multi-octave value noise on a
// surface's 2D coordinates, so texture sticks to surfaces (and to walking people) and stereo
// and flow have something to match at every distance.
#pragma once

#include <cstdint>

namespace stereoflow {

/// Deterministic value noise in [0, 1] over surface coordinates in metres.
class WalkingTexture {
 public:
  /// `seed` picks the pattern; `fine_m` is the finest feature size (m); octaves double it.
  explicit WalkingTexture(uint32_t seed = 1, double fine_m = 0.012, int octaves = 5);
  /// Texture value at surface coordinates (s, t) in metres.
  float at(double s, double t) const;

 private:
  float lattice(int64_t i, int64_t j, uint32_t octave) const;
  uint32_t seed_;
  double fine_m_;
  int octaves_;
};

}  // namespace stereoflow
