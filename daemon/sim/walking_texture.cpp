#include "daemon/sim/walking_texture.hpp"

#include <cmath>

namespace stereoflow {
namespace {

uint32_t mix(uint32_t h) {
  h ^= h >> 16;
  h *= 0x7feb352dU;
  h ^= h >> 15;
  h *= 0x846ca68bU;
  h ^= h >> 16;
  return h;
}

float smooth(float x) { return x * x * (3.f - 2.f * x); }

}  // namespace

WalkingTexture::WalkingTexture(uint32_t seed, double fine_m, int octaves)
    : seed_(seed), fine_m_(fine_m), octaves_(octaves) {}

float WalkingTexture::lattice(int64_t i, int64_t j, uint32_t octave) const {
  const uint32_t h =
      mix(static_cast<uint32_t>(i) * 0x9E3779B1U ^ mix(static_cast<uint32_t>(j) + 0x85EBCA77U) ^
          mix(seed_ * 0xC2B2AE3DU + octave));
  return static_cast<float>(h & 0xFFFFFF) * (1.f / 16777215.f);
}

float WalkingTexture::at(double s, double t) const {
  float sum = 0.f, norm = 0.f;
  double scale = fine_m_;
  // Coarse octaves weigh more, like natural textures; the fine ones give stereo detail.
  float amp = 1.f;
  for (int o = 0; o < octaves_; ++o) {
    const double x = s / scale, y = t / scale;
    const double fx = std::floor(x), fy = std::floor(y);
    const int64_t i = static_cast<int64_t>(fx), j = static_cast<int64_t>(fy);
    const float ax = smooth(static_cast<float>(x - fx)), ay = smooth(static_cast<float>(y - fy));
    const uint32_t oc = static_cast<uint32_t>(o);
    const float v00 = lattice(i, j, oc), v10 = lattice(i + 1, j, oc);
    const float v01 = lattice(i, j + 1, oc), v11 = lattice(i + 1, j + 1, oc);
    const float v = (1.f - ay) * ((1.f - ax) * v00 + ax * v10) + ay * ((1.f - ax) * v01 + ax * v11);
    sum += amp * v;
    norm += amp;
    scale *= 2.0;
    amp *= 1.25f;
  }
  // Stretch the contrast back (averaging octaves compresses it towards 0.5).
  const float m = sum / norm;
  const float c = 0.5f + (m - 0.5f) * 2.2f;
  return c < 0.f ? 0.f : (c > 1.f ? 1.f : c);
}

}  // namespace stereoflow
