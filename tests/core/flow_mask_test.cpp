// FlowMask (paper II.A chain and the improved default), its binary filters against OpenCV, and
// the change cue on generated scenes: a falling textured band, a thin fast low-contrast stream,
// and a static scene with sensor noise, vibration and exposure flicker.
#include "daemon/core/flow_mask.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <cstdlib>
#include <functional>
#include <new>
#include <string>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "daemon/core/binary_morphology.hpp"
#include "daemon/core/input_error.hpp"
#include "daemon/core/motion_cue.hpp"

// ---- allocation counting: global operator new, and OpenCV's Mat allocator ----
namespace {
std::atomic<bool> g_counting{false};
std::atomic<long> g_news{0};
}  // namespace

void* operator new(std::size_t n) {
  if (g_counting.load(std::memory_order_relaxed)) g_news.fetch_add(1, std::memory_order_relaxed);
  if (void* p = std::malloc(n == 0 ? 1 : n)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t n) { return operator new(n); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }

namespace stereoflow {
namespace {

class CountingMatAllocator : public cv::MatAllocator {
 public:
  explicit CountingMatAllocator(cv::MatAllocator* base) : base_(base) {}
  cv::UMatData* allocate(int dims, const int* sizes, int type, void* data, size_t* step,
                         cv::AccessFlag flags, cv::UMatUsageFlags usage) const override {
    if (g_counting.load()) ++count;
    return base_->allocate(dims, sizes, type, data, step, flags, usage);
  }
  bool allocate(cv::UMatData* data, cv::AccessFlag flags, cv::UMatUsageFlags usage) const override {
    return base_->allocate(data, flags, usage);
  }
  void deallocate(cv::UMatData* data) const override { base_->deallocate(data); }
  mutable std::atomic<long> count{0};

 private:
  cv::MatAllocator* base_;
};

// ---- synthetic scenes ----
cv::Mat texture(cv::Size size, double sigma, double lo, double hi, uint64_t seed) {
  cv::RNG rng(seed);
  cv::Mat n(size, CV_32F);
  rng.fill(n, cv::RNG::UNIFORM, 0, 1);
  cv::GaussianBlur(n, n, cv::Size(0, 0), sigma);
  cv::normalize(n, n, lo, hi, cv::NORM_MINMAX);
  return n;
}

// A static textured background seen by a vibrating, noisy, flickering camera, optionally with a
// vertical band [band_x, band_x + band_w) whose own texture falls band_speed px per frame.
struct Scene {
  cv::Size size{320, 240};
  double noise_sigma = 2.0;
  double vibration_px = 0.0;  // RMS per axis
  double flicker = 0.0;       // uniform gain in [1 - f, 1 + f]
  int band_x = 150, band_w = 0;
  double band_speed = 0;
  double band_lo = 40, band_hi = 220;              // band texture range
  double band_sigma = 3.0;                         // band texture smoothness, px
  double bg_lo = 50, bg_hi = 200, bg_sigma = 1.5;  // background texture range and smoothness
  uint64_t seed = 1;
  // Optional: draws into frame i (CV_32F, before flicker and noise); (sx, sy) is the frame's
  // vibration shift, so drawn objects move with the camera like the background.
  std::function<void(cv::Mat&, int, double, double)> paint;

  cv::Mat background, band_tex;
  cv::RNG rng;
  void init() {
    rng = cv::RNG(seed);
    background = texture({size.width + 16, size.height + 16}, bg_sigma, bg_lo, bg_hi, seed + 1);
    band_tex =
        texture({std::max(band_w, 1), size.height * 40}, band_sigma, band_lo, band_hi, seed + 2);
  }
  cv::Mat frame(int i) {
    const double sx = rng.gaussian(vibration_px), sy = rng.gaussian(vibration_px);
    cv::Mat f;
    const cv::Matx23d m(1, 0, sx - 8, 0, 1, sy - 8);
    cv::warpAffine(background, f, m, size, cv::INTER_LINEAR, cv::BORDER_REFLECT);
    if (band_w > 0) {
      const int off = static_cast<int>(band_tex.rows - size.height - 1 -
                                       std::fmod(band_speed * i, band_tex.rows - size.height - 1));
      band_tex(cv::Rect(0, off, band_w, size.height))
          .copyTo(f(cv::Rect(band_x, 0, band_w, size.height)));
    }
    if (paint) paint(f, i, sx, sy);
    const double gain = 1.0 + rng.uniform(-flicker, flicker);
    cv::Mat noise(size, CV_32F);
    rng.fill(noise, cv::RNG::NORMAL, 0, noise_sigma);
    f = f * gain + noise;
    cv::Mat g;
    f.convertTo(g, CV_8U);
    return g;
  }
};

int count_in(const cv::Mat& m, cv::Rect r) {
  return cv::countNonZero(m(r & cv::Rect({}, m.size())));
}

// ---- binary filters equal OpenCV's ----
TEST(BinaryMorphology, MatchesOpenCV) {
  cv::RNG rng(3);
  cv::Mat src(97, 133, CV_8U);
  rng.fill(src, cv::RNG::UNIFORM, 0, 100);
  src = src > 80;  // sparse 0/255 mask
  BinaryMorphology morph;
  cv::Mat ours, ref;
  for (int r : {0, 1, 2, 6, 8, 10, 70}) {
    morph.dilate(src, ours, r, r);
    cv::dilate(src, ref, cv::getStructuringElement(cv::MORPH_RECT, {3, 3}), {-1, -1}, r);
    if (r == 0) ref = src.clone();
    EXPECT_EQ(cv::countNonZero(ours != ref), 0) << "dilate " << r;
    morph.erode(ref, ours, r, r);  // erode a dense mask
    cv::Mat ref2;
    cv::erode(ref, ref2, cv::getStructuringElement(cv::MORPH_RECT, {3, 3}), {-1, -1}, r);
    if (r == 0) ref2 = ref.clone();
    EXPECT_EQ(cv::countNonZero(ours != ref2), 0) << "erode " << r;
  }
  morph.erode(src, ours, 0, 1);
  cv::erode(src, ref, cv::getStructuringElement(cv::MORPH_RECT, {1, 3}));
  EXPECT_EQ(cv::countNonZero(ours != ref), 0) << "vertical erode";
  // (k = 2 is left out: OpenCV 4.6's own 1x2 blur overflows its fixed point in the scalar
  // tail, 255 + 255 -> 0, and is not worth imitating.)
  for (int k : {1, 3, 5, 20, 21, 150}) {
    morph.vertical_mean(src, ours, k);
    cv::blur(src, ref, cv::Size(1, k));
    EXPECT_EQ(cv::countNonZero(ours != ref), 0) << "vertical mean " << k;
    // The chain's I_flw4: a mask where the vertical mean of another is non-zero.
    cv::Mat gate, masked, want = cv::Mat::zeros(src.size(), CV_8U);
    morph.dilate(src, gate, 2, 0);
    morph.mask_where_vertical_mean(src, k, gate, masked);
    gate.copyTo(want, ref > 0);
    EXPECT_EQ(cv::countNonZero(masked != want), 0) << "mask where vertical mean " << k;
    if (k <= 21) {
      EXPECT_GT(cv::countNonZero(want != gate), 0) << "the gate removes something, k " << k;
    }
  }
}

// ---- the paper chain ----
TEST(FlowMask, PaperPresetFindsFallingTexturedBand) {
  Scene s;
  s.band_w = 24;
  s.band_speed = 12;
  s.noise_sigma = 1.0;
  s.init();
  FlowMask fm(s.size, FlowMask::paper_preset());
  FlowImage out;
  for (int i = 0; i < 8; ++i) fm.process(s.frame(i), i * 1000, i, out);
  const cv::Rect band(s.band_x, 20, s.band_w, s.size.height - 40);
  EXPECT_GT(count_in(out.flow, band), band.area() / 2);
  EXPECT_GT(count_in(out.recent, band), band.area() / 10);
  // Far from the band (beyond the 10-iteration dilation and the 20 px vertical filter).
  EXPECT_EQ(count_in(out.flow, cv::Rect(0, 0, s.band_x - 40, s.size.height)), 0);
  EXPECT_EQ(count_in(out.flow, cv::Rect(s.band_x + s.band_w + 40, 0, 100, s.size.height)), 0);
  EXPECT_EQ(out.t_ns, 7000);
  EXPECT_EQ(out.sequence, 7);
}

TEST(FlowMask, FirstFrameIsEmpty) {
  Scene s;
  s.band_w = 24;
  s.band_speed = 12;
  s.init();
  FlowMask::Params with_hold;
  with_hold.hold.enabled = true;
  for (const FlowMask::Params& p : {FlowMask::paper_preset(), FlowMask::Params{}, with_hold}) {
    FlowMask fm(s.size, p);
    FlowImage out;
    fm.process(s.frame(0), 0, 0, out);
    EXPECT_EQ(cv::countNonZero(out.flow), 0);
    EXPECT_EQ(cv::countNonZero(out.recent), 0);
    fm.process(s.frame(1), 1, 1, out);
    EXPECT_GT(cv::countNonZero(out.recent), 0);
    fm.reset();
    fm.process(s.frame(2), 2, 2, out);
    EXPECT_EQ(cv::countNonZero(out.flow), 0) << "reset forgets the previous frame";
  }
}

// Manual chain with OpenCV's primitives and a literal 5-mask OR, against the fused one.
TEST(FlowMask, PaperPresetEqualsChainOfOpenCVPrimitives) {
  Scene s;
  s.band_w = 16;
  s.band_speed = 9;
  s.vibration_px = 0.4;
  s.init();
  FlowMask fm(s.size, FlowMask::paper_preset());
  DenseLucasKanade lk;
  FlowImage out;
  std::vector<cv::Mat> hist;
  cv::Mat prev;
  const cv::Mat k3 = cv::getStructuringElement(cv::MORPH_RECT, {3, 3});
  for (int i = 0; i < 9; ++i) {
    cv::Mat f = s.frame(i);
    fm.process(f, i, i, out);
    if (i == 0) {
      prev = f;
      continue;
    }
    cv::Mat q, flw1, flw2, flw3, fmask, flw4, ff;
    lk.speed_squared(prev, f, q);
    flw1 = q > 25.f;
    cv::erode(flw1, flw2, k3);
    cv::dilate(flw2, flw2, k3);
    hist.push_back(flw2);
    if (hist.size() > 5) hist.erase(hist.begin());
    flw3 = cv::Mat::zeros(s.size, CV_8U);
    for (const auto& h : hist) flw3 |= h;
    cv::dilate(flw3, fmask, k3, {-1, -1}, 6);
    cv::erode(fmask, fmask, k3, {-1, -1}, 8);
    cv::dilate(fmask, fmask, k3, {-1, -1}, 10);
    cv::blur(fmask, fmask, cv::Size(1, 20));
    flw4 = cv::Mat::zeros(s.size, CV_8U);
    flw3.copyTo(flw4, fmask > 0);
    cv::blur(flw4, ff, cv::Size(1, 20));
    EXPECT_EQ(cv::countNonZero(out.recent != flw2), 0) << "frame " << i;
    EXPECT_EQ(cv::countNonZero(out.flow != ff), 0) << "frame " << i;
    prev = f;
  }
  EXPECT_GT(cv::countNonZero(out.flow), 0);
}

TEST(FlowMask, TemporalOrKeepsABlipForExactlyTemporalLengthFrames) {
  // A textured patch jumps once between frames 0 and 1 and then stays: one per-frame motion
  // mask (frame 1), after which the OR must hold it for exactly temporal_length frames.
  for (int len : {1, 3, 5}) {
    FlowMask::Params p = FlowMask::paper_preset();
    p.temporal_length = len;
    p.dilate1_iterations = p.erode_iterations = p.dilate2_iterations = 0;
    p.open_iterations = 0;
    p.vertical_kernel = 1;
    const cv::Size size(64, 64);
    FlowMask fm(size, p);
    FlowImage out;
    cv::Mat patch;
    texture({12, 12}, 0.7, 0, 255, 9).convertTo(patch, CV_8U);
    cv::Mat before(size, CV_8U, cv::Scalar(100)), after = before.clone();
    patch.copyTo(before(cv::Rect(20, 26, 12, 12)));
    patch.copyTo(after(cv::Rect(30, 26, 12, 12)));
    fm.process(before, 0, 0, out);
    fm.process(after, 1, 1, out);
    ASSERT_GT(cv::countNonZero(out.recent), 0);
    int frames_with_flow = cv::countNonZero(out.flow) > 0 ? 1 : 0;
    bool contiguous = frames_with_flow == 1;
    for (int i = 2; i < 12; ++i) {
      fm.process(after, i, i, out);
      ASSERT_EQ(cv::countNonZero(out.recent), 0);
      const bool on = cv::countNonZero(out.flow) > 0;
      if (on && i != frames_with_flow + 1) contiguous = false;
      frames_with_flow += on;
    }
    EXPECT_EQ(frames_with_flow, len) << "temporal_length " << len;
    EXPECT_TRUE(contiguous);
  }
}

// ---- the improved default ----
Scene thin_stream_scene() {
  Scene s;
  s.band_w = 3;
  s.band_speed = 18;
  s.band_lo = 110;  // low contrast: +-15 gray levels around mid-gray, fine texture
  s.band_hi = 140;
  s.band_sigma = 1.0;
  s.vibration_px = 0.3;
  s.flicker = 0.03;
  s.init();
  return s;
}

TEST(FlowMask, DefaultSeesThinFastStreamThatThePaperMisses) {
  Scene a = thin_stream_scene(), b = thin_stream_scene();
  FlowMask paper(a.size, FlowMask::paper_preset());
  FlowMask def(a.size, FlowMask::Params{});
  FlowImage po, dout;
  const cv::Rect band(a.band_x, 10, a.band_w, a.size.height - 20);
  int paper_hits = 0, default_hits = 0, frames = 0;
  for (int i = 0; i < 20; ++i) {
    paper.process(a.frame(i), i, i, po);
    def.process(b.frame(i), i, i, dout);
    if (i < 2) continue;
    ++frames;
    paper_hits += count_in(po.recent, band) > band.area() / 10;
    default_hits += count_in(dout.recent, band) > band.area() / 8;
  }
  EXPECT_EQ(paper_hits, 0) << "the paper chain should miss this stream (else the test is weak)";
  EXPECT_EQ(default_hits, frames);
  // The final flow image covers the stream and stays narrow (no rigid-object smear).
  EXPECT_GT(count_in(dout.flow, band), band.area() * 9 / 10);
  EXPECT_EQ(count_in(dout.recent, cv::Rect(0, 0, a.band_x - 3, a.size.height)), 0);
  EXPECT_EQ(count_in(dout.recent, cv::Rect(a.band_x + a.band_w + 3, 0, 100, a.size.height)), 0);
}

TEST(FlowMask, SustainedChangeFindsAStreamBelowThePerFrameThreshold) {
  // A 3 px band whose texture (±5 gray levels, σ = 2 noise) falls 15 px/frame: its per-frame
  // change is ~1–2 noise sigmas, which the per-frame seeds (4σ) rarely reach.
  auto faint = [] {
    Scene s;
    s.band_w = 3;
    s.band_speed = 15;
    s.band_lo = 120;
    s.band_hi = 130;
    s.band_sigma = 1.0;
    s.vibration_px = 0.2;
    s.init();
    return s;
  };
  Scene a = faint(), b = faint();
  FlowMask::Params off;
  off.change.sustain_frames = 0;
  FlowMask with(a.size, FlowMask::Params{}), without(b.size, off);
  FlowImage wo, oo;
  const cv::Rect band(a.band_x, 10, a.band_w, a.size.height - 20);
  long in_with = 0, in_without = 0, out_with = 0;
  for (int i = 0; i < 24; ++i) {
    with.process(a.frame(i), i, i, wo);
    without.process(b.frame(i), i, i, oo);
    if (i < 8) continue;  // the ring fills first
    in_with += count_in(wo.recent, band);
    in_without += count_in(oo.recent, band);
    out_with += cv::countNonZero(wo.recent) -
                count_in(wo.recent, cv::Rect(a.band_x - 3, 0, a.band_w + 6, a.size.height));
  }
  EXPECT_GT(in_with, 2 * in_without + band.area()) << "the sustained cue must add most of the band";
  EXPECT_GT(in_with, 16 * band.area() / 4) << "at least a quarter of the band per frame";
  EXPECT_EQ(out_with, 0) << "nothing beyond 3 px of the band";
}

// A bright 4 px stream starting at x = 40 whose texture falls 15 px a frame and which moves
// sideways 5 px a frame (a shaken container's stream); `tex` from swinging_stream_texture()
// must outlive the scene.
constexpr int kSwingW = 4, kSwingStep = 5, kSwingX0 = 40;
cv::Mat swinging_stream_texture() { return texture({kSwingW, 240 * 40}, 1.0, 170, 240, 7); }
Scene swinging_stream(const cv::Mat& tex) {
  Scene s;
  s.vibration_px = 0.2;
  s.paint = [&tex](cv::Mat& f, int i, double, double) {
    const int off = tex.rows - 241 - (15 * i) % (tex.rows - 241);
    tex(cv::Rect(0, off, kSwingW, 240))
        .copyTo(f(cv::Rect(kSwingX0 + kSwingStep * i, 0, kSwingW, 240)));
  };
  s.init();
  return s;
}

void recent_holds_no_trail(bool hold) {
  // A bright 4 px stream (its texture falls 15 px/frame) that moves sideways 5 px a frame, as
  // the stream of a shaken container does. Every pixel it crosses changes strongly in two
  // frames, which lifts the 6-frame sustained mean over its threshold for 6 frames: the chain
  // sees a trail. `recent` (the positions) should hold the stream where it is (and where the
  // per-frame change puts its previous place), not the trail.
  const cv::Mat tex = swinging_stream_texture();
  Scene a = swinging_stream(tex), b = swinging_stream(tex);
  FlowMask::Params def_params, old_recent;  // old: every sustained pixel stays in recent
  old_recent.recent_sustained_frames = old_recent.change.sustain_frames;
  def_params.hold.enabled = old_recent.hold.enabled = hold;
  FlowMask def(a.size, def_params), old(b.size, old_recent);
  FlowImage d, o;
  long trail_def = 0, trail_old = 0, at_def = 0, frames = 0;
  for (int i = 0; i < 40; ++i) {
    def.process(a.frame(i), i, i, d);
    old.process(b.frame(i), i, i, o);
    if (i < 10) continue;  // the ring fills first
    ++frames;
    const int x = kSwingX0 + kSwingStep * i;
    // More than one step (plus 3 px of smoothing and growth) behind the stream.
    const cv::Rect trail(0, 10, std::max(0, x - kSwingStep - 3), a.size.height - 20);
    // Positions are recent's motion pixels (255); vacated motion (the hold's marking) is none.
    const cv::Mat dp = d.recent == 255, op = o.recent == 255;
    trail_def += count_in(dp, trail);
    trail_old += count_in(op, trail);
    at_def += count_in(dp, cv::Rect(x, 10, kSwingW, a.size.height - 20));
    // The chain (detection, d*) keeps its memory either way.
    EXPECT_EQ(cv::countNonZero(d.flow != o.flow), 0) << "frame " << i;
  }
  const long band_area = static_cast<long>(kSwingW) * (a.size.height - 20);
  // With the hold, the "old" run's trail is marked vacated too, so it shows no trail; the
  // hold variant rests on the absolute bounds below (without its background-frame count the
  // hold kept 27245 trail positions here).
  if (!hold) {
    EXPECT_GT(trail_old, frames * band_area)
        << "the sustained cue should leave a trail (else the test is weak)";
  }
  // Measured (seed 1): 151281 trail pixels before, 1377 with the default (stray pixels at the
  // trail's near edge), the stream itself in every frame.
  if (!hold) {
    EXPECT_LT(trail_def * 20, trail_old) << "recent must not keep the trail";
  }
  EXPECT_LT(trail_def, frames * band_area / 10) << "recent must not keep the trail";
  EXPECT_GT(at_def, frames * band_area * 3 / 4) << "recent must keep the stream where it is";
}

TEST(FlowMask, RecentHoldsNoTrailOfAStreamThatSwingsSideways) { recent_holds_no_trail(false); }
// With the still-stream hold: the stream is in view from the first frame, which the
// background starts from; the places it leaves must not then look "away from the background".
TEST(StreamHold, HoldsNoTrailOfAStreamInViewFromTheFirstFrame) { recent_holds_no_trail(true); }

// The stream of recent_holds_no_trail, the hold on: the sustained-only pixels behind it are a
// trace (recent_sustained_frames drops them as positions) and most of them show the background
// again (the hold marks them vacated). Dropping a position must not drop its vacated mark: the
// mark is what tells flow stereo that a block saw the stream leave, so that it takes no point
// from the smeared flow image there (FlowStereo's recent_fallback). The frame's final `recent`
// is read by nothing of the next frame, so the vacated marks must be exactly those of a mask
// that keeps every sustained pixel.
TEST(StreamHold, DroppingStaleSustainedPixelsKeepsTheirVacatedMarks) {
  const cv::Mat tex = swinging_stream_texture();
  Scene a = swinging_stream(tex), b = swinging_stream(tex);
  FlowMask::Params def_params, keep_all;
  def_params.hold.enabled = keep_all.hold.enabled = true;
  keep_all.recent_sustained_frames = keep_all.change.sustain_frames;
  ASSERT_LT(def_params.recent_sustained_frames, def_params.change.sustain_frames);
  FlowMask def(a.size, def_params), all(b.size, keep_all);
  FlowImage d, o;
  long vacated = 0, dropped = 0;
  for (int i = 0; i < 40; ++i) {
    def.process(a.frame(i), i, i, d);
    all.process(b.frame(i), i, i, o);
    const cv::Mat dv = d.recent == kVacatedMotion, ov = o.recent == kVacatedMotion;
    ASSERT_EQ(cv::countNonZero(dv != ov), 0) << "frame " << i << ": the same vacated marks";
    ASSERT_EQ(cv::countNonZero((d.recent == 255) & (o.recent != 255)), 0) << "frame " << i;
    vacated += cv::countNonZero(dv);
    dropped += cv::countNonZero((o.recent == 255) & (d.recent == 0));
  }
  EXPECT_GT(vacated, 1000) << "the hold marks the trail (else the test is weak)";
  EXPECT_GT(dropped, 100) << "stale sustained positions are dropped (else the test is weak)";
}

// The static textured scene with σ = 2 noise, 0.3 px vibration and 3 % flicker.
Scene static_noisy_scene(uint64_t seed) {
  Scene s;
  s.seed = seed;
  s.vibration_px = 0.3;
  s.flicker = 0.03;
  s.init();
  return s;
}

TEST(FlowMask, DefaultIgnoresStaticSceneWithNoiseVibrationAndFlicker) {
  for (uint64_t seed : {1u, 2u, 3u}) {
    Scene s = static_noisy_scene(seed);
    FlowMask def(s.size, FlowMask::Params{});
    FlowImage out;
    long recent = 0, flow = 0;
    for (int i = 0; i < 30; ++i) {
      def.process(s.frame(i), i, i, out);
      recent += cv::countNonZero(out.recent);
      flow += cv::countNonZero(out.flow);
    }
    EXPECT_EQ(recent, 0) << "seed " << seed;
    EXPECT_EQ(flow, 0) << "seed " << seed;
    const MotionCue::Stats& st = def.change_stats();
    EXPECT_GT(st.noise_a, 0.f);
  }
}

// The sustained test's lower threshold is safe only with its length test: on the static scene
// noise passes the mean test in compact clusters, which the length test removes.
TEST(FlowMask, SustainedLengthTestRemovesTheNoiseClustersTheMeanTestLetsThrough) {
  auto false_pixels = [](int min_length_px) {
    long recent = 0;
    for (uint64_t seed : {1u, 2u, 3u}) {
      Scene s = static_noisy_scene(seed);
      FlowMask::Params p;
      p.change.sustain_min_length_px = min_length_px;
      FlowMask m(s.size, p);
      FlowImage out;
      for (int i = 0; i < 30; ++i) {
        m.process(s.frame(i), i, i, out);
        recent += cv::countNonZero(out.recent);
      }
    }
    return recent;
  };
  EXPECT_GT(false_pixels(0), 0) << "without the length test the default mean threshold lets noise "
                                   "through (else this test is weak)";
  EXPECT_EQ(false_pixels(FlowMask::Params{}.change.sustain_min_length_px), 0);
}

TEST(FlowMask, DefaultIgnoresStaticSceneAtAnyNoiseLevel) {
  // Thresholds are relative to the measured noise: a camera 4x noisier is just as quiet.
  Scene s;
  s.noise_sigma = 8.0;
  s.vibration_px = 0.3;
  s.flicker = 0.03;
  s.init();
  FlowMask def(s.size, FlowMask::Params{});
  FlowImage out;
  long recent = 0;
  for (int i = 0; i < 30; ++i) {
    def.process(s.frame(i), i, i, out);
    recent += cv::countNonZero(out.recent);
  }
  EXPECT_LT(recent, 30 * 20);  // under 20 px per frame of 76800
}

TEST(MotionCue, MeasuresGlobalShiftAndGain) {
  const cv::Mat bg = texture({336, 256}, 1.5, 50, 200, 5);
  MotionCue cue({320, 240}, MotionCue::Params{});
  auto render = [&](double sx, double sy, double gain) {
    cv::Mat f;
    cv::warpAffine(bg, f, cv::Matx23d(1, 0, sx - 8, 0, 1, sy - 8), {320, 240}, cv::INTER_LINEAR);
    cv::Mat g;
    f.convertTo(g, CV_8U, gain);
    return g;
  };
  cue.process(render(0, 0, 1.0), 2.f);
  // Content moves 1.3 px left and 0.6 px down (warpAffine moves content by +(sx, sy)), 3 %
  // brighter.
  ASSERT_TRUE(cue.process(render(-1.3, 0.6, 1.03), 2.f));
  EXPECT_NEAR(cue.stats().shift_px[0], -1.3, 0.06);
  EXPECT_NEAR(cue.stats().shift_px[1], 0.6, 0.06);
  EXPECT_NEAR(cue.stats().gain, 1.03, 0.01);
}

TEST(FlowMask, DefaultRejectsRigidlyMovingTexturedObject) {
  // A textured 60x50 box moving 1 px/frame sideways over the static background (a container
  // carried by the robot): flagged by the paper's chain, suppressed by the default's rigid test.
  Scene s;
  s.init();
  const cv::Mat box = texture({60, 50}, 1.2, 30, 230, 77);
  auto frame = [&](int i) {
    cv::Mat f = s.frame(i);
    cv::Mat b8;
    box.convertTo(b8, CV_8U);
    b8.copyTo(f(cv::Rect(100 + i, 80, 60, 50)));
    return f;
  };
  FlowMask def(s.size, FlowMask::Params{});
  FlowMask::Params no_rigid;
  no_rigid.change.reject_rigid = false;
  FlowMask plain(s.size, no_rigid);
  FlowImage o1, o2;
  long with_rejection = 0, without = 0;
  for (int i = 0; i < 20; ++i) {
    const cv::Mat f = frame(i);
    def.process(f, i, i, o1);
    plain.process(f, i, i, o2);
    if (i < 3) continue;
    with_rejection += cv::countNonZero(o1.recent);
    without += cv::countNonZero(o2.recent);
  }
  EXPECT_GT(without, 17 * 100) << "the box's motion is visible to the change cue";
  EXPECT_LT(with_rejection, without / 20);
}

// ---- the rigid test against a whipping stream (MotionCue::Params::rigid_min_isotropy) ----

// Pixels of `r` in blocks the change cue holds as rigid motion.
long held_px_in(const MotionCue& cue, cv::Rect r, int block_px) {
  long n = 0;
  const std::vector<int>& hold = cue.rigid_hold();
  for (int by = 0; by < cue.block_rows(); ++by) {
    for (int bx = 0; bx < cue.block_cols(); ++bx) {
      if (hold[static_cast<size_t>(by * cue.block_cols() + bx)] <= 0) continue;
      n += (cv::Rect(bx * block_px, by * block_px, block_px, block_px) & r).area();
    }
  }
  return n;
}

// Runs the default and a no-rejection FlowMask over 30 frames of the static noisy scene with a
// painted object; returns the two sums of `recent` inside `area` (from frame 3) and the default's
// held pixels there.
struct RigidRun {
  long with_rejection = 0, without = 0, held = 0;
};
// The static noisy scene with a smoother background texture (3 px instead of 1.5), nearer the
// rendered scenes' floor and wall behind the stream: the structure of a block at a stream's
// side is more the side's. (Much smoother, 6 px and 40 gray levels, the global shift estimate
// follows the stream; in front of the 1.5 px texture the blocks' structure tensors are the
// background's, well conditioned, and the rigid test treats a stream as before
// rigid_min_isotropy.)
Scene smooth_background_scene(uint64_t seed) {
  Scene s = static_noisy_scene(seed);
  s.bg_sigma = 3;
  s.init();
  return s;
}

RigidRun run_rigid(const std::function<void(cv::Mat&, int)>& paint, cv::Rect area,
                   bool smooth_background,
                   const FlowMask::Params& def_params = FlowMask::Params{}) {
  Scene s = smooth_background ? smooth_background_scene(11) : static_noisy_scene(11);
  s.paint = [&paint](cv::Mat& f, int i, double, double) { paint(f, i); };
  FlowMask def(s.size, def_params);
  FlowMask::Params no_rigid = def_params;
  no_rigid.change.reject_rigid = false;
  FlowMask plain(s.size, no_rigid);
  FlowImage o1, o2;
  RigidRun r;
  for (int i = 0; i < 30; ++i) {
    const cv::Mat f = s.frame(i);
    def.process(f, i, i, o1);
    plain.process(f, i, i, o2);
    if (i < 3) continue;
    r.with_rejection += count_in(o1.recent, area);
    r.without += count_in(o2.recent, area);
    r.held += held_px_in(def.change_cue(), area, def_params.change.rigid_block_px);
  }
  return r;
}

TEST(FlowMask, DefaultRejectsATexturedObjectMovingRigidlyInAnyDirection) {
  // The textured box of DefaultRejectsRigidlyMovingTexturedObject carried sideways, carried
  // DOWN (along the falling direction, the default image-down: its motion is a fall's, but its
  // texture determines it in 2D), lifted, and shaken (±6 px at 3.5 Hz and 60 fps, still at the
  // turning points), in front of the scenes' background and of a smoother one: the rigid test
  // rejects it every time.
  const cv::Mat box = texture({60, 50}, 1.2, 30, 230, 77);
  struct Case {
    const char* name;
    std::function<cv::Point(int)> at;
  };
  const Case cases[] = {
      {"sideways", [](int i) { return cv::Point(100 + i, 80); }},
      {"down", [](int i) { return cv::Point(120, 60 + i); }},
      {"up", [](int i) { return cv::Point(120, 110 - i); }},
      {"shaken",
       [](int i) {
         return cv::Point(120 + static_cast<int>(std::lround(6 * std::sin(2 * CV_PI * i / 17.0))),
                          80);
       }},
  };
  for (const bool smooth : {false, true}) {
    for (const Case& c : cases) {
      const RigidRun r =
          run_rigid([&](cv::Mat& f, int i) { box.copyTo(f(cv::Rect(c.at(i), box.size()))); },
                    cv::Rect(80, 40, 140, 160), smooth);
      EXPECT_GT(r.without, 20 * 100)
          << c.name << smooth << ": the box's motion is visible to the change cue";
      EXPECT_LT(r.with_rejection, r.without / 20) << c.name << smooth;
    }
  }
}

// A 14 px powder-like stream (brighter than the background, blurred sides, faint sparse texture
// falling 12 px a frame) from the top of the image whose column whips sideways ±10 px at 3.5 Hz
// (the stream below a shaken container): its sides move a few px a frame, which one local
// translation explains (their normal flow), and the swept band is wider than
// rigid_min_extent_px. x0 is its centre at rest. In front of the smoother background.
Scene whipping_stream(const cv::Mat& tex, int x0) {
  Scene s = smooth_background_scene(12);
  s.paint = [&tex, x0](cv::Mat& f, int i, double, double) {
    const double cx = x0 + 10 * std::sin(2 * CV_PI * i / 17.0);
    const int off = tex.rows - 241 - (12 * i) % (tex.rows - 241);
    for (int y = 0; y < f.rows; ++y) {
      float* r = f.ptr<float>(y);
      const float* t = tex.ptr<float>(off + y);
      for (int x = std::max(0, static_cast<int>(cx) - 14);
           x < std::min(f.cols, static_cast<int>(cx) + 15); ++x) {
        // Coverage of [cx − 7, cx + 7] with 2 px ramps at the sides.
        const double d = std::abs(x + 0.5 - cx);
        const double c = std::clamp((9.0 - d) / 4.0, 0.0, 1.0);
        r[x] = static_cast<float>(r[x] +
                                  c * (0.6 * (215.0 - r[x]) + t[x - static_cast<int>(cx) + 14]));
      }
    }
  };
  return s;
}
// Sparse faint dots (the powder's grains), 29 px wide (the painted span), falling.
cv::Mat whipping_stream_texture() {
  cv::Mat t = texture({29, 240 * 40}, 0.8, 0, 1, 21);
  cv::threshold(t, t, 0.8, 1.0, cv::THRESH_TOZERO);
  return t * 30.0;
}

TEST(FlowMask, RigidTestKeepsTheStreamBelowAShakenTexturedBox) {
  // A 14 px stream (the shape of whipping_stream's, held still, with a dense texture falling
  // 12 px a frame) from the lower edge of the textured box of
  // DefaultRejectsATexturedObjectMovingRigidlyInAnyDirection shaken sideways above it (the
  // pouring container). The box is rejected; the stream's top, in the ring of blocks around
  // the box that the rigid test holds as its outline, is kept: its change is no translation
  // and goes on below the ring (MotionCue, the ring's exception).
  const cv::Mat box = texture({60, 50}, 1.2, 30, 230, 77);
  const cv::Mat tex = texture({29, 240 * 40}, 1.0, 0, 40, 31);
  Scene s = smooth_background_scene(13);
  const int x0 = 160;
  auto box_x = [](int i) {
    return 130 + static_cast<int>(std::lround(6 * std::sin(2 * CV_PI * i / 17.0)));
  };
  s.paint = [&](cv::Mat& f, int i, double, double) {
    const int off = tex.rows - 241 - (12 * i) % (tex.rows - 241);
    for (int y = 50; y < f.rows; ++y) {
      float* r = f.ptr<float>(y);
      const float* t = tex.ptr<float>(off + y);
      for (int x = x0 - 14; x < x0 + 15; ++x) {
        const double c = std::clamp((9.0 - std::abs(x + 0.5 - x0)) / 4.0, 0.0, 1.0);
        r[x] = static_cast<float>(r[x] + c * (0.6 * (215.0 - r[x]) + t[x - x0 + 14]));
      }
    }
    box.copyTo(f(cv::Rect(box_x(i), 0, box.cols, box.rows)));
  };
  FlowMask def(s.size, FlowMask::Params{});
  FlowMask::Params no_rigid;
  no_rigid.change.reject_rigid = false;
  Scene s2 = s;
  FlowMask plain(s.size, no_rigid);
  FlowImage d, o;
  // The stream's top: from the box's lower edge (y 50) down two blocks; and the box.
  const cv::Rect top(x0 - 12, 50, 24, 16), body(110, 0, 100, 48);
  long top_def = 0, top_plain = 0, body_def = 0, body_plain = 0;
  for (int i = 0; i < 40; ++i) {
    def.process(s.frame(i), i, i, d);
    plain.process(s2.frame(i), i, i, o);
    if (i < 6) continue;
    top_def += count_in(d.recent, top);
    top_plain += count_in(o.recent, top);
    body_def += count_in(d.recent, body);
    body_plain += count_in(o.recent, body);
  }
  EXPECT_GT(body_plain, 34 * 100) << "the box's motion is visible to the change cue";
  EXPECT_LT(body_def, body_plain / 10) << "the box is rejected";
  EXPECT_GT(top_plain, 34 * 50) << "the stream's top is visible to the change cue";
  // Measured (seed 13): 7232 of the 9450 motion pixels of the stream's top left; 4659 when every
  // ring block was held.
  ::testing::Test::RecordProperty("stream_top_kept",
                                  std::to_string(top_def) + " of " + std::to_string(top_plain));
  EXPECT_GT(top_def, top_plain * 2 / 3) << "the stream's top is kept";
}

TEST(FlowMask, RigidTestKeepsAThinStreamThatMovesWithTheShakenBox) {
  // A dark 4 px stream (faint texture falling 12 px a frame) hanging from the lower edge of the
  // textured box of DefaultRejectsATexturedObjectMovingRigidlyInAnyDirection, shaken sideways
  // (±6 px at 3.5 Hz) with it, in front of the finely textured background (a printed receiver
  // behind the stream). Moving sideways with the box, the stream's blocks are explained by one
  // translation and join the box's group; the group is held only in its slices across the fall
  // that are rigid_min_extent_px wide (MotionCue::Params::rigid_slice_test), so the stream
  // below the box's ring is kept and the box is still rejected.
  const cv::Mat box = texture({60, 50}, 1.2, 30, 230, 77);
  const cv::Mat tex = texture({9, 240 * 40}, 1.0, -8, 8, 41);
  auto box_x = [](int i) {
    return 130 + static_cast<int>(std::lround(6 * std::sin(2 * CV_PI * i / 17.0)));
  };
  const int x_rest = 160;  // the stream's centre at rest
  auto paint = [&](cv::Mat& f, int i) {
    const double cx = box_x(i) + 30;
    const int off = tex.rows - 241 - (12 * i) % (tex.rows - 241);
    for (int y = 50; y < 200; ++y) {
      float* r = f.ptr<float>(y);
      const float* t = tex.ptr<float>(off + y);
      for (int x = static_cast<int>(cx) - 4; x < static_cast<int>(cx) + 5; ++x) {
        // Coverage of [cx − 2, cx + 2] with 1 px ramps at the sides.
        const double c = std::clamp(3.0 - std::abs(x + 0.5 - cx), 0.0, 1.0);
        r[x] = static_cast<float>(r[x] + c * (40.0 - r[x] + t[x - static_cast<int>(cx) + 4]));
      }
    }
    box.copyTo(f(cv::Rect(box_x(i), 0, box.cols, box.rows)));
  };
  FlowMask::Params unsliced;
  unsliced.change.rigid_slice_test = false;
  // The stream below the box and its ring (y 64 on), over its sideways sweep; the box.
  const cv::Rect below(x_rest - 12, 64, 24, 136), body(110, 0, 100, 48);
  const RigidRun sliced = run_rigid(paint, below, false),
                 whole = run_rigid(paint, below, false, unsliced);
  const RigidRun box_run = run_rigid(paint, body, false);
  EXPECT_GT(box_run.without, 27 * 100) << "the box's motion is visible to the change cue";
  EXPECT_LT(box_run.with_rejection, box_run.without / 10) << "the box is rejected";
  EXPECT_GT(sliced.without, 27 * 100) << "the stream's motion is visible to the change cue";
  ::testing::Test::RecordProperty(
      "stream_kept", std::to_string(sliced.with_rejection) + " of " +
                         std::to_string(sliced.without) +
                         ", whole group held: " + std::to_string(whole.with_rejection) + ", held " +
                         std::to_string(whole.held) + " -> " + std::to_string(sliced.held));
  EXPECT_GT(whole.held, 27L * 64)
      << "holding the whole group takes the stream (else the test is weak)";
  EXPECT_LT(sliced.held, whole.held / 4) << "the stream's blocks are not held";
  EXPECT_GT(sliced.with_rejection, sliced.without * 3 / 4) << "the stream is kept";
}

TEST(FlowMask, RigidTestDoesNotSuppressAWhippingStream) {
  const int x0 = 160;
  const cv::Mat tex = whipping_stream_texture();
  Scene a = whipping_stream(tex, x0), b = whipping_stream(tex, x0);
  FlowMask::Params def_params, old_params;
  old_params.change.rigid_min_isotropy = 0;  // the rigid test before rigid_min_isotropy
  FlowMask def(a.size, def_params), old(b.size, old_params);
  FlowImage d, o;
  const cv::Rect swept(x0 - 20, 0, 40, a.size.height);
  long held_def = 0, held_old = 0, at_def = 0, at_old = 0;
  for (int i = 0; i < 60; ++i) {
    def.process(a.frame(i), i, i, d);
    old.process(b.frame(i), i, i, o);
    if (i < 10) continue;
    held_def += held_px_in(def.change_cue(), swept, def_params.change.rigid_block_px);
    held_old += held_px_in(old.change_cue(), swept, old_params.change.rigid_block_px);
    at_def += count_in(d.recent, swept);
    at_old += count_in(o.recent, swept);
  }
  // Measured (seed 12): the old test held 477952 px of the swept band over the 50 frames and
  // left 103 motion pixels in it; the default holds none and leaves 178984.
  EXPECT_GT(held_old, 50L * 64)
      << "the old rigid test takes the stream for a rigid object (else the test is weak)";
  EXPECT_EQ(held_def, 0) << "the stream's blocks are not held as rigid motion";
  EXPECT_GT(at_def, at_old + at_old / 4) << "so the stream's positions are kept";
}

// An untextured dark 30 px bar (the robot's arm) in front of the smoother background, moving
// sideways (shaken, ±6 px at 3.5 Hz) or down 1 px a frame.
TEST(FlowMask, RigidTestOnAnUntexturedArm) {
  auto bar = [](cv::Mat& f, cv::Point at) {
    f(cv::Rect(at, cv::Size(30, 150)) & cv::Rect({}, f.size())).setTo(40.0);
  };
  FlowMask::Params old_params;
  old_params.change.rigid_min_isotropy = 0;
  const cv::Rect area(90, 0, 150, 240);
  auto sideways = [&](cv::Mat& f, int i) {
    bar(f, {150 + static_cast<int>(std::lround(6 * std::sin(2 * CV_PI * i / 17.0))), 0});
  };
  auto down = [&](cv::Mat& f, int i) { bar(f, {150, i}); };
  // Moving sideways its change is at its two vertical sides: an edge-dominated group with its
  // edges along the falling direction, which the rigid test cannot tell from a whipping
  // stream's sides (RigidTestDoesNotSuppressAWhippingStream) and no longer rejects. (In the
  // pipeline the image ROI, a cone below the spout, and the planner's exclusion volumes keep
  // the arm out: docs/algorithms/flow_detection.md step 6.)
  const RigidRun side_def = run_rigid(sideways, area, true),
                 side_old = run_rigid(sideways, area, true, old_params);
  // Measured (seed 11): the old test held 153472 px of it and left 12590 of 37337 motion
  // pixels; the default holds 20800 (groups that take in its ends) and leaves 32073.
  EXPECT_GT(side_old.held, 0) << "the old test rejected the arm (else the test is weak)";
  EXPECT_LT(side_old.with_rejection, side_old.without / 2);
  EXPECT_LT(side_def.held, side_old.held / 4) << "the default mostly no longer holds it";
  EXPECT_GT(side_def.with_rejection, side_def.without * 3 / 4);
  // Moving down, its change is at its ends, horizontal edges: still rejected, though less
  // (measured: 13784 of 39907 motion pixels left, 1675 with the old test): the groups that
  // take in its long sides too are edge-dominated with the edges along the fall.
  const RigidRun down_def = run_rigid(down, area, true);
  EXPECT_GT(down_def.without, 20 * 30) << "the bar's ends are visible to the change cue";
  EXPECT_GT(down_def.held, 0);
  EXPECT_LT(down_def.with_rejection, down_def.without / 2);
}

// A smooth, untextured, tinted 3 px stream (like dish liquid) whose front falls 15 px a frame
// from frame `arrive`, hangs still, and is gone from frame `leave` on: once it stops falling
// nothing changes, so only the still-stream hold keeps it.
Scene still_stream_scene(int arrive, int leave) {
  Scene s;
  s.vibration_px = 0.3;
  s.flicker = 0.03;
  s.init();
  s.paint = [arrive, leave](cv::Mat& f, int i, double sx, double /*sy*/) {
    if (i < arrive || i >= leave) return;
    const int front = std::min(f.rows, (i - arrive + 1) * 15);
    for (int y = 0; y < front; ++y) {
      float* r = f.ptr<float>(y);
      for (int x = 148; x < 156; ++x) {
        // Coverage of [150, 153) shifted by the vibration, so the edges are sub-pixel.
        const double c = std::clamp(std::min(x + 1 - (150 + sx), (153 + sx) - x), 0.0, 1.0);
        r[x] = static_cast<float>(r[x] + c * (0.35 * (70.0 - r[x]) + 6.0));
      }
    }
  };
  return s;
}

TEST(StreamHold, KeepsAStillStreamUntilItLeaves) {
  const int arrive = 8, leave = 80;
  Scene a = still_stream_scene(arrive, leave), b = still_stream_scene(arrive, leave);
  FlowMask::Params on, off;
  on.hold.enabled = true;
  off.hold.enabled = false;
  FlowMask with(a.size, on), without(b.size, off);
  FlowImage wo, oo;
  const cv::Rect band(150, 10, 3, a.size.height - 20);
  int held_frames = 0, unheld_frames = 0, still = 0;
  long after = 0, away = 0;
  for (int i = 0; i < 100; ++i) {
    with.process(a.frame(i), i, i, wo);
    without.process(b.frame(i), i, i, oo);
    if (i >= 40 && i < leave) {  // long after the front reached the bottom (frame 24)
      ++still;
      // At least one of the band's three columns, whole.
      held_frames += count_in(wo.recent, band) > band.area() / 3;
      unheld_frames += count_in(oo.recent, band) > band.area() / 3;
      away +=
          cv::countNonZero(wo.recent) - count_in(wo.recent, cv::Rect(145, 0, 13, a.size.height));
    }
    // The vanishing is itself a change (the cue's, for its sustained ring and the OR); after
    // that nothing may remain.
    if (i >= leave + 12) after += cv::countNonZero(wo.recent);
  }
  EXPECT_EQ(unheld_frames, 0)
      << "without the hold the still stream is invisible (else the test is weak)";
  EXPECT_EQ(held_frames, still) << "the hold keeps the still stream in every frame";
  EXPECT_EQ(away, 0) << "nothing is held away from the stream";
  EXPECT_EQ(after, 0) << "the hold lets the stream go once it has left";
}

TEST(StreamHold, ShapeTestTurnedOnLaterHasItsBuffersAndKeepsAStillStream) {
  // The shape test's images are allocated only when it is on: turned on while running, it
  // must get them (else the union pass writes into an empty image), and a long thin still
  // stream passes it.
  const int arrive = 8, leave = 80;
  Scene a = still_stream_scene(arrive, leave);
  FlowMask::Params on;
  on.hold.enabled = true;
  FlowMask with(a.size, on);
  FlowImage wo;
  const cv::Rect band(150, 10, 3, a.size.height - 20);
  int held_frames = 0, still = 0;
  for (int i = 0; i < 70; ++i) {
    if (i == 4) {
      FlowMask::Params shaped = on;
      shaped.hold.seed_min_px = 32;
      shaped.hold.seed_min_length_px = 24;
      shaped.hold.seed_max_width_px = 24;
      with.set_params(shaped);
    }
    with.process(a.frame(i), i, i, wo);
    if (i >= 40) {
      ++still;
      held_frames += count_in(wo.recent, band) > band.area() / 3;
    }
  }
  EXPECT_EQ(held_frames, still) << "the thin still stream passes the shape test and is kept";
}

TEST(StreamHold, DoesNotKeepAnObjectThatMovedAndStopped) {
  // The textured box of DefaultRejectsRigidlyMovingTexturedObject moves 1 px/frame for 20
  // frames and then stands still: it differs from the background where it stopped, but it is
  // a rigid object, not a stream, and must not be held.
  Scene s = static_noisy_scene(4);
  const cv::Mat box = texture({60, 50}, 1.2, 30, 230, 77);
  s.paint = [&box](cv::Mat& f, int i, double, double) {
    box.copyTo(f(cv::Rect(100 + std::min(i, 20), 80, 60, 50)));
  };
  FlowMask::Params on;
  on.hold.enabled = true;
  FlowMask def(s.size, on);
  FlowImage out;
  int held_while_moving = 0, held_after = 0;
  for (int i = 0; i < 60; ++i) {
    def.process(s.frame(i), i, i, out);
    if (i < 20) held_while_moving = std::max(held_while_moving, def.held_pixels());
    if (i >= 30) held_after = std::max(held_after, def.held_pixels());
  }
  EXPECT_EQ(held_while_moving, 0);
  EXPECT_EQ(held_after, 0);
}

TEST(StreamHold, HoldsNothingInAStaticNoisyScene) {
  Scene s = static_noisy_scene(5);
  FlowMask::Params on;
  on.hold.enabled = true;
  FlowMask def(s.size, on);
  FlowImage out;
  int max_held = 0;
  for (int i = 0; i < 80; ++i) {
    def.process(s.frame(i), i, i, out);
    max_held = std::max(max_held, def.held_pixels());
  }
  EXPECT_EQ(max_held, 0);
  EXPECT_EQ(def.hold_restarts(), 0u) << "vibration is not a camera move";
}

// A recording's replay starts its flow stages from the live ones' saved state: from then on
// the two must agree exactly, although the history (here: the held still stream, whose
// arrival was before the save) reaches back before it.
TEST(FlowMask, ASavedStateContinuesExactly) {
  const int arrive = 8, leave = 80, save_at = 50;
  Scene a = still_stream_scene(arrive, leave);
  FlowMask::Params on;
  on.hold.enabled = true;
  FlowMask live(a.size, on), replay(a.size, on), fresh(a.size, on);
  FlowImage lo, ro, fo;
  std::vector<uint8_t> bytes;
  int differ_fresh = 0;
  for (int i = 0; i < 100; ++i) {
    const cv::Mat f = a.frame(i);
    if (i == save_at) {
      live.save_state(bytes);
      replay.load_state(bytes, "test");
    }
    live.process(f, i, i, lo);
    if (i < save_at) continue;
    replay.process(f, i, i, ro);
    fresh.process(f, i, i, fo);
    ASSERT_EQ(cv::norm(lo.recent, ro.recent, cv::NORM_INF), 0) << "frame " << i;
    ASSERT_EQ(cv::norm(lo.flow, ro.flow, cv::NORM_INF), 0) << "frame " << i;
    ASSERT_EQ(live.held_pixels(), replay.held_pixels()) << "frame " << i;
    differ_fresh += cv::norm(lo.recent, fo.recent, cv::NORM_INF) > 0;
  }
  EXPECT_GT(live.held_pixels() + differ_fresh, 0)
      << "a fresh start differs (else the test is weak)";
  EXPECT_GT(differ_fresh, 10);
  // Another image size, or bytes that are not a state, are refused.
  FlowMask other({a.size.width / 2, a.size.height}, on);
  EXPECT_THROW(other.load_state(bytes, "test"), InputError);
  std::vector<uint8_t> cut(bytes.begin(), bytes.begin() + static_cast<long>(bytes.size() / 2));
  EXPECT_THROW(replay.load_state(cut, "test"), InputError);
  EXPECT_THROW(replay.load_state(std::vector<uint8_t>(64, 0), "test"), InputError);
}

// Dark blobs (12 px tall, 6 wide) falling 9 px a frame down a column, one every 40 px, like
// jelly leaving a spout: the change cues also mark where a blob was a frame ago (the change as
// it leaves) and for a few frames after (the sustained cue's memory).
Scene falling_blobs_scene() {
  Scene s = static_noisy_scene(6);
  s.paint = [](cv::Mat& f, int i, double sx, double sy) {
    if (i < 10) return;
    const int shift = ((i - 10) * 9) % 40;
    for (int top = shift - 40; top < f.rows; top += 40) {
      const cv::Rect blob(150 + static_cast<int>(std::lround(sx)),
                          top + static_cast<int>(std::lround(sy)), 6, 12);
      f(blob & cv::Rect({}, f.size())).setTo(25.0);
    }
  };
  return s;
}

TEST(StreamHold, MarksTheTrailOfAFallingBlobAsVacated) {
  for (bool mark : {true, false}) {
    Scene s = falling_blobs_scene();
    FlowMask::Params p;
    p.hold.enabled = true;
    p.hold.mark_vacated = mark;
    FlowMask fm(s.size, p);
    FlowImage out;
    long inside = 0, outside = 0, vacated_outside = 0, blob_px = 0;
    for (int i = 0; i < 60; ++i) {
      fm.process(s.frame(i), i, i, out);
      if (i < 20) continue;
      // Where the blobs are now (±2 px for the vibration and the smoothing).
      cv::Mat now(s.size, CV_8UC1, cv::Scalar(0));
      const int shift = ((i - 10) * 9) % 40;
      for (int top = shift - 40; top < s.size.height; top += 40)
        now(cv::Rect(148, top - 2, 10, 16) & cv::Rect({}, s.size)).setTo(255);
      blob_px += cv::countNonZero(now);
      const cv::Mat motion = out.recent == 255, vac = out.recent == kVacatedMotion;
      inside += cv::countNonZero(motion & now);
      outside += cv::countNonZero(motion & ~now);
      vacated_outside += cv::countNonZero(vac & ~now);
    }
    if (mark) {
      EXPECT_GT(inside, blob_px / 4) << "the blobs themselves stay motion";
      EXPECT_LT(outside, inside / 10) << "hardly any motion (a position) where no blob is now";
      EXPECT_GT(vacated_outside, inside) << "the trail is there, marked vacated";
    } else {
      EXPECT_EQ(vacated_outside, 0) << "nothing is marked when the test is off";
      EXPECT_GT(outside, inside / 2)
          << "without the test the trail is motion (else this test is weak)";
    }
  }
}

// A faint transparent stream: the background seen through it, with a fine ripple of ±6 gray
// levels that falls 18 px a frame (its glints), in [150, 153) from frame `start` on. It is
// close to the background in every frame while it keeps changing.

const cv::Mat& ripple_texture() {
  static const cv::Mat tex = texture({3, 240 * 40}, 1.0, -6.0, 6.0, 21);
  return tex;
}
Scene transparent_stream_scene(int start) {
  Scene s = static_noisy_scene(8);
  s.paint = [start](cv::Mat& f, int i, double, double) {
    if (i < start) return;
    const cv::Mat& ripple = ripple_texture();
    const int off = ripple.rows - f.rows - 1 - (18 * i) % (ripple.rows - f.rows - 1);
    for (int y = 0; y < f.rows; ++y)
      for (int x = 0; x < 3; ++x) f.at<float>(y, 150 + x) += ripple.at<float>(off + y, x);
  };
  return s;
}

TEST(StreamHold, AFaintTransparentStreamIsNotTakenForVacatedMotion) {
  // Seen leaving (vacated_seen_leaving): only motion whose previous frame clearly differed
  // from the background is vacated. The old rule (every background-like motion pixel) marks
  // most of this stream vacated, so flow stereo would take no position on it.
  const int start = 40;  // the background has its first epoch's frames
  long kept[2] = {0, 0}, vacated[2] = {0, 0};
  for (bool seen_leaving : {true, false}) {
    Scene s = transparent_stream_scene(start);
    FlowMask::Params p;
    p.hold.vacated_seen_leaving = seen_leaving;
    FlowMask fm(s.size, p);
    FlowImage out;
    const cv::Rect band(149, 10, 5, s.size.height - 20);
    for (int i = 0; i < start + 40; ++i) {
      fm.process(s.frame(i), i, i, out);
      if (i < start + 10) continue;
      kept[seen_leaving] += cv::countNonZero(out.recent(band) == 255);
      vacated[seen_leaving] += cv::countNonZero(out.recent(band) == kVacatedMotion);
    }
  }
  EXPECT_GT(vacated[false], kept[false])
      << "the old rule vacates most of the stream (else this test is weak)";
  EXPECT_GT(kept[true], 3 * vacated[true]) << "seen leaving: the stream stays positions";
  EXPECT_GT(kept[true], 30L * 220 / 4) << "at least a quarter of a column per frame";
}

// A bright 3 px stream whose texture falls 18 px a frame, in view for frames [35, stop) (after
// the still-stream hold's first background epoch), on the noisy, vibrating, flickering static
// scene.
const cv::Mat& bright_stream_texture() {
  static const cv::Mat tex = texture({3, 240 * 40}, 1.0, 200, 250, 23);
  return tex;
}
Scene stopping_stream_scene(int stop) {
  Scene s = static_noisy_scene(9);
  s.paint = [stop](cv::Mat& f, int i, double sx, double) {
    if (i < 35 || i >= stop) return;
    const cv::Mat& tex = bright_stream_texture();
    const int off = tex.rows - f.rows - 1 - (18 * i) % (tex.rows - f.rows - 1);
    const int x0 = 150 + static_cast<int>(std::lround(sx));
    for (int y = 0; y < f.rows; ++y)
      for (int x = 0; x < 3; ++x) f.at<float>(y, x0 + x) = tex.at<float>(off + y, x);
  };
  return s;
}

TEST(FlowMask, FlowImageKeepsNoRegionWithoutCurrentMotion) {
  // flow_needs_current_motion: while the stream falls its flow image is the chain's, whole;
  // once it has gone, the temporal OR, the sustained ring and the dilations still hold its
  // memory for several frames, and the gate removes it as soon as no motion of the frame (not
  // vacated) is left in it.
  const int stop = 70;
  int last_flow[2] = {0, 0};
  long steady_diff = 0, steady_px = 0;
  Scene a = stopping_stream_scene(stop), b = stopping_stream_scene(stop);
  FlowMask::Params gated, plain;
  plain.flow_needs_current_motion = false;
  FlowMask g(a.size, gated), u(b.size, plain);
  FlowImage go, uo;
  for (int i = 0; i < stop + 30; ++i) {
    g.process(a.frame(i), i, i, go);
    u.process(b.frame(i), i, i, uo);
    if (i >= 45 && i < stop) {
      steady_px += cv::countNonZero(uo.flow);
      steady_diff += cv::countNonZero(go.flow != uo.flow);
    }
    if (cv::countNonZero(go.flow) > 0) last_flow[1] = i;
    if (cv::countNonZero(uo.flow) > 0) last_flow[0] = i;
  }
  EXPECT_GT(steady_px, 0);
  EXPECT_LT(steady_diff, steady_px / 100)
      << "the steady stream's flow image is (nearly) the chain's";
  EXPECT_GE(last_flow[0], stop + 8)
      << "without the gate the flow image outlives the stream (else this test is weak)";
  EXPECT_LE(last_flow[1], last_flow[0] - 4) << "the gate lets it go sooner";
  EXPECT_LE(last_flow[1], stop + 5)
      << "once the few pixels still changing after the stream are gone";
}

// A still stream is held; then the camera pans 10 px (1 px a frame, a wrist camera moving)
// and stops. The stream is at the background's depth, so it moves with the image.
struct PanResult {
  long old_column_after = 0;  // motion where the stream was before the pan, after it
  uint64_t restarts = 0;
  int held_before = 0;
  long allocations = 0;  // heap allocations inside process() after the first two frames
};
PanResult pan_with_held_stream(float camera_move_px) {
  Scene s = static_noisy_scene(8);
  FlowMask::Params p;
  p.hold.enabled = true;
  p.hold.camera_move_px = camera_move_px;
  FlowMask fm(s.size, p);
  FlowImage out;
  const cv::Mat big = texture({s.size.width + 200, s.size.height + 40}, 1.5, 50, 200, 99);
  cv::RNG rng(3);
  PanResult r;
  for (int i = 0; i < 140; ++i) {
    const double pan = std::clamp(i - 60, 0, 10);
    const double sx = pan + rng.gaussian(0.3), sy = 20 + rng.gaussian(0.3);
    cv::Mat f;
    cv::warpAffine(big, f, cv::Matx23d(1, 0, sx, 0, 1, sy), s.size,
                   cv::INTER_LINEAR | cv::WARP_INVERSE_MAP, cv::BORDER_REFLECT);
    if (i >= 8) {  // the still_stream_scene stream, at x = 150 - sx
      const int front = std::min(f.rows, (i - 7) * 15);
      for (int y = 0; y < front; ++y) {
        float* row = f.ptr<float>(y);
        for (int x = 130; x < 166; ++x) {
          const double c = std::clamp(std::min(x + 1 - (150 - sx), (153 - sx) - x), 0.0, 1.0);
          row[x] = static_cast<float>(row[x] + c * (0.35 * (70.0 - row[x]) + 6.0));
        }
      }
    }
    cv::Mat noise(s.size, CV_32F);
    rng.fill(noise, cv::RNG::NORMAL, 0, 2.0);
    f += noise;
    cv::Mat g;
    f.convertTo(g, CV_8U);
    g_news = 0;
    g_counting = i >= 2;
    fm.process(g, i, i, out);
    g_counting = false;
    r.allocations += g_news.load();
    if (i == 55) r.held_before = fm.held_pixels();
    if (i >= 75) r.old_column_after += count_in(out.recent, cv::Rect(149, 0, 5, s.size.height));
  }
  r.restarts = fm.hold_restarts();
  return r;
}

TEST(StreamHold, StartsAfreshWhenTheCameraMoves) {
  const PanResult on = pan_with_held_stream(StreamHold::Params{}.camera_move_px);
  EXPECT_GT(on.held_before, 300) << "the still stream is held before the pan";
  EXPECT_GE(on.restarts, 1u);
  EXPECT_EQ(on.old_column_after, 0) << "nothing stays where the stream was in the image";
  EXPECT_EQ(on.allocations, 0) << "the restart happens within process(): no allocation";
  const PanResult never = pan_with_held_stream(0.f);
  EXPECT_EQ(never.restarts, 0u);
  EXPECT_GT(never.old_column_after, 1000)
      << "without the restart the old column stays held (else the test is weak)";
}

TEST(FlowMask, ProcessAllocatesNothingAfterTheFirstFrame) {
  Scene s;
  s.band_w = 6;
  s.band_speed = 15;
  s.vibration_px = 0.3;
  s.init();
  std::vector<cv::Mat> frames;
  for (int i = 0; i < 10; ++i) frames.push_back(s.frame(i));  // the sustained ring fills at 7
  cv::MatAllocator* std_alloc = cv::Mat::getStdAllocator();
  CountingMatAllocator counting(std_alloc);
  FlowMask::Params with_hold;
  with_hold.hold.enabled = true;
  for (const FlowMask::Params& p : {FlowMask::paper_preset(), FlowMask::Params{}, with_hold}) {
    FlowMask fm(s.size, p);
    FlowImage out;
    fm.process(frames[0], 0, 0, out);
    fm.process(frames[1], 1, 1, out);
    cv::Mat::setDefaultAllocator(&counting);
    g_news = 0;
    counting.count = 0;
    g_counting = true;
    // Past the hold's first background epoch (30 frames), whose end renews its buffers, and
    // the sustained ring's filling (7 frames), after which stale sustained pixels are dropped.
    for (int i = 2; i < 70; ++i) fm.process(frames[static_cast<size_t>(2 + i % 8)], i, i, out);
    g_counting = false;
    cv::Mat::setDefaultAllocator(std_alloc);
    EXPECT_EQ(g_news.load(), 0);
    EXPECT_EQ(counting.count.load(), 0);
  }
}

TEST(FlowMask, RejectsBadInput) {
  FlowMask fm({64, 48}, FlowMask::Params{});
  FlowImage out;
  EXPECT_THROW(fm.process(cv::Mat(48, 65, CV_8U), 0, 0, out), InputError);
  EXPECT_THROW(fm.process(cv::Mat(48, 64, CV_8UC3), 0, 0, out), InputError);
  FlowMask::Params p;
  p.temporal_length = 0;
  EXPECT_THROW(fm.set_params(p), InputError);
  p = FlowMask::Params{};
  p.lk_window = 4;
  EXPECT_THROW(FlowMask({64, 48}, p), InputError);
}

}  // namespace
}  // namespace stereoflow
