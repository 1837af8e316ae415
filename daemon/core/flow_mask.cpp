#include "daemon/core/flow_mask.hpp"

#include <algorithm>
#include <cmath>
#include <string>
#include <type_traits>

#include "daemon/core/input_error.hpp"
#include "daemon/core/simd_clones.hpp"

namespace stereoflow {

namespace {

void check_range(const char* key, int v, int lo, int hi) {
  if (v < lo || v > hi) {
    throw InputError(key, "must be in [" + std::to_string(lo) + ", " + std::to_string(hi) +
                              "], got " + std::to_string(v));
  }
}

// Per-row loops, vectorised (simd_clones.hpp).
STEREOFLOW_CLONES void combine_row(const uint8_t* __restrict s, const uint8_t* __restrict wk,
                                   const uint8_t* __restrict l, uint8_t* __restrict o, int w,
                                   bool confirm) {
  if (confirm) {
    for (int x = 0; x < w; ++x) o[x] = static_cast<uint8_t>(s[x] | (l[x] & wk[x]));
  } else {
    for (int x = 0; x < w; ++x) o[x] = static_cast<uint8_t>(s[x] | l[x]);
  }
}

// The temporal OR over the last `len` masks as an age counter: frames since last set (255 =
// never), OR = age < len.
STEREOFLOW_CLONES void age_row(const uint8_t* __restrict m, uint8_t* __restrict a,
                               uint8_t* __restrict o, int w, uint8_t len) {
  // Branch-free byte arithmetic (0/1 flags negated to 0/255 masks) so that GCC vectorises.
  for (int x = 0; x < w; ++x) {
    const uint8_t next = static_cast<uint8_t>(a[x] + static_cast<uint8_t>(a[x] != 255));
    const uint8_t age =
        static_cast<uint8_t>(next & static_cast<uint8_t>(-static_cast<int>(m[x] == 0)));
    a[x] = age;
    o[x] = static_cast<uint8_t>(-static_cast<int>(age < len));
  }
}

// support = 255 where the motion mask is full motion (255: not vacated), else 0.
STEREOFLOW_CLONES void support_row(const uint8_t* __restrict m, uint8_t* __restrict s, int w) {
  for (int x = 0; x < w; ++x) s[x] = static_cast<uint8_t>(-static_cast<int>(m[x] == 255));
}

// f = f where keep (0/255), else 0.
STEREOFLOW_CLONES void and_row(const uint8_t* __restrict k, uint8_t* __restrict f, int w) {
  for (int x = 0; x < w; ++x) f[x] = static_cast<uint8_t>(f[x] & k[x]);
}

}  // namespace

FlowMask::Params FlowMask::paper_preset() {
  Params p;
  p.cue = Cue::kLucasKanade;
  p.lk_window = 3;
  p.speed_threshold_px = 5.0f;
  p.open_iterations = 1;
  p.temporal_length = 5;
  p.dilate1_iterations = 6;
  p.erode_iterations = 8;
  p.dilate2_iterations = 10;
  p.vertical_kernel = 20;
  p.hold.enabled = false;               // not in the paper
  p.fall.enabled = false;               // not in the paper (and only the change cues run it)
  p.flow_needs_current_motion = false;  // not in the paper
  return p;
}

void FlowMask::validate(const Params& p) {
  if (p.lk_window != 3 && p.lk_window != 5) {
    throw InputError("lk_window", "must be 3 or 5, got " + std::to_string(p.lk_window));
  }
  if (!(p.speed_threshold_px >= 0)) throw InputError("speed_threshold_px", "must be >= 0");
  if (!(p.lk_confirm_sigma >= 0)) throw InputError("lk_confirm_sigma", "must be >= 0");
  check_range("open_iterations", p.open_iterations, 0, 50);
  // The temporal OR is an age counter that saturates at 255.
  check_range("temporal_length", p.temporal_length, 1, 254);
  check_range("dilate1_iterations", p.dilate1_iterations, 0, 200);
  check_range("erode_iterations", p.erode_iterations, 0, 200);
  check_range("dilate2_iterations", p.dilate2_iterations, 0, 200);
  check_range("vertical_kernel", p.vertical_kernel, 1, 1000);
  check_range("recent_sustained_frames", p.recent_sustained_frames, 0, 16);
  StreamHold::validate(p.hold);
  FallingTexture::validate(p.fall);
}

FlowMask::FlowMask(cv::Size image_size, const Params& p)
    : size_(image_size),
      params_(p),
      lk_(DenseLucasKanade::Params{p.lk_window}),
      cue_(image_size, p.change),
      hold_(image_size, p.hold),
      fall_(image_size, p.fall) {
  validate(p);
  prev_.create(size_, CV_8UC1);
  lk_mask_.create(size_, CV_8UC1);
  age_.create(size_, CV_8UC1);
  or_.create(size_, CV_8UC1);
  closed_.create(size_, CV_8UC1);
  flw4_.create(size_, CV_8UC1);
  support_.create(size_, CV_8UC1);
  supported_.create(size_, CV_8UC1);
  support_components_.reserve(size_);
  reset();
}

void FlowMask::set_params(const Params& p) {
  validate(p);
  cue_.set_params(p.change);
  hold_.set_params(p.hold);
  fall_.set_params(p.fall);
  const bool restart = p.cue != params_.cue || p.lk_window != params_.lk_window ||
                       p.temporal_length != params_.temporal_length;
  if (p.lk_window != params_.lk_window)
    lk_ = DenseLucasKanade(DenseLucasKanade::Params{p.lk_window});
  params_ = p;
  if (restart) reset();
}

void FlowMask::reset() {
  have_prev_ = false;
  age_.setTo(255);   // "never set": the OR of no history is empty
  closed_.setTo(0);  // the hold reads the previous frame's flow region...
  or_.setTo(0);      // ...and temporal OR
  cue_.reset();
  hold_.reset();
  fall_.reset();
}

namespace {
// SEQ/state/<side>.bin: "SFST", format version, image width and height, then the members.
constexpr uint32_t kStateMagic = 0x54534653u;  // "SFST" little-endian
// 2: the hold's camera drift; 3: its background's frame counts; 4: the falling-texture ages;
// 5: the hold's vacated stamps
constexpr uint32_t kStateVersion = 5;
}  // namespace

template <typename Archive>
void FlowMask::state_io(Archive& a) {
  a.io(prev_);
  a.io(lk_mask_);
  a.io(age_);
  a.io(or_);
  a.io(closed_);
  a.io(flw4_);
  a.io(have_prev_);
  if constexpr (std::is_same_v<Archive, StateReader>) {
    cue_.load_state(a);
    hold_.load_state(a);
  } else {
    cue_.save_state(a);
    hold_.save_state(a);
  }
  fall_.state_io(a);
}

size_t FlowMask::state_bytes() const {
  StateSizer n;
  const_cast<FlowMask*>(this)->state_io(n);
  return n.bytes() + 4 * sizeof(uint32_t);
}

void FlowMask::save_state(std::vector<uint8_t>& out) const {
  auto* self = const_cast<FlowMask*>(this);
  out.clear();
  out.reserve(state_bytes());
  StateWriter w(out);
  w.io(kStateMagic);
  w.io(kStateVersion);
  w.io(static_cast<int32_t>(size_.width));
  w.io(static_cast<int32_t>(size_.height));
  self->state_io(w);
}

void FlowMask::load_state(const std::vector<uint8_t>& bytes, const std::string& what) {
  StateReader r(bytes.data(), bytes.size(), what);
  uint32_t magic = 0, version = 0;
  int32_t w = 0, h = 0;
  r.io(magic);
  r.io(version);
  if (magic != kStateMagic) throw InputError(what, "not a stereoflow flow state file");
  if (version != kStateVersion)
    throw InputError(what, "flow state version " + std::to_string(version) + ", this build reads " +
                               std::to_string(kStateVersion));
  r.io(w);
  r.io(h);
  if (w != size_.width || h != size_.height)
    throw InputError(what, "flow state of " + std::to_string(w) + "x" + std::to_string(h) +
                               " images, the sequence has " + std::to_string(size_.width) + "x" +
                               std::to_string(size_.height));
  state_io(r);
  r.finish();
}

void FlowMask::set_gravity_direction_px(cv::Vec2f down) {
  cue_.set_gravity_direction_px(down);
  fall_.set_gravity_direction_px(down);
  // The hold measures its seeds along the unit direction; none set: straight down the image.
  const float n = std::hypot(down[0], down[1]);
  down_ = n > 0 ? cv::Vec2f(down[0] / n, down[1] / n) : cv::Vec2f(0, 1);
}

void FlowMask::process(const cv::Mat& gray, int64_t t_ns, int64_t sequence, FlowImage& out) {
  if (gray.empty() || gray.type() != CV_8UC1 || gray.size() != size_) {
    throw InputError("FlowMask", "frame must be CV_8UC1 of " + std::to_string(size_.width) + "x" +
                                     std::to_string(size_.height) + ", got " +
                                     std::to_string(gray.cols) + "x" + std::to_string(gray.rows));
  }
  out.t_ns = t_ns;
  out.sequence = sequence;
  out.flow.create(size_, CV_8UC1);
  out.recent.create(size_, CV_8UC1);
  const bool use_lk = params_.cue != Cue::kChange;
  const bool use_change = params_.cue != Cue::kLucasKanade;
  bool ready = have_prev_;
  if (use_change) {
    const float weak = params_.cue == Cue::kCombined ? params_.lk_confirm_sigma : 0.f;
    ready = cue_.process(gray, weak) && ready;
  }
  if (!ready) {
    gray.copyTo(prev_);
    have_prev_ = true;
    out.flow.setTo(0);
    out.recent.setTo(0);
    return;
  }
  if (use_lk) {
    lk_.speed_mask(prev_, gray, params_.speed_threshold_px, lk_mask_);
    // Only LK reads the previous frame (a change of cue resets, so prev_ is refilled first).
    gray.copyTo(prev_);
  }

  // The per-frame motion mask is built in out.recent, which the chain reads.
  cv::Mat& motion = out.recent;
  switch (params_.cue) {
    case Cue::kLucasKanade: {
      // (A) I_flw2 = dilate(erode(I_flw1)).
      const int n = params_.open_iterations;
      morph_.erode(lk_mask_, motion, n, n);
      morph_.dilate(motion, motion, n, n);
      break;
    }
    case Cue::kChange:
      cue_.clean(cue_.strong(), motion);
      break;
    case Cue::kCombined: {
      const cv::Mat& strong = cue_.strong();
      const cv::Mat& weak = cue_.weak();
      const bool confirm = params_.lk_confirm_sigma > 0;
      for (int y = 0; y < size_.height; ++y) {
        combine_row(strong.ptr<uint8_t>(y), weak.ptr<uint8_t>(y), lk_mask_.ptr<uint8_t>(y),
                    motion.ptr<uint8_t>(y), size_.width, confirm);
      }
      cue_.clean(motion);
      break;
    }
  }
  if (use_change) {
    const MotionCue::Stats& st = cue_.stats();
    // Motion counts only where texture is seen falling (before the hold seeds from it).
    fall_.process(cue_.smoothed_previous(), cue_.smoothed(),
                  params_.change.compensate_gain ? st.gain : 1.f, st.noise_a, st.noise_b,
                  params_.change.noise_floor, motion);
    StreamHold::RigidBlocks rigid;
    if (params_.change.reject_rigid) {
      rigid.hold = &cue_.rigid_hold();
      rigid.cols = cue_.block_cols();
      rigid.rows = cue_.block_rows();
      rigid.block_px = params_.change.rigid_block_px;
    }
    hold_.process(cue_.smoothed(), cue_.smoothed_previous(), st.noise_a, st.noise_b, st.noise_c,
                  params_.change.compensate_gain ? st.gain : 1.f, st.shift_px, closed_, or_, down_,
                  rigid, motion);
  }
  build_chain(motion, out);
  // After the chain read it: the motion that shows the background now is kept for detection
  // (the OR, the flow image) but marked, so that no point position is taken there.
  if (use_change) hold_.mark_vacated(out.recent);
  // recent: this frame's positions, without the sustained pixels that are only a trace.
  if (use_change) cue_.drop_stale_sustained(motion, params_.recent_sustained_frames);
  if (use_change && params_.flow_needs_current_motion) keep_supported_flow(out);
}

void FlowMask::keep_supported_flow(FlowImage& out) {
  for (int y = 0; y < size_.height; ++y)
    support_row(out.recent.ptr<uint8_t>(y), support_.ptr<uint8_t>(y), size_.width);
  support_components_.filter(support_, out.flow, 1, supported_);
  for (int y = 0; y < size_.height; ++y)
    and_row(supported_.ptr<uint8_t>(y), out.flow.ptr<uint8_t>(y), size_.width);
}

void FlowMask::build_chain(const cv::Mat& motion, FlowImage& out) {
  // (B) temporal OR over the last L masks, as the age (frames since last set) < L.
  const auto len = static_cast<uint8_t>(params_.temporal_length);
  for (int y = 0; y < size_.height; ++y) {
    age_row(motion.ptr<uint8_t>(y), age_.ptr<uint8_t>(y), or_.ptr<uint8_t>(y), size_.width, len);
  }
  // (C) dilate / erode / dilate (n iterations of 3x3 = one (2n+1) square), vertical mean.
  morph_.dilate(or_, closed_, params_.dilate1_iterations, params_.dilate1_iterations);
  morph_.erode(closed_, closed_, params_.erode_iterations, params_.erode_iterations);
  morph_.dilate(closed_, closed_, params_.dilate2_iterations, params_.dilate2_iterations);
  // I_fmask = vertical mean of that; (D) I_flw4 = I_flw3 where I_fmask > 0, in one pass (only
  // whether the mean is non-zero matters).
  morph_.mask_where_vertical_mean(closed_, params_.vertical_kernel, or_, flw4_);
  // (E) I_ff = vertical mean of I_flw4.
  morph_.vertical_mean(flw4_, out.flow, params_.vertical_kernel);
}

}  // namespace stereoflow
