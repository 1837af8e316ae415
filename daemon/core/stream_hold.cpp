#include "daemon/core/stream_hold.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <string>

#include "daemon/core/input_error.hpp"
#include "daemon/core/mat_fill.hpp"
#include "daemon/core/simd_clones.hpp"

namespace stereoflow {

namespace {

// Normalised squared differences are clamped: one very different frame (a glint) should not
// keep a pixel held for long.
constexpr float kZClamp = 16.0f;
// Frames between the samples of an epoch's mean background.
constexpr int kSampleEvery = 4;
// Per-frame factor of the leaky sum of global shifts that tells a camera move (camera_move_px).
constexpr double kDriftLeak = 0.95;
// Undisturbed frames the background must average at a pixel before anything is judged against
// it there (seeds, vacated marks): the first frame alone may show a stream that then leaves.
constexpr uint8_t kMinBackgroundFrames = 3;

// Marks pixels disturbed this epoch (inside the flow region, moving, or held): out |= a | b.
// process() does it within its chunk loop where the region or the motion holds something, and
// for the held pixels only on the rows that hold one.
void disturb_span(const uint8_t* __restrict a, const uint8_t* __restrict b, uint8_t* __restrict out,
                  int x0, int x1) {
  for (int x = x0; x < x1; ++x) out[x] = static_cast<uint8_t>(out[x] | a[x] | b[x]);
}
STEREOFLOW_CLONES void or_row(const uint8_t* __restrict a, uint8_t* __restrict out, int x0,
                              int x1) {
  for (int x = x0; x < x1; ++x) out[x] = static_cast<uint8_t>(out[x] | a[x]);
}

STEREOFLOW_CLONES void union_row(const uint8_t* __restrict a, const uint8_t* __restrict b,
                                 const uint8_t* __restrict c, uint8_t* __restrict out, int w) {
  for (int x = 0; x < w; ++x) out[x] = static_cast<uint8_t>(a[x] | b[x] | c[x]);
}

STEREOFLOW_CLONES void accumulate_row(const int16_t* __restrict cur, float* __restrict sum, int w,
                                      float scale) {
  for (int x = 0; x < w; ++x) sum[x] += static_cast<float>(cur[x]) * scale;
}

// At an epoch's end: B = the epoch's mean where nothing disturbed the pixel all epoch, and n
// (the frames B averages there) = frames.
STEREOFLOW_CLONES void adopt_row(const float* __restrict sum, const uint8_t* __restrict disturbed,
                                 float* __restrict bg, uint8_t* __restrict n, int w, float inv_n,
                                 uint8_t frames) {
  for (int x = 0; x < w; ++x) {
    bg[x] = disturbed[x] ? bg[x] : sum[x] * inv_n;
    n[x] = disturbed[x] ? n[x] : frames;
  }
}

uint64_t load8(const uint8_t* p) {
  uint64_t u;
  std::memcpy(&u, p, 8);
  return u;
}

void store8(uint8_t* p, uint64_t u) { std::memcpy(p, &u, 8); }

// motion |= held where no motion of this frame is within r px on the row: where the cue sees
// the stream, its positions are newer. The row holds pixels only in the chunks of 8 of
// [x_lo, x_hi) (multiples of 8): only those are looked at, and only the motion within r of
// them. `orig` (w bytes) is scratch for the row's motion before the fill (the nearness is that
// of the cue's own motion), `chunk_motion` (w / 8 + 1) for which chunks of 8 hold motion.
// Where no chunk within r of a held chunk holds motion, it is filled at once, else pixel by
// pixel (the same result where no motion is near: held pixels are 255).
void fill_row(const uint8_t* __restrict held, uint8_t* __restrict motion, uint8_t* __restrict orig,
              uint8_t* __restrict chunk_motion, int w, int r, int x_lo, int x_hi) {
  const int m_lo = std::max(x_lo - r, 0), m_hi = std::min(x_hi + r, w);
  if (m_hi <= m_lo) return;
  std::memcpy(orig + m_lo, motion + m_lo, static_cast<size_t>(m_hi - m_lo));
  const int full = w / 8, chunks = (w + 7) / 8;
  for (int c = m_lo / 8; c <= (m_hi - 1) / 8; ++c) {
    if (c < full) {
      chunk_motion[c] = load8(motion + 8 * c) != 0;
    } else {
      bool any = false;
      for (int x = 8 * full; x < w; ++x) any |= motion[x] != 0;
      chunk_motion[c] = any;
    }
  }
  for (int c = x_lo / 8; c < std::min(x_hi / 8, chunks); ++c) {
    const int x0 = 8 * c, x1 = std::min(x0 + 8, w);
    if (c < full ? load8(held + x0) == 0
                 : std::all_of(held + x0, held + x1, [](uint8_t v) { return v == 0; }))
      continue;
    const int c_lo = std::max(x0 - r, 0) / 8, c_hi = std::min(x1 - 1 + r, w - 1) / 8;
    bool any_motion = false;
    for (int q = c_lo; q <= c_hi; ++q) any_motion |= chunk_motion[q] != 0;
    if (!any_motion) {
      for (int x = x0; x < x1; ++x) motion[x] = static_cast<uint8_t>(motion[x] | held[x]);
      continue;
    }
    for (int x = x0; x < x1; ++x) {
      if (!held[x]) continue;
      const int lo = std::max(x - r, 0), hi = std::min(x + r, w - 1);
      bool near = false;
      for (int q = lo; q <= hi && !near; ++q) near = orig[q] != 0;
      if (!near) motion[x] = 255;
    }
  }
}

// The per-pixel rules of StreamHold::process (see there) on 8 consecutive pixels x0..x0+7;
// called only for chunks where something is moving or held. Returns the held pixels of the
// chunk. Written with GCC vector types, 8 lanes: GCC does not vectorise the plain loop (its
// mixed widths and selects: "control flow in loop"), and scalar it took most of the hold's time
// (measured, perf). Each lane computes exactly what the scalar rule did, in the same order (no
// FMA in either clone), so results are bit-identical.
// A pixel seen leaving stays vacated while it is background-like motion within this many
// frames of its last vacated frame: the sustained cue remembers a change for sustain_frames
// (6) frames, and a pixel may drop out of the motion mask for a frame in between.
constexpr int kVacatedMemoryFrames = 8;

struct HoldConsts {
  float sc, sp, a, b, cg, kf2, kb2, lr2, alpha;
  int max_still;
  bool seen_leaving;  // vacated only where something was seen leaving (below)
  uint16_t frame;     // this frame's stamp; frame - 1 is the previous frame's
};
typedef float F8 __attribute__((vector_size(32)));
typedef int32_t I8 __attribute__((vector_size(32)));
typedef int16_t S8 __attribute__((vector_size(16)));
typedef uint16_t U16x8 __attribute__((vector_size(16)));
typedef uint8_t B8 __attribute__((vector_size(8)));
// (By reference: vectors passed by value change the ABI between the two clones.)
template <typename V, typename T>
void load_v(V& v, const T* p) {
  std::memcpy(&v, p, sizeof(V));
}
template <typename V, typename T>
void store_v(T* p, const V& v) {
  std::memcpy(p, &v, sizeof(V));
}
STEREOFLOW_CLONES int hold_chunk(const int16_t* __restrict c16, const int16_t* __restrict p16,
                                 const float* __restrict bg, const float* __restrict bu,
                                 const float* __restrict bd, const uint8_t* __restrict m,
                                 const uint8_t* __restrict s, uint8_t* __restrict hd,
                                 float* __restrict ev, uint16_t* __restrict still, bool rigid,
                                 const uint8_t* __restrict bn, uint8_t* __restrict vac,
                                 uint16_t* __restrict vstamp, const HoldConsts& k) {
  const I8 zero = {}, one = zero + 1;
  F8 b0, bl, br, bdv, buv, ev0;
  S8 c, p;
  B8 mb, hb, nb, sb;
  U16x8 stv;
  load_v(b0, bg);
  load_v(bl, bg - 1);
  load_v(br, bg + 1);
  load_v(bdv, bd);
  load_v(buv, bu);
  load_v(ev0, ev);
  load_v(c, c16);
  load_v(p, p16);
  load_v(mb, m);
  load_v(hb, hd);
  load_v(nb, bn);
  load_v(sb, s);
  load_v(stv, still);
  const F8 cv = __builtin_convertvector(__builtin_convertvector(c, I8), F8) * k.sc;
  const F8 dc = cv - b0;
  const F8 dp = __builtin_convertvector(__builtin_convertvector(p, I8), F8) * k.sp - b0;
  const F8 gx = 0.5f * (br - bl);
  const F8 gy = 0.5f * (bdv - buv);
  const F8 s2 = k.a + k.b * cv + k.cg * (gx * gx + gy * gy);
  const F8 d2 = dc * dc, p2 = dp * dp;
  const F8 q = d2 / s2;
  const F8 z = kZClamp < q ? kZClamp + F8{} : q;  // std::min(q, kZClamp)
  const I8 moving = __builtin_convertvector(mb, I8) != 0;
  const I8 held = __builtin_convertvector(hb, I8) != 0;
  const I8 st0 = __builtin_convertvector(stv, I8);
  const I8 st1 = st0 + 1;
  const I8 st = moving ? zero : (st1 < 65535 ? st1 : zero + 65535);
  const F8 e = ev0 + k.alpha * (z - ev0);
  const I8 free = zero + (rigid ? 0 : -1);
  const I8 left = moving & (d2 < k.lr2 * p2) & (p2 > k.kf2 * s2) & (z < k.kb2);
  const I8 keep = held & free & (st <= k.max_still) & ~left & (e >= k.kb2);
  // B must average a few undisturbed frames here: the first frame alone may hold the stream.
  const I8 bg_ok = __builtin_convertvector(nb, I8) >= static_cast<int>(kMinBackgroundFrames);
  const I8 seed = __builtin_convertvector(sb, I8) != 0;
  const I8 join = ~held & free & moving & bg_ok & seed & (d2 > p2) & (z > k.kf2);
  const I8 out = keep | join;
  const B8 hd_out = __builtin_convertvector(out & 255, B8);
  const F8 ev_out = join ? z : (held ? e : ev0);
  const U16x8 st_out = __builtin_convertvector(join ? zero : (held ? st : st0), U16x8);
  // Vacated: moving, background-like now and not held; with seen_leaving also seen leaving:
  // clearly foreground in the previous frame (this frame's change is something leaving the
  // pixel), or vacated in the previous frame and background-like since (the sustained cue's
  // memory of it). A faint transparent stream is background-like in every frame while it
  // keeps changing, and stays motion.
  U16x8 lv;
  load_v(lv, vstamp);
  const I8 lv32 = __builtin_convertvector(lv, I8);
  const I8 was_fg = p2 > k.kf2 * s2;
  const I8 age = (zero + static_cast<int>(k.frame) - lv32) & 0xffff;  // frames since, modulo 2^16
  const I8 chained = (lv32 != 0) & (age <= kVacatedMemoryFrames);
  const I8 seen = k.seen_leaving ? (was_fg | chained) : zero - 1;
  const I8 vac_i = moving & bg_ok & ~out & (z < k.kb2) & seen;
  const B8 vac_out = __builtin_convertvector(vac_i & one, B8);
  store_v(vstamp, __builtin_convertvector(vac_i ? zero + static_cast<int>(k.frame) : lv32, U16x8));
  store_v(hd, hd_out);
  store_v(ev, ev_out);
  store_v(still, st_out);
  store_v(vac, vac_out);
  const I8 o1 = out & one;
  return o1[0] + o1[1] + o1[2] + o1[3] + o1[4] + o1[5] + o1[6] + o1[7];
}

// mark_vacated()'s rule on one row: out[x] = 1 where the motion m1[x] is set and more of the
// motion pixels of its 3x3 window (itself included) are vacated (v = 1) than are not; m0/m2,
// v0/v2 are the rows above and below. x in [x0, x1), within [1, w - 1).
STEREOFLOW_CLONES void vacated_row(const uint8_t* __restrict m0, const uint8_t* __restrict m1,
                                   const uint8_t* __restrict m2, const uint8_t* __restrict v0,
                                   const uint8_t* __restrict v1, const uint8_t* __restrict v2,
                                   uint8_t* __restrict out, int x0, int x1) {
  for (int x = x0; x < x1; ++x) {
    const int nv =
        v0[x - 1] + v0[x] + v0[x + 1] + v1[x - 1] + v1[x + 1] + v2[x - 1] + v2[x] + v2[x + 1];
    const int nm = (m0[x - 1] != 0) + (m0[x] != 0) + (m0[x + 1] != 0) + (m1[x - 1] != 0) +
                   (m1[x + 1] != 0) + (m2[x - 1] != 0) + (m2[x] != 0) + (m2[x + 1] != 0);
    // Over the 3x3 window's motion pixels, the pixel included: vacated ones against the others
    // (which include the pixel itself when it is not vacated); a tie stays motion.
    const int vac = nv + v1[x];
    const int fg = nm - nv + (v1[x] != 0 ? 0 : 1);
    out[x] = static_cast<uint8_t>(m1[x] != 0 && vac > fg ? 1 : 0);
  }
}

}  // namespace

void StreamHold::validate(const Params& p) {
  if (!(p.foreground_sigma >= 0)) throw InputError("hold.foreground_sigma", "must be >= 0");
  if (!(p.background_sigma >= 0)) throw InputError("hold.background_sigma", "must be >= 0");
  if (!(p.leave_ratio >= 0 && p.leave_ratio <= 1))
    throw InputError("hold.leave_ratio", "must be in [0, 1]");
  if (!(p.shift_tolerance_px >= 0 && p.shift_tolerance_px <= 10))
    throw InputError("hold.shift_tolerance_px", "must be in [0, 10]");
  if (p.background_frames < 1 || p.background_frames > 100000)
    throw InputError("hold.background_frames", "must be in [1, 100000]");
  if (p.evidence_frames < 1 || p.evidence_frames > 1000)
    throw InputError("hold.evidence_frames", "must be in [1, 1000]");
  if (p.seed_min_px < 1) throw InputError("hold.seed_min_px", "must be >= 1");
  if (p.seed_max_width_px < 0) throw InputError("hold.seed_max_width_px", "must be >= 0");
  if (p.seed_min_length_px < 0) throw InputError("hold.seed_min_length_px", "must be >= 0");
  if (p.max_still_frames < 1 || p.max_still_frames > 60000)
    throw InputError("hold.max_still_frames", "must be in [1, 60000]");
  if (p.fill_gap_px < 0 || p.fill_gap_px > 1000)
    throw InputError("hold.fill_gap_px", "must be in [0, 1000]");
  if (p.min_held_px < 0) throw InputError("hold.min_held_px", "must be >= 0");
  if (!(p.camera_move_px >= 0 && p.camera_move_px <= 1000))
    throw InputError("hold.camera_move_px", "must be in [0, 1000]");
}

StreamHold::StreamHold(cv::Size image_size, const Params& p) : size_(image_size), params_(p) {
  validate(p);
  if (params_.enabled) allocate();
  reset();
}

namespace {
bool shape_test(const StreamHold::Params& p) {
  return p.seed_min_px > 1 || p.seed_min_length_px > 0 || p.seed_max_width_px > 0;
}
}  // namespace

void StreamHold::allocate() {
  // The shape test's images and labelling buffers only when it is on (off by default).
  if (shape_test(params_) && seeds_.empty()) {
    components_.reserve(size_);
    seeds_.create(size_, CV_8UC1);
    union_.create(size_, CV_8UC1);
  }
  if (allocated_) return;
  allocated_ = true;
  background_.create(size_, CV_32FC1);
  bg_frames_.create(size_, CV_8UC1);
  fill_bytes(bg_frames_, 0);
  held_.create(size_, CV_8UC1);
  evidence_.create(size_, CV_32FC1);
  sum_.create(size_, CV_32FC1);
  still_.create(size_, CV_16UC1);
  left_.create(size_, CV_16UC1);
  fill_bytes(left_, 0);
  disturbed_.create(size_, CV_8UC1);
  row_held_.assign(static_cast<size_t>(size_.height), 0);
  held_lo_.assign(static_cast<size_t>(size_.height), 0);
  held_hi_.assign(static_cast<size_t>(size_.height), 0);
  zero_row_.assign(static_cast<size_t>(size_.width), 0);
  chunk_block_.reserve(static_cast<size_t>(2 * (size_.width / 8 + 1)));
  motion_row_.assign(static_cast<size_t>(size_.width), 0);
  chunk_motion_.assign(static_cast<size_t>(size_.width / 8 + 1), 0);
  // Room for the finest rigid grid the config allows (4 px blocks), so process() never grows it.
  near_rigid_.reserve(static_cast<size_t>((size_.width / 4 + 1) * (size_.height / 4 + 1)));
  vacated_.create(size_, CV_8UC1);
  fill_bytes(vacated_, 0);
  vacated_rows_.assign(static_cast<size_t>(size_.height), 0);
  vac_lo_.assign(static_cast<size_t>(size_.height), size_.width);
  vac_hi_.assign(static_cast<size_t>(size_.height), 0);
  mark_rows_.resize(static_cast<size_t>(2 * size_.width));
  fill_bytes(held_, 0);
}

void StreamHold::set_params(const Params& p) {
  validate(p);
  if (p.enabled != params_.enabled) reset();
  params_ = p;
  if (params_.enabled) allocate();
}

template <typename Archive>
void StreamHold::state_io(Archive& a) {
  a.io(background_);
  a.io(bg_frames_);
  a.io(held_);
  a.io(sum_);
  a.io(disturbed_);
  a.io(still_);
  a.io(evidence_);
  a.io(epoch_frame_);
  a.io(sum_frames_);
  a.io(first_epoch_);
  a.io(cumulative_gain_);
  a.io(have_background_);
  a.io(held_count_);
  a.io(drift_x_);
  a.io(drift_y_);
  a.io(left_);
  a.io(left_frame_);
}
template void StreamHold::state_io(StateWriter&);
template void StreamHold::state_io(StateSizer&);

void StreamHold::load_state(StateReader& r) {
  state_io(r);
  // Which rows hold pixels is not saved: any row may (the next process() reads them all).
  std::fill(row_held_.begin(), row_held_.end(), 1);
  if (!params_.enabled || !background_.empty()) return;
  // Saved while the hold was off: it starts afresh, as it would live when enabled.
  allocated_ = false;
  allocate();
  reset();
}

void StreamHold::reset() {
  fill_bytes(held_, 0);  // also within process(), on a camera move: no setTo (it allocates)
  vacated_valid_ = false;
  held_count_ = 0;
  have_background_ = false;
  first_epoch_ = true;
  cumulative_gain_ = 1.0;
  drift_x_ = drift_y_ = 0;
  fill_bytes(left_, 0);
  left_frame_ = 1;
}

void StreamHold::mark_vacated(cv::Mat& motion) {
  if (!vacated_valid_) return;
  const int w = size_.width, h = size_.height;
  // Each row's result is written into `motion` one row later: the rule reads the unmodified
  // rows above and below. Border rows and columns are never vacated (the cues leave them unset).
  // Only the columns within a pixel of the vacated chunks of the three rows are looked at:
  // elsewhere no pixel of the window is vacated, and the rule says motion.
  uint8_t* res[2] = {mark_rows_.data(), mark_rows_.data() + w};
  int span[2][2] = {{0, 0}, {0, 0}};  // the columns res[i] holds
  auto has_vacated = [&](int y) { return vacated_rows_[static_cast<size_t>(y)] != 0; };
  bool pending = false;  // res[(y - 1) & 1] holds row y - 1's result
  auto apply = [&](int y) {
    uint8_t* row = motion.ptr<uint8_t>(y);
    const uint8_t* r = res[y & 1];
    for (int x = span[y & 1][0]; x < span[y & 1][1]; ++x)
      if (r[x]) row[x] = kVacatedMotion;
  };
  bool above = has_vacated(0), here = has_vacated(1);
  for (int y = 1; y < h - 1; ++y) {
    const bool below = has_vacated(y + 1);
    const bool any = above || here || below;
    if (any) {
      int lo = w, hi = 0;
      for (int r = y - 1; r <= y + 1; ++r) {
        lo = std::min(lo, vac_lo_[static_cast<size_t>(r)]);
        hi = std::max(hi, vac_hi_[static_cast<size_t>(r)]);
      }
      lo = std::max(lo - 1, 1);
      hi = std::min(hi + 1, w - 1);
      span[y & 1][0] = lo;
      span[y & 1][1] = std::max(hi, lo);
      vacated_row(motion.ptr<uint8_t>(y - 1), motion.ptr<uint8_t>(y), motion.ptr<uint8_t>(y + 1),
                  vacated_.ptr<uint8_t>(y - 1), vacated_.ptr<uint8_t>(y),
                  vacated_.ptr<uint8_t>(y + 1), res[y & 1], lo, hi);
    }
    if (pending) apply(y - 1);
    pending = any;
    above = here;
    here = below;
  }
  if (pending) apply(h - 2);
}

bool StreamHold::sample_frame() const {
  // The mean takes every kSampleEvery-th frame of the epoch (noise and vibration average out
  // as well, at a quarter of the memory traffic); the first epoch takes every frame, so B
  // settles quickly.
  return first_epoch_ || epoch_frame_ % kSampleEvery == 0;
}

void StreamHold::track_background(bool sampled) {
  const int w = size_.width, h = size_.height;
  // This frame is in sum_ if `sampled` (process() added it, row by row within its own pass
  // over the rows). disturbed_ is up to date (process()).
  sum_frames_ += sampled;
  ++epoch_frame_;
  if (first_epoch_ && epoch_frame_ < params_.background_frames) {
    // Until the first epoch ends, B is the running mean of the frames so far (not the first
    // frame alone, whose noise and vibration a stream arriving early would be judged against).
    const float inv = 1.0f / static_cast<float>(sum_frames_);
    for (int y = 0; y < h; ++y) {
      adopt_row(sum_.ptr<float>(y), disturbed_.ptr<uint8_t>(y), background_.ptr<float>(y),
                bg_frames_.ptr<uint8_t>(y), w, inv,
                static_cast<uint8_t>(std::min(sum_frames_, 255)));
    }
    return;
  }
  if (epoch_frame_ < params_.background_frames) return;
  first_epoch_ = false;
  // A pixel undisturbed for the whole epoch takes the epoch's mean (noise and vibration
  // averaged out): a stream that arrived during the epoch unseen, and was seen before its
  // end, is not learnt.
  const float inv_n = 1.0f / static_cast<float>(std::max(sum_frames_, 1));
  for (int y = 0; y < h; ++y) {
    adopt_row(sum_.ptr<float>(y), disturbed_.ptr<uint8_t>(y), background_.ptr<float>(y),
              bg_frames_.ptr<uint8_t>(y), w, inv_n, 255);
  }
  start_epoch();
}

void StreamHold::start_epoch() {
  fill_bytes(sum_, 0);  // once an epoch: no setTo (it allocates)
  fill_bytes(disturbed_, 0);
  epoch_frame_ = 0;
  sum_frames_ = 0;
}

void StreamHold::process(const cv::Mat& cur, const cv::Mat& prev, float noise_a, float noise_b,
                         float noise_c, float gain, cv::Vec2f shift, const cv::Mat& region,
                         const cv::Mat& recent, cv::Vec2f down, const RigidBlocks& rigid,
                         cv::Mat& motion) {
  vacated_valid_ = false;
  if (!params_.enabled) return;
  const int w = size_.width, h = size_.height;
  // A leaky sum of the frame-to-frame shifts: the estimate's own errors would accumulate in a
  // plain sum (on the rendered scenes it reached 9 px while the rig's vibration stays within
  // 1.4 px); with the leak they stay within 4 px, and a camera that moves keeps it growing
  // (a pan of v px a frame settles at 20 v, a quick 10 px move peaks at 8 px).
  drift_x_ = kDriftLeak * drift_x_ + shift[0];
  drift_y_ = kDriftLeak * drift_y_ + shift[1];
  if (have_background_ && params_.camera_move_px > 0 &&
      std::hypot(drift_x_, drift_y_) > static_cast<double>(params_.camera_move_px)) {
    reset();  // the background starts again from this frame
    ++camera_moves_;
  }
  // Values are compared in units of the exposure at the first frame: the product of the
  // frame-to-frame gains, so B keeps meaning the same brightness under flicker.
  const double g_prev = cumulative_gain_;
  cumulative_gain_ *= (gain > 0.f ? gain : 1.f);
  const auto sc = static_cast<float>(1.0 / (16.0 * cumulative_gain_));
  const auto sp = static_cast<float>(1.0 / (16.0 * g_prev));
  if (!have_background_) {
    cur.convertTo(background_, CV_32F, sc);
    fill_bytes(bg_frames_, 1);  // one frame: not yet a background to judge against
    start_epoch();
    have_background_ = true;
    return;
  }

  // Optional shape test of the seeds, on this frame's motion joined with the recent motion and
  // the held pixels (a stream's front adds a short piece per frame, which is stream-like only
  // together with what came before it). Off by default: measured, it costs the faint dish
  // stream most of its hold (its held pieces are short) and buys nothing on the other scenes.
  const bool shape = shape_test(params_);
  if (shape) {
    SeededComponents::MinExtent along;
    along.dx = down[0];
    along.dy = down[1];
    along.length = static_cast<float>(params_.seed_min_length_px);
    along.max_across = static_cast<float>(params_.seed_max_width_px);
    for (int y = 0; y < h; ++y) {
      union_row(motion.ptr<uint8_t>(y), recent.ptr<uint8_t>(y), held_.ptr<uint8_t>(y),
                union_.ptr<uint8_t>(y), w);
    }
    components_.filter(motion, union_, params_.seed_min_px, seeds_, along);
  }
  const cv::Mat& seeds = shape ? seeds_ : motion;

  // σ² in normalised units: sensor terms at this brightness over G², misregistration of the
  // background's own gradient.
  const auto g2 = static_cast<float>(1.0 / (cumulative_gain_ * cumulative_gain_));
  const float a = noise_a * g2, b = noise_b * static_cast<float>(1.0 / cumulative_gain_);
  const float kf2 = params_.foreground_sigma * params_.foreground_sigma;
  const float kb2 = params_.background_sigma * params_.background_sigma;
  const float lr2 = params_.leave_ratio * params_.leave_ratio;
  const float alpha = 1.0f / static_cast<float>(params_.evidence_frames);
  const int max_still = params_.max_still_frames;
  // B was taken at another moment of the camera's vibration than this frame: its edges may
  // be misregistered by up to shift_tolerance_px, more than between consecutive frames.
  const float cg = std::max(noise_c, params_.shift_tolerance_px * params_.shift_tolerance_px);
  // The vacated chain's frame stamps: 0 is "never"; on wrap-around they start again.
  if (++left_frame_ == 0) {
    fill_bytes(left_, 0);
    left_frame_ = 2;
  }
  const HoldConsts k{
      sc, sp, a, b, cg, kf2, kb2, lr2, alpha, max_still, params_.vacated_seen_leaving, left_frame_};
  // Blocks in or next to a rigidly moving region.
  const bool use_rigid = rigid.hold != nullptr && rigid.cols > 0 && rigid.rows > 0 &&
                         rigid.hold->size() >= static_cast<size_t>(rigid.cols * rigid.rows);
  const int bpx = std::max(rigid.block_px, 1);
  // No block is suppressed (most frames): no chunk counts as rigid, as with no blocks at all.
  const bool any_rigid =
      use_rigid && std::any_of(rigid.hold->begin(), rigid.hold->begin() + rigid.cols * rigid.rows,
                               [](int v) { return v > 0; });
  if (any_rigid) {
    near_rigid_.assign(static_cast<size_t>(rigid.cols * rigid.rows), 0);
    for (int by = 0; by < rigid.rows; ++by) {
      for (int bx = 0; bx < rigid.cols; ++bx) {
        if ((*rigid.hold)[static_cast<size_t>(by * rigid.cols + bx)] <= 0) continue;
        for (int ny = std::max(by - 1, 0); ny <= std::min(by + 1, rigid.rows - 1); ++ny)
          for (int nx = std::max(bx - 1, 0); nx <= std::min(bx + 1, rigid.cols - 1); ++nx)
            near_rigid_[static_cast<size_t>(ny * rigid.cols + nx)] = 1;
      }
    }
  }
  // Only the chunks the loop visits (motion or held) write vacated_ (all 8 bytes); the rows
  // that held a vacated pixel last frame are cleared first, the others are 0 already.
  for (int y = 0; y < h; ++y) {
    // (Only the visited chunks with a vacated pixel, [vac_lo_, vac_hi_), hold one.)
    if (vacated_rows_[static_cast<size_t>(y)])
      std::memset(
          vacated_.ptr<uint8_t>(y) + vac_lo_[static_cast<size_t>(y)], 0,
          static_cast<size_t>(vac_hi_[static_cast<size_t>(y)] - vac_lo_[static_cast<size_t>(y)]));
    vacated_rows_[static_cast<size_t>(y)] = 0;
    vac_lo_[static_cast<size_t>(y)] = w;
    vac_hi_[static_cast<size_t>(y)] = 0;
  }
  vacated_valid_ = params_.mark_vacated;
  int count = 0;
  // Chunks of 8 from x = 8 to the last whole chunk before w - 8 (the gradient reads one
  // pixel either side); the border columns outside are never held (the change cue leaves
  // its margin unset anyway). A chunk touching a block near rigid motion counts as rigid.
  const int x_end = ((w - 1) / 8) * 8 - 8;
  const int x_beg = std::min(8, w);
  // The rigid blocks of each chunk's first and last pixel (no division per visited chunk).
  if (any_rigid && (chunk_block_px_ != bpx || chunk_block_cols_ != rigid.cols)) {
    chunk_block_px_ = bpx;
    chunk_block_cols_ = rigid.cols;
    chunk_block_.resize(static_cast<size_t>(2 * (w / 8 + 1)));
    for (int c = 0; 8 * c < w; ++c) {
      chunk_block_[static_cast<size_t>(2 * c)] = std::min(8 * c / bpx, rigid.cols - 1);
      chunk_block_[static_cast<size_t>(2 * c + 1)] = std::min((8 * c + 7) / bpx, rigid.cols - 1);
    }
  }
  // This frame joins the background's mean (sample_frame()): each row is added within this
  // loop, which reads the row anyway (one pass over the rows instead of two; the sum is read by
  // nothing here).
  const bool sample = sample_frame();
  for (int y = 0; y < h; ++y) {
    const uint8_t* m = motion.ptr<uint8_t>(y);
    const uint8_t* rg = region.ptr<uint8_t>(y);
    uint8_t* dist = disturbed_.ptr<uint8_t>(y);
    if (sample) accumulate_row(cur.ptr<int16_t>(y), sum_.ptr<float>(y), w, sc);
    if (y == 0 || y == h - 1) {
      disturb_span(rg, m, dist, 0, w);
      row_held_[static_cast<size_t>(y)] = 0;  // never held
      continue;
    }
    // The next row's region (the last frame's, long out of cache) and held pixels, fetched
    // while this row is scanned: the scan waited on their first loads (measured, perf).
    {
      const uint8_t* rg1 = region.ptr<uint8_t>(y + 1);
      const uint8_t* hd1 =
          row_held_[static_cast<size_t>(y + 1)] ? held_.ptr<uint8_t>(y + 1) : nullptr;
      for (int x = 0; x < w; x += 64) {
        __builtin_prefetch(rg1 + x);
        if (hd1) __builtin_prefetch(hd1 + x);
      }
    }
    disturb_span(rg, m, dist, 0, x_beg);  // the border columns the chunks leave out
    disturb_span(rg, m, dist, std::max(x_end, x_beg), w);
    int row_count = 0, held_lo = w, held_hi = 0;
    const uint8_t* nr =
        any_rigid ? near_rigid_.data() + std::min(y / bpx, rigid.rows - 1) * rigid.cols : nullptr;
    const int16_t* c16 = cur.ptr<int16_t>(y);
    const int16_t* p16 = prev.ptr<int16_t>(y);
    const float* bg = background_.ptr<float>(y);
    const float* bu = background_.ptr<float>(y - 1);
    const float* bd = background_.ptr<float>(y + 1);
    const uint8_t* s = seeds.ptr<uint8_t>(y);
    uint8_t* hd = held_.ptr<uint8_t>(y);
    // Where the row held nothing after the last frame it holds nothing now: its held row is
    // not read in the scan (a w-byte row of zeros, in cache, instead).
    const uint8_t* hs = row_held_[static_cast<size_t>(y)] ? hd : zero_row_.data();
    float* ev = evidence_.ptr<float>(y);
    uint16_t* still = still_.ptr<uint16_t>(y);
    const uint8_t* bn = bg_frames_.ptr<uint8_t>(y);
    uint8_t* vac_row = vacated_.ptr<uint8_t>(y);
    uint16_t* vstamp = left_.ptr<uint16_t>(y);
    // The next row's state, fetched while this row is worked on: the visited chunks are a few
    // streams' worth, scattered, so the hardware prefetcher does not see them coming (measured:
    // most of hold_chunk's time was the first loads of the row below).
    const float* bd2 = background_.ptr<float>(std::min(y + 2, h - 1));
    const float* ev1 = evidence_.ptr<float>(y + 1);
    const uint16_t* still1 = still_.ptr<uint16_t>(y + 1);
    const uint8_t* bn1 = bg_frames_.ptr<uint8_t>(y + 1);
    const uint8_t* dist1 = disturbed_.ptr<uint8_t>(y + 1);
    auto chunk = [&](int x0) {
      const uint64_t mv = load8(m + x0);
      const uint64_t mr = mv | load8(rg + x0);
      if (mr != 0) {
        store8(dist + x0, load8(dist + x0) | mr);
        __builtin_prefetch(dist1 + x0, 1);
      }
      if ((mv | load8(hs + x0)) == 0) return;
      __builtin_prefetch(bd2 + x0);
      __builtin_prefetch(ev1 + x0);
      __builtin_prefetch(still1 + x0);
      __builtin_prefetch(bn1 + x0);
      const bool rgd = nr && (nr[chunk_block_[static_cast<size_t>(x0 / 4)]] ||
                              nr[chunk_block_[static_cast<size_t>(x0 / 4 + 1)]]);
      uint8_t* vac = vac_row + x0;
      const int held_here =
          hold_chunk(c16 + x0, p16 + x0, bg + x0, bu + x0, bd + x0, m + x0, s + x0, hd + x0,
                     ev + x0, still + x0, rgd, bn + x0, vac, vstamp + x0, k);
      if (held_here > 0) {
        held_lo = std::min(held_lo, x0);
        held_hi = x0 + 8;  // chunks come in order
      }
      row_count += held_here;
      if (load8(vac) != 0) {
        vacated_rows_[static_cast<size_t>(y)] = 1;
        vac_lo_[static_cast<size_t>(y)] = std::min(vac_lo_[static_cast<size_t>(y)], x0);
        vac_hi_[static_cast<size_t>(y)] = x0 + 8;  // chunks come in order
      }
    };
    // Blocks of 4 chunks where nothing moves, is held or is in the region are skipped at once
    // (most of the image).
    int x0 = 8;
    for (; x0 + 32 <= x_end; x0 += 32) {
      const uint64_t any = load8(m + x0) | load8(m + x0 + 8) | load8(m + x0 + 16) |
                           load8(m + x0 + 24) | load8(hs + x0) | load8(hs + x0 + 8) |
                           load8(hs + x0 + 16) | load8(hs + x0 + 24) | load8(rg + x0) |
                           load8(rg + x0 + 8) | load8(rg + x0 + 16) | load8(rg + x0 + 24);
      if (any == 0) continue;
      for (int c = 0; c < 32; c += 8) chunk(x0 + c);
    }
    for (; x0 < x_end; x0 += 8) chunk(x0);
    row_held_[static_cast<size_t>(y)] = row_count > 0;
    held_lo_[static_cast<size_t>(y)] = held_lo;
    held_hi_[static_cast<size_t>(y)] = held_hi;
    count += row_count;
  }
  if (count < params_.min_held_px) {
    for (int y = 0; y < h && count > 0; ++y)
      if (row_held_[static_cast<size_t>(y)])
        std::memset(held_.ptr<uint8_t>(y), 0, static_cast<size_t>(w));
    std::fill(row_held_.begin(), row_held_.end(), 0);
    count = 0;
  }
  held_count_ = count;
  // The held pixels disturb the background too (after the release above, as they stand).
  for (int y = 1; y < h - 1 && count > 0; ++y)
    if (row_held_[static_cast<size_t>(y)])
      or_row(held_.ptr<uint8_t>(y), disturbed_.ptr<uint8_t>(y), held_lo_[static_cast<size_t>(y)],
             held_hi_[static_cast<size_t>(y)]);
  track_background(sample);
  if (count == 0) return;
  // Only rows that hold something (the held set is a few streams' worth of rows at most).
  for (int y = 1; y < h - 1; ++y) {
    if (!row_held_[static_cast<size_t>(y)]) continue;
    fill_row(held_.ptr<uint8_t>(y), motion.ptr<uint8_t>(y), motion_row_.data(),
             chunk_motion_.data(), w, params_.fill_gap_px, held_lo_[static_cast<size_t>(y)],
             held_hi_[static_cast<size_t>(y)]);
  }
}

}  // namespace stereoflow
