#include "daemon/core/falling_texture.hpp"

#include <algorithm>
#include <climits>
#include <cmath>
#include <cstdlib>

#include "daemon/core/input_error.hpp"

namespace stereoflow {

namespace {
constexpr int kGainShift = 10;  // fixed-point exposure gain, x1024

// Σ_k |B(p + o_k) − g·A(p + o_k − δ)| in x16 gray levels x1024.
inline int strip_sad(const int16_t* b, const int16_t* a, const int* off, int n, int dlin, int gq) {
  int e = 0;
  for (int k = 0; k < n; ++k) {
    const int o = off[k];
    e += std::abs((static_cast<int>(b[o]) << kGainShift) - gq * a[o - dlin]);
  }
  return e;
}
}  // namespace

void FallingTexture::validate(const Params& p) {
  if (p.min_px < 1) throw InputError("fall.min_px", "must be >= 1");
  if (p.max_px < p.min_px || p.max_px > 100)
    throw InputError("fall.max_px", "must be in [min_px, 100]");
  if (!(p.fan_deg >= 0 && p.fan_deg <= 90)) throw InputError("fall.fan_deg", "must be in [0, 90]");
  if (p.strip_px < 3 || p.strip_px > 31 || p.strip_px % 2 == 0)
    throw InputError("fall.strip_px", "must be odd, in [3, 31]");
  if (p.near_px < 0 || p.near_px >= p.min_px)
    throw InputError("fall.near_px", "must be in [0, min_px)");
  if (!(p.ratio > 0 && p.ratio <= 1)) throw InputError("fall.ratio", "must be in (0, 1]");
  if (!(p.change_sigma >= 0)) throw InputError("fall.change_sigma", "must be >= 0");
  if (p.steady_frames < 1 || p.steady_frames > kRing)
    throw InputError("fall.steady_frames", "must be in [1, 4]");
  if (p.min_mask_px < 1) throw InputError("fall.min_mask_px", "must be >= 1");
  if (p.block_px < 4 || p.block_px > 64) throw InputError("fall.block_px", "must be in [4, 64]");
  if (p.reach_px < 0) throw InputError("fall.reach_px", "must be >= 0");
  if (p.memory_frames < 1 || p.memory_frames > 254)
    throw InputError("fall.memory_frames", "must be in [1, 254]");
  if (p.min_blocks < 1) throw InputError("fall.min_blocks", "must be >= 1");
}

FallingTexture::FallingTexture(cv::Size image_size, const Params& p) : size_(image_size) {
  set_params(p);
}

void FallingTexture::set_params(const Params& p) {
  validate(p);
  const bool restart = age_.empty() || p.block_px != params_.block_px ||
                       p.min_px != params_.min_px || p.max_px != params_.max_px ||
                       p.fan_deg != params_.fan_deg || p.strip_px != params_.strip_px ||
                       p.near_px != params_.near_px;
  params_ = p;
  if (!p.enabled) {
    // Off: no buffers (and nothing in the saved state).
    for (auto* v : {&age_, &frames_, &changed_, &falling_, &open_}) std::vector<uint8_t>().swap(*v);
    for (auto* v : {&cand_, &strip_, &extent_, &count_, &best_r_, &best_x_})
      std::vector<int>().swap(*v);
    std::vector<uint16_t>().swap(acc_);
    return;
  }
  if (!restart) return;
  bw_ = (size_.width + p.block_px - 1) / p.block_px;
  bh_ = (size_.height + p.block_px - 1) / p.block_px;
  const size_t n = static_cast<size_t>(bw_) * static_cast<size_t>(bh_);
  age_.assign(n, 255);
  cand_.assign(n, -1);
  strip_.assign(n * static_cast<size_t>(p.strip_px), 0);
  extent_.assign(n * 4, 0);
  frames_.assign(n, 0);
  changed_.assign(n, 0);
  count_.assign(n, 0);
  best_r_.assign(n, 0);
  best_x_.assign(n, 0);
  falling_.assign(n, 0);
  open_.assign(n, 0);
  build_fan();
}

void FallingTexture::reset() {
  std::fill(age_.begin(), age_.end(), 255);
  std::fill(cand_.begin(), cand_.end(), -1);
}

void FallingTexture::set_gravity_direction_px(cv::Vec2f down) {
  const float n = std::hypot(down[0], down[1]);
  const cv::Vec2f d = n > 0 ? cv::Vec2f(down[0] / n, down[1] / n) : cv::Vec2f(0, 1);
  if (d == down_) return;
  down_ = d;
  if (params_.enabled) build_fan();
  std::fill(cand_.begin(), cand_.end(), -1);  // other displacements: every block starts afresh
}

// Every integer displacement of the fan; the costs of a block: one per displacement, then one
// per small motion.
void FallingTexture::build_fan() {
  fan_.clear();
  const int r = params_.max_px;
  const double cos_fan = std::cos(params_.fan_deg * CV_PI / 180.0);
  for (int dy = -r; dy <= r; ++dy) {
    for (int dx = -r; dx <= r; ++dx) {
      const double len = std::hypot(dx, dy);
      if (len < params_.min_px || len > params_.max_px) continue;
      if (dx * down_[0] + dy * down_[1] < cos_fan * len - 1e-9) continue;
      fan_.emplace_back(dx, dy);
    }
  }
  const size_t nn = static_cast<size_t>((2 * params_.near_px + 1) * (2 * params_.near_px + 1));
  costs_ = fan_.size() + nn;
  acc_.assign(static_cast<size_t>(bw_) * static_cast<size_t>(bh_) * costs_, 0);
  std::fill(cand_.begin(), cand_.end(), -1);
}

// A block starts on `pixel`: its strip runs along the local line of motion pixels (their
// principal axis within kAxisRadius: a stream's axis, along which its texture moves, even where
// the stream is too faint for the image's own gradients to show it), snapped into the fan.
void FallingTexture::start_block(size_t k, const cv::Mat& mask, int pixel) {
  const int w = size_.width, h = size_.height;
  const int x = pixel % w, y = pixel / w;
  constexpr int kAxisRadius = 8;
  double n0 = 0, mx = 0, my = 0, mxx = 0, mxy = 0, myy = 0;
  for (int yy = std::max(0, y - kAxisRadius); yy <= std::min(h - 1, y + kAxisRadius); ++yy) {
    const uint8_t* m = mask.ptr<uint8_t>(yy);
    for (int xx = std::max(0, x - kAxisRadius); xx <= std::min(w - 1, x + kAxisRadius); ++xx) {
      if (!m[xx]) continue;
      const double u = xx - x, v = yy - y;
      n0 += 1;
      mx += u;
      my += v;
      mxx += u * u;
      mxy += u * v;
      myy += v * v;
    }
  }
  double lx = down_[0], ly = down_[1];
  if (n0 >= 3) {
    mx /= n0;
    my /= n0;
    const double cxx = mxx / n0 - mx * mx, cxy = mxy / n0 - mx * my, cyy = myy / n0 - my * my;
    const double th = 0.5 * std::atan2(2 * cxy, cxx - cyy);  // the major axis
    lx = std::cos(th);
    ly = std::sin(th);
  }
  if (lx * down_[0] + ly * down_[1] < 0) {
    lx = -lx;
    ly = -ly;
  }
  // Snap into the fan.
  const double fan = params_.fan_deg * CV_PI / 180.0;
  const double g = std::atan2(down_[1], down_[0]);
  double rel = std::remainder(std::atan2(ly, lx) - g, 2 * CV_PI);
  rel = std::clamp(rel, -fan, fan);
  lx = std::cos(g + rel);
  ly = std::sin(g + rel);
  const int n = params_.strip_px, half = n / 2;
  int* off = &strip_[k * static_cast<size_t>(n)];
  int* ext = &extent_[k * 4];
  ext[0] = ext[1] = ext[2] = ext[3] = 0;
  for (int i = -half; i <= half; ++i) {
    const int ox = static_cast<int>(std::lround(i * lx)),
              oy = static_cast<int>(std::lround(i * ly));
    off[i + half] = oy * w + ox;
    ext[0] = std::min(ext[0], ox);
    ext[1] = std::max(ext[1], ox);
    ext[2] = std::min(ext[2], oy);
    ext[3] = std::max(ext[3], oy);
  }
  cand_[k] = pixel;
  frames_[k] = 0;
  changed_[k] = 0;
}

// Folds this frame's costs of block k into its running means and decides whether it falls.
bool FallingTexture::test_block(size_t k, const int16_t* b, const int16_t* a, int gq, int need) {
  const int n = params_.strip_px, w = size_.width, h = size_.height;
  const int x = cand_[k] % w, y = cand_[k] / w;
  const int* off = &strip_[k * static_cast<size_t>(n)];
  const int* ext = &extent_[k * 4];
  const int np = params_.near_px;
  // The strip and its small motions must lie inside the image.
  if (x + ext[0] - np < 0 || x + ext[1] + np >= w || y + ext[2] - np < 0 || y + ext[3] + np >= h)
    return false;
  const int16_t* bp = b + cand_[k];
  const int16_t* ap = a + cand_[k];
  uint16_t* acc = &acc_[k * costs_];
  const bool first = frames_[k] == 0;
  auto fold = [first](uint16_t& c, int e) {
    e = std::min(kCostMax, e >> kCostShift);
    c = static_cast<uint16_t>(first ? e : c + ((e - c) >> 2));  // weight 1/4 per frame
  };
  uint16_t best = UINT16_MAX;
  for (size_t i = 0; i < fan_.size(); ++i) {
    const cv::Point d = fan_[i];
    int e = INT_MAX;
    if (x + ext[0] - std::max(d.x, 0) >= 0 && x + ext[1] - std::min(d.x, 0) < w &&
        y + ext[2] - std::max(d.y, 0) >= 0 && y + ext[3] - std::min(d.y, 0) < h)
      e = strip_sad(bp, ap, off, n, d.y * w + d.x, gq);
    fold(acc[i], e);
    best = std::min(best, acc[i]);
  }
  uint16_t* nacc = acc + fan_.size();
  int near_now = INT_MAX;
  uint16_t near = UINT16_MAX;
  size_t j = 0;
  for (int dy = -np; dy <= np; ++dy) {
    for (int dx = -np; dx <= np; ++dx, ++j) {
      const int e = strip_sad(bp, ap, off, n, dy * w + dx, gq);
      near_now = std::min(near_now, e);
      fold(nacc[j], e);
      near = std::min(near, nacc[j]);
    }
  }
  frames_[k] = static_cast<uint8_t>(std::min(frames_[k] + 1, 255));
  // Changed: no small motion explains this frame at this pixel within the noise.
  const bool changed = near_now > need;
  changed_[k] = static_cast<uint8_t>(((changed_[k] << 1) | (changed ? 1 : 0)) & ((1 << kRing) - 1));
  int changes = 0;
  for (int f = 0; f < kRing; ++f) changes += (changed_[k] >> f) & 1;
  return changed && changes >= params_.steady_frames && best < kCostMax &&
         static_cast<double>(best) <= params_.ratio * near;
}

void FallingTexture::process(const cv::Mat& prev16, const cv::Mat& curr16, float gain,
                             float noise_a, float noise_b, float noise_floor, cv::Mat& mask) {
  stats_ = Stats{};
  if (!params_.enabled) return;
  CV_Assert(prev16.type() == CV_16SC1 && curr16.type() == CV_16SC1 && mask.type() == CV_8UC1);
  CV_Assert(prev16.size() == size_ && curr16.size() == size_ && mask.size() == size_);
  CV_Assert(prev16.isContinuous() && curr16.isContinuous());
  const int w = size_.width, h = size_.height, bs = params_.block_px;
  const int gq = static_cast<int>(std::lround(gain * (1 << kGainShift)));
  const int16_t* a = prev16.ptr<int16_t>(0);
  const int16_t* b = curr16.ptr<int16_t>(0);
  // Per block: motion pixels and the one with the largest change.
  std::fill(count_.begin(), count_.end(), 0);
  std::fill(best_r_.begin(), best_r_.end(), -1);
  for (int y = 0; y < h; ++y) {
    const uint8_t* m = mask.ptr<uint8_t>(y);
    const int16_t* br = b + static_cast<size_t>(y) * static_cast<size_t>(w);
    const int16_t* ar = a + static_cast<size_t>(y) * static_cast<size_t>(w);
    const size_t row = static_cast<size_t>(y / bs) * static_cast<size_t>(bw_);
    for (int x = 0; x < w; ++x) {
      if (!m[x]) continue;
      const size_t k = row + static_cast<size_t>(x / bs);
      ++count_[k];
      const int r = std::abs((static_cast<int>(br[x]) << kGainShift) - gq * ar[x]);
      if (r > best_r_[k]) {
        best_r_[k] = r;
        best_x_[k] = y * w + x;
      }
    }
  }
  // Each block keeps its pixel while it has motion, so that a steady stream's costs there add
  // up over the frames.
  int falling = 0;
  const float f2 = noise_floor * noise_floor;
  for (size_t k = 0; k < count_.size(); ++k) {
    falling_[k] = 0;
    if (count_[k] < params_.min_mask_px) {
      cand_[k] = -1;
      continue;
    }
    if (cand_[k] < 0) start_block(k, mask, best_x_[k]);
    ++stats_.tested_blocks;
    const float ib = b[cand_[k]] * (1.f / 16);
    const float sigma = std::sqrt(std::max(noise_a + noise_b * ib, f2));
    const double need = static_cast<double>(params_.change_sigma) * sigma * 16.0 *
                        (1 << kGainShift) * params_.strip_px;
    if (test_block(k, b, a, gq, static_cast<int>(std::min(need, 2.0e9)))) {
      falling_[k] = 1;
      ++falling;
    }
  }
  if (falling < params_.min_blocks) {
    std::fill(falling_.begin(), falling_.end(), 0);
    falling = 0;
  }
  stats_.falling_blocks = falling;
  bool any_open = false;
  for (size_t k = 0; k < age_.size(); ++k) {
    age_[k] = falling_[k] ? 0 : static_cast<uint8_t>(std::min(age_[k] + 1, 255));
    any_open = any_open || age_[k] < params_.memory_frames;
  }
  // Blocks within reach of a recent falling block stay open.
  const int reach = (params_.reach_px + bs - 1) / bs;
  std::fill(open_.begin(), open_.end(), 0);
  if (any_open) {
    for (int by = 0; by < bh_; ++by) {
      for (int bx = 0; bx < bw_; ++bx) {
        if (age_[static_cast<size_t>(by * bw_ + bx)] >= params_.memory_frames) continue;
        for (int yy = std::max(0, by - reach); yy <= std::min(bh_ - 1, by + reach); ++yy) {
          uint8_t* o = &open_[static_cast<size_t>(yy * bw_)];
          std::fill(o + std::max(0, bx - reach), o + std::min(bw_ - 1, bx + reach) + 1, 1);
        }
      }
    }
  }
  // Clear the motion of the other blocks.
  for (int by = 0; by < bh_; ++by) {
    for (int bx = 0; bx < bw_; ++bx) {
      const size_t k = static_cast<size_t>(by * bw_ + bx);
      if (open_[k] || count_[k] == 0) continue;
      stats_.cleared_pixels += count_[k];
      const int x0 = bx * bs, x1 = std::min(w, x0 + bs);
      for (int y = by * bs; y < std::min(h, (by + 1) * bs); ++y) {
        uint8_t* m = mask.ptr<uint8_t>(y);
        std::fill(m + x0, m + x1, 0);
      }
    }
  }
}

}  // namespace stereoflow
