// The falling-texture test (FallingTexture, run by FlowMask's default): generated scenes of a
// pour's distractors (a smooth container moving and tilting at the stream's apex, a shaken
// textured box, a vibrating high-contrast edge) and of streams (a thin fast stream beside the
// container, an arcing stream leaving the spout sideways at 0.5 m/s). Each case runs the default
// detector with the test on and off: off shows the case is hard (the change cue flags it or
// finds it), on must reject the distractor and keep the stream.
#include "daemon/core/falling_texture.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "daemon/core/flow_mask.hpp"
#include "daemon/core/input_error.hpp"

namespace stereoflow {
namespace {

constexpr double kFps = 60.0;
constexpr double kPxPerM = 1200.0;  // f / Z: e.g. f = 600 px at 0.5 m
constexpr double kG = 9.81;

// A static, mildly textured room seen by a noisy camera; objects are painted per frame.
struct Pour {
  cv::Size size{320, 240};
  double noise_sigma = 1.5;
  cv::Mat background;
  cv::RNG rng{11};
  std::function<void(cv::Mat&, int)> paint;

  Pour() {
    cv::Mat n(size, CV_32F);
    cv::RNG(5).fill(n, cv::RNG::UNIFORM, 0, 1);
    cv::GaussianBlur(n, n, cv::Size(0, 0), 2.5);
    cv::normalize(n, n, 120, 170, cv::NORM_MINMAX);
    background = n;
  }
  cv::Mat frame(int i) {
    cv::Mat f = background.clone();
    if (paint) paint(f, i);
    cv::Mat noise(size, CV_32F);
    rng.fill(noise, cv::RNG::NORMAL, 0, noise_sigma);
    f += noise;
    cv::Mat g;
    f.convertTo(g, CV_8U);
    return g;
  }
};

// A smooth (untextured) container: a dark rotated rectangle whose lower right corner is the
// spout at `spout`, tilted by `tilt_deg`, with antialiased edges.
void paint_container(cv::Mat& f, cv::Point2d spout, double tilt_deg, double gray) {
  const double a = tilt_deg * CV_PI / 180.0, c = std::cos(a), s = std::sin(a);
  const double w = 70, h = 90;  // px
  const cv::Point2d corners[4] = {{0, 0}, {-w, 0}, {-w, -h}, {0, -h}};
  constexpr int kShift = 4;
  std::vector<cv::Point> poly;
  for (const cv::Point2d& q : corners) {
    const double x = spout.x + c * q.x - s * q.y, y = spout.y + s * q.x + c * q.y;
    poly.emplace_back(static_cast<int>(std::lround(x * (1 << kShift))),
                      static_cast<int>(std::lround(y * (1 << kShift))));
  }
  cv::fillConvexPoly(f, poly, cv::Scalar(gray), cv::LINE_AA, kShift);
}

// A stream from `spout`: parcels emitted every 1/1200 s with horizontal speed vx (m/s) fall
// under gravity; each carries the brightness of its emission time (a varicose texture).
// Parcels emitted after s_end (s) are not there: the pour stopped, its tail falls away.
void paint_stream(cv::Mat& f, int frame, cv::Point2d spout, double vx, double radius,
                  double s_end = 1e9) {
  const double t = frame / kFps;
  for (int k = 0; k < 600; ++k) {
    const double tau = k / 1200.0;  // age of the parcel
    const double s = t - tau;       // its emission time
    if (s > s_end) continue;
    const double x = spout.x + vx * tau * kPxPerM, y = spout.y + 0.5 * kG * tau * tau * kPxPerM;
    if (y > f.rows + 4) break;
    const double b = 90 + 45 * std::sin(2 * CV_PI * 37 * s) +
                     30 * std::sin(2 * CV_PI * 91 * s + 1) + 20 * std::sin(2 * CV_PI * 173 * s + 2);
    cv::circle(
        f, cv::Point(static_cast<int>(std::lround(x * 16)), static_cast<int>(std::lround(y * 16))),
        static_cast<int>(radius * 16), cv::Scalar(b), cv::FILLED, cv::LINE_AA, 4);
  }
}

struct Counts {
  int frames = 0;         // frames with any motion in `recent`
  long pixels = 0;        // motion pixels in `recent` over the run
  long inside = 0;        // ...inside `region`
  int frames_region = 0;  // frames with at least min_px motion pixels inside `region`
};

Counts run(Pour& scene, const FlowMask::Params& p, int frames, cv::Rect region = {}, int min_px = 1,
           int first = 5) {
  FlowMask fm(scene.size, p);
  FlowImage out;
  Counts c;
  for (int i = 0; i < frames; ++i) {
    fm.process(scene.frame(i), i, i, out);
    if (i < first) continue;
    const cv::Mat moving = out.recent == 255;
    const int n = cv::countNonZero(moving);
    c.pixels += n;
    if (n > 0) ++c.frames;
    if (region.area() > 0) {
      const int r = cv::countNonZero(moving(region & cv::Rect({}, scene.size)));
      c.inside += r;
      if (r >= min_px) ++c.frames_region;
    }
  }
  return c;
}

FlowMask::Params with_fall(bool on) {
  FlowMask::Params p;
  p.fall.enabled = on;
  return p;
}

// The container's spout path: it moves ±15 px sideways at 1 Hz, ±8 px up and down at 1.7 Hz and
// tilts ±12° at 0.8 Hz, the spout near the top middle of the image.
cv::Point2d spout_at(int i) {
  const double t = i / kFps;
  return {170 + 15 * std::sin(2 * CV_PI * 1.0 * t), 80 + 8 * std::sin(2 * CV_PI * 1.7 * t)};
}
double tilt_at(int i) { return 12 * std::sin(2 * CV_PI * 0.8 * i / kFps); }

TEST(FallingTexture, RejectsASmoothContainerMovingAndTiltingAtTheApex) {
  Pour scene;
  scene.paint = [](cv::Mat& f, int i) { paint_container(f, spout_at(i), tilt_at(i), 60); };
  const Counts off = run(scene, with_fall(false), 120);
  const Counts on = run(scene, with_fall(true), 120);
  // Hard case: the change cue alone takes the smooth outline for motion in most frames.
  EXPECT_GT(off.frames, 60) << off.pixels;
  EXPECT_LE(on.frames, 2) << on.pixels;  // <= 2 % of 115 frames
}

TEST(FallingTexture, RejectsAShakenTexturedBoxInAnyDirection) {
  // A high-contrast textured box shaken ±6 px at 4 Hz (up to 2.5 px/frame), once sideways, once
  // up and down, and once carried down at 3 px/frame.
  cv::Mat tex(70, 60, CV_32F);
  cv::RNG(9).fill(tex, cv::RNG::UNIFORM, 0, 1);
  cv::GaussianBlur(tex, tex, cv::Size(0, 0), 1.2);
  cv::normalize(tex, tex, 30, 230, cv::NORM_MINMAX);
  for (int mode = 0; mode < 3; ++mode) {
    Pour scene;
    scene.paint = [&](cv::Mat& f, int i) {
      const double ph = 6 * std::sin(2 * CV_PI * 4.0 * i / kFps);
      double x = 130, y = 60;
      if (mode == 0) x += ph;
      if (mode == 1) y += ph;
      if (mode == 2) y += 3.0 * (i % 40);
      const cv::Matx23d m(1, 0, x, 0, 1, y);
      cv::warpAffine(tex, f, m, f.size(), cv::INTER_LINEAR, cv::BORDER_TRANSPARENT);
    };
    FlowMask::Params off = with_fall(false), on = with_fall(true);
    off.change.reject_rigid = on.change.reject_rigid = false;  // the falling test alone
    const Counts c_off = run(scene, off, 100);
    const Counts c_on = run(scene, on, 100);
    EXPECT_GT(c_off.frames, 50) << "mode " << mode;
    EXPECT_LE(c_on.frames, 2) << "mode " << mode << ": " << c_on.pixels << " px";
  }
}

TEST(FallingTexture, RejectsAVibratingHighContrastEdge) {
  // A black bar on the white wall whose own mount vibrates 0.4 px RMS (the global motion
  // estimate follows the room, not the bar).
  Pour scene;
  cv::RNG jitter(3);
  scene.paint = [&](cv::Mat& f, int) {
    const double dx = jitter.gaussian(0.4), dy = jitter.gaussian(0.4);
    cv::rectangle(f, cv::Rect(100, 0, 120, 240), cv::Scalar(235), cv::FILLED);
    const int s = 16;
    cv::rectangle(f, cv::Point(static_cast<int>((140 + dx) * s), static_cast<int>((20 + dy) * s)),
                  cv::Point(static_cast<int>((180 + dx) * s), static_cast<int>((220 + dy) * s)),
                  cv::Scalar(15), cv::FILLED, cv::LINE_AA, 4);
  };
  const Counts off = run(scene, with_fall(false), 100);
  const Counts on = run(scene, with_fall(true), 100);
  EXPECT_GT(off.frames, 20) << off.pixels;
  EXPECT_LE(on.frames, 2) << on.pixels;
}

TEST(FallingTexture, KeepsAThinFallingStreamBesideTheContainer) {
  // The moving, tilting container pours: a 3 px stream hangs from its spout (exit 0.1 m/s).
  Pour scene;
  scene.paint = [](cv::Mat& f, int i) {
    paint_container(f, spout_at(i), tilt_at(i), 60);
    paint_stream(f, i, spout_at(i), 0.1, 1.5);
  };
  // The stream's lower part, below the container (it moves with the spout: a wide box).
  const cv::Rect below(140, 120, 80, 120);
  const Counts off = run(scene, with_fall(false), 120, below, 40);
  const Counts on = run(scene, with_fall(true), 120, below, 40);
  EXPECT_GE(off.frames_region, 110);
  EXPECT_GE(on.frames_region, 110) << on.inside;
  // Most of the stream's motion survives the test.
  EXPECT_GT(on.inside, off.inside * 8 / 10);
  // ...and the container's far side, more than reach_px from the stream, does not.
  const cv::Rect far_side(40, 0, 70, 110);
  Counts far_on = run(scene, with_fall(true), 120, far_side, 1);
  const Counts far_off = run(scene, with_fall(false), 120, far_side, 1);
  EXPECT_GT(far_off.frames_region, 60);
  EXPECT_LE(far_on.frames_region, 2) << far_on.inside;
}

TEST(FallingTexture, KeepsAnArcingStreamLeavingAtHalfAMetrePerSecond) {
  Pour scene;
  const cv::Point2d spout(60, 20);
  scene.paint = [&](cv::Mat& f, int i) { paint_stream(f, i, spout, 0.5, 1.5); };
  // Where the arc is steeper than the fan: 2 cm below the spout and lower.
  const cv::Rect arc(60, 44, 260, 196);
  const Counts off = run(scene, with_fall(false), 90, arc, 40);
  const Counts on = run(scene, with_fall(true), 90, arc, 40);
  EXPECT_GE(off.frames_region, 80);
  EXPECT_GE(on.frames_region, 80) << on.inside;
  EXPECT_GT(on.inside, off.inside * 8 / 10);
}

TEST(FallingTexture, MotionEndsSoonAfterTheStreamsTailHasFallen) {
  // A still container pours until t = 1 s; the tail falls out of the image (200 px below the
  // spout, 0.167 m at 1200 px/m: 0.184 s, 11 frames) by frame 71.
  Pour scene;
  const cv::Point2d spout(160, 40);
  scene.paint = [&](cv::Mat& f, int i) {
    paint_container(f, spout, 0, 60);
    paint_stream(f, i, spout, 0.05, 1.5, 1.0);
  };
  const FlowMask::Params p = with_fall(true);
  FlowMask fm(scene.size, p);
  FlowImage out;
  int last = -1;
  for (int i = 0; i < 110; ++i) {
    fm.process(scene.frame(i), i, i, out);
    if (i > 5 && cv::countNonZero(out.recent == 255) > 0) last = i;
    if (i == 50) {
      EXPECT_GT(cv::countNonZero(out.recent == 255), 100);  // it was flowing
    }
  }
  EXPECT_GE(last, 60);
  EXPECT_LE(last, 71 + p.fall.memory_frames) << "motion lasted until frame " << last;
}

TEST(FallingTexture, ASavedStateContinuesExactly) {
  Pour a, b;
  auto paint = [](cv::Mat& f, int i) {
    paint_container(f, spout_at(i), tilt_at(i), 60);
    paint_stream(f, i, spout_at(i), 0.1, 1.5);
  };
  a.paint = b.paint = paint;
  const FlowMask::Params p = with_fall(true);
  FlowMask live(a.size, p);
  FlowImage out_live, out_replay;
  std::vector<cv::Mat> frames;
  for (int i = 0; i < 40; ++i) frames.push_back(a.frame(i));
  for (int i = 0; i < 20; ++i) live.process(frames[static_cast<size_t>(i)], i, i, out_live);
  std::vector<uint8_t> state;
  live.save_state(state);
  FlowMask replay(a.size, p);
  replay.load_state(state, "state");
  int moving = 0;
  for (int i = 20; i < 40; ++i) {
    live.process(frames[static_cast<size_t>(i)], i, i, out_live);
    replay.process(frames[static_cast<size_t>(i)], i, i, out_replay);
    EXPECT_EQ(cv::countNonZero(out_live.recent != out_replay.recent), 0) << "frame " << i;
    EXPECT_EQ(cv::countNonZero(out_live.flow != out_replay.flow), 0) << "frame " << i;
    moving += cv::countNonZero(out_live.recent) > 0;
  }
  EXPECT_GT(moving, 15);
  // Off, the gate keeps no state.
  FlowMask off(a.size, with_fall(false));
  EXPECT_LT(off.state_bytes(), live.state_bytes());
}

TEST(FallingTexture, RejectsBadParameters) {
  FallingTexture::Params p;
  p.near_px = p.min_px;
  EXPECT_THROW(FallingTexture::validate(p), InputError);
  p = {};
  p.strip_px = 6;
  EXPECT_THROW(FallingTexture::validate(p), InputError);
  p = {};
  p.max_px = p.min_px - 1;
  EXPECT_THROW(FallingTexture::validate(p), InputError);
  EXPECT_NO_THROW(FallingTexture::validate(FallingTexture::Params{}));
}

}  // namespace
}  // namespace stereoflow
