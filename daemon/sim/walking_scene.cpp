#include "daemon/sim/walking_scene.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <random>

#include <Eigen/Geometry>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/utility.hpp>
#include <opencv2/imgcodecs.hpp>

#include "daemon/core/input_error.hpp"
#include "daemon/io/sequence.hpp"

namespace stereoflow {
namespace fs = std::filesystem;
namespace {

constexpr double kEps = 1e-6;
// Texture seeds of the family's untrustworthy surfaces (outside the range of the textures_).
constexpr uint32_t kPosterSeed = 0xFFFF0001u, kStripeSeed = 0xFFFF0002u;

cv::Matx44d make_pose(const cv::Matx33d& R, const cv::Vec3d& t) {
  return {R(0, 0), R(0, 1), R(0, 2), t[0], R(1, 0), R(1, 1), R(1, 2), t[1],
          R(2, 0), R(2, 1), R(2, 2), t[2], 0,       0,       0,       1};
}
cv::Matx33d rotation_of(const cv::Matx44d& T) {
  return {T(0, 0), T(0, 1), T(0, 2), T(1, 0), T(1, 1), T(1, 2), T(2, 0), T(2, 1), T(2, 2)};
}
cv::Vec3d translation_of(const cv::Matx44d& T) { return {T(0, 3), T(1, 3), T(2, 3)}; }

// Ground pose (x, y, heading) of a base moving from the origin at heading 0 with speed
// v0 + a s and yaw rate w for s in [0, t] (t may be negative: the integral runs backwards).
cv::Vec3d ramp_pose(double v0, double a, double w, double t) {
  if (std::fabs(w) < 1e-9) return {v0 * t + 0.5 * a * t * t, 0.0, 0.0};
  const double th = w * t, s = std::sin(th), c = std::cos(th);
  return {v0 * s / w + a * (t * s / w + (c - 1.0) / (w * w)),
          v0 * (1.0 - c) / w + a * (-t * c / w + s / (w * w)), th};
}

// Continues ground pose g at constant speed v and yaw rate w for dt seconds.
cv::Vec3d twist_pose(const cv::Vec3d& g, double v, double w, double dt) {
  if (std::fabs(w) < 1e-9)
    return {g[0] + v * std::cos(g[2]) * dt, g[1] + v * std::sin(g[2]) * dt, g[2]};
  const double th = g[2] + w * dt;
  return {g[0] + v / w * (std::sin(th) - std::sin(g[2])),
          g[1] + v / w * (std::cos(g[2]) - std::cos(th)), th};
}

}  // namespace

WalkingScene::WalkingScene(const WalkingSceneParams& params) : params_(params) {
  if (params_.image_size.width < 64 || params_.image_size.height < 48)
    throw InputError("walking_scene.image_size", "too small");
  if (params_.frames < 1) throw InputError("walking_scene.frames", "must be >= 1");
  if (params_.people < 0 || params_.people > 3)
    throw InputError("walking_scene.people", "must be 0..3");
  if (params_.fps <= 0) throw InputError("walking_scene.fps", "must be > 0");
  if (params_.supersample < 1) throw InputError("walking_scene.supersample", "must be >= 1");
  // Camera optical axes in the base frame: x_c = -y_b (right), y_c = -z_b (down), z_c = x_b.
  const cv::Matx33d R_bc(0, 0, 1, -1, 0, 0, 0, -1, 0);
  T_base_camera_ = make_pose(R_bc, {params_.camera_forward_m, 0.0, params_.camera_height_m});

  if (!(params_.vibration_px >= 0.0))
    throw InputError("walking_scene.vibration_px", "must be >= 0");
  if (!(params_.lighting_change >= 0.0 && params_.lighting_change < 1.0))
    throw InputError("walking_scene.lighting_change", "must be in [0, 1)");
  if (!(params_.odometry_noise_m >= 0.0) || !(params_.odometry_noise_deg >= 0.0) ||
      !(params_.odometry_latency_s >= 0.0))
    throw InputError("walking_scene.odometry", "noise and latency must be >= 0");
  if (!std::isfinite(params_.robot_accel_mps2) ||
      (params_.robot_accel_mps2 != 0.0 &&
       !(params_.robot_speed_mps >= 0.0 && params_.robot_speed_mps <= params_.robot_max_speed_mps)))
    throw InputError("walking_scene.robot_accel_mps2",
                     "finite; when accelerating, the speed must be in [0, robot_max_speed_mps]");
  {
    // Its own generator: the scene's other draws do not depend on whether the rig shakes.
    std::mt19937 shake_rng(params_.seed * 7919u + 13u);
    std::uniform_real_distribution<double> u01(0.0, 1.0);
    // Three sinusoids of amplitude a have an RMS of a * sqrt(3 / 2).
    const double per_wave = 1.0 / std::sqrt(1.5);
    const double rms_rad[3] = {params_.vibration_px / params_.focal_px,
                               params_.vibration_px / params_.focal_px,
                               params_.vibration_px / (0.5 * params_.image_size.width)};
    for (int axis = 0; axis < 3; ++axis)
      for (Wave& w : shake_[axis])
        w = {rms_rad[axis] * per_wave, 4.0 + 10.0 * u01(shake_rng), 2.0 * CV_PI * u01(shake_rng)};
  }

  room_lo_ = {-3.0, -4.0, 0.0};
  room_hi_ = {14.0, 4.0, 3.0};
  std::mt19937 rng(params_.seed);
  std::uniform_real_distribution<double> jit(-1.0, 1.0);
  const struct {
    double x, y, sx, sy, sz;
  } boxes[] = {{5.0, 2.9, 0.8, 0.8, 1.0},
               {7.0, -3.2, 1.0, 0.8, 1.4},
               {3.0, -3.4, 0.6, 0.6, 0.8},
               {11.5, 1.2, 1.2, 0.6, 1.0},
               {9.0, 3.2, 0.4, 0.4, 3.0}};
  uint32_t tex = 2;
  for (const auto& b : boxes) {
    const double x = b.x + 0.2 * jit(rng), y = b.y + 0.1 * jit(rng);
    boxes_.push_back(
        {{x - b.sx / 2, y - b.sy / 2, 0.0}, {x + b.sx / 2, y + b.sy / 2, b.sz}, tex++});
  }
  // People: one crossing in front of the robot, one approaching diagonally, one far away.
  const struct {
    double x, y, vx, vy;
  } paths[] = {{4.0, 2.2, 0.0, -1.2}, {8.0, -2.0, -0.82, 0.57}, {10.5, -2.0, -0.3, 0.75}};
  for (int k = 0; k < params_.people; ++k) {
    WalkingPerson p;
    p.id = k + 1;
    p.start_xy = {paths[k].x + 0.3 * jit(rng), paths[k].y + 0.2 * jit(rng)};
    const double speed_scale = 1.0 + 0.08 * jit(rng);
    p.velocity_xy = {paths[k].vx * speed_scale, paths[k].vy * speed_scale};
    p.radius_m = 0.21 + 0.02 * jit(rng);
    p.height_m = 1.42 + 0.06 * jit(rng);
    p.texture_seed = tex++;
    people_.push_back(p);
  }
  textures_.emplace_back(params_.seed * 7919u + 1u);  // room
  for (uint32_t s = 2; s < tex; ++s) textures_.emplace_back(params_.seed * 7919u + s);
}

StereoCalibration WalkingScene::calibration() const {
  StereoCalibration c;
  c.image_size = params_.image_size;
  const double cx = (params_.image_size.width - 1) * 0.5,
               cy = (params_.image_size.height - 1) * 0.5;
  c.K1 = cv::Matx33d(params_.focal_px, 0, cx, 0, params_.focal_px, cy, 0, 0, 1);
  c.K2 = c.K1;
  c.D1 = cv::Mat::zeros(1, 5, CV_64F);
  c.D2 = cv::Mat::zeros(1, 5, CV_64F);
  c.R = cv::Matx33d::eye();
  c.T = cv::Vec3d(-params_.baseline_m, 0, 0);
  c.T_world_camera = T_base_camera_;
  return c;
}

int64_t WalkingScene::t_ns(int i) const {
  const double period_ns = 1e9 / params_.fps;
  // Deterministic capture jitter, as a real camera's timestamps show.
  const uint32_t h = (static_cast<uint32_t>(i) + 1u) * 2654435761u ^ params_.seed;
  const double j =
      (static_cast<double>(h % 2001u) / 1000.0 - 1.0) * static_cast<double>(params_.jitter_ns);
  return params_.t0_ns + static_cast<int64_t>(std::llround(i * period_ns + (i == 0 ? 0.0 : j)));
}

double WalkingScene::time_s(int i) const {
  return static_cast<double>(t_ns(i) - params_.t0_ns) * 1e-9;
}

cv::Matx44d WalkingScene::T_world_base(double t) const {
  const double v0 = params_.robot_speed_mps, w = params_.robot_yaw_rate_radps;
  const double a = params_.robot_accel_mps2, v_max = params_.robot_max_speed_mps;
  cv::Vec3d g;
  if (a == 0.0) {
    g = twist_pose({0, 0, 0}, v0, w, t);
  } else {
    // The speed ramps between the times it is 0 and v_max; beyond them the base stands (0) or
    // drives at v_max.
    const double t_zero = -v0 / a, t_max = (v_max - v0) / a;
    const double lo = std::min(t_zero, t_max), hi = std::max(t_zero, t_max);
    const double tc = std::clamp(t, lo, hi);
    g = ramp_pose(v0, a, w, tc);
    const bool beyond_max = (t > hi && hi == t_max) || (t < lo && lo == t_max);
    if (beyond_max) g = twist_pose(g, v_max, w, t - tc);
  }
  const double th = g[2];
  const cv::Matx33d R(std::cos(th), -std::sin(th), 0, std::sin(th), std::cos(th), 0, 0, 0, 1);
  return make_pose(R, {g[0], g[1], 0.0});
}

cv::Matx44d WalkingScene::reported_odometry(int i) const {
  const cv::Matx44d T = T_world_base(time_s(i) - params_.odometry_latency_s);
  if (params_.odometry_noise_m <= 0.0 && params_.odometry_noise_deg <= 0.0) return T;
  std::mt19937 rng(params_.seed * 104729u + static_cast<uint32_t>(i) * 31u + 5u);
  std::normal_distribution<double> n01(0.0, 1.0);
  const double dx = params_.odometry_noise_m * n01(rng), dy = params_.odometry_noise_m * n01(rng);
  const double dth = params_.odometry_noise_deg * CV_PI / 180.0 * n01(rng);
  const cv::Matx33d Rz(std::cos(dth), -std::sin(dth), 0, std::sin(dth), std::cos(dth), 0, 0, 0, 1);
  const cv::Matx44d noise = make_pose(Rz, {dx, dy, 0.0});
  return noise * T;
}

cv::Matx44d WalkingScene::T_mount_camera(double t) const {
  cv::Vec3d angles(0, 0, 0);
  for (int axis = 0; axis < 3; ++axis)
    for (const Wave& w : shake_[axis])
      angles[axis] += w.amplitude_rad * std::sin(2.0 * CV_PI * w.freq_hz * t + w.phase);
  cv::Matx33d R;
  cv::Rodrigues(angles, R);
  return make_pose(R, {0.0, 0.0, 0.0});
}

cv::Matx44d WalkingScene::T_world_camera(double t) const {
  return T_world_base(t) * T_base_camera_ * T_mount_camera(t);
}

float WalkingScene::surface_shade(const cv::Vec3d&, const cv::Vec3d& n, uint32_t seed, double s,
                                  double t) const {
  static const cv::Vec3d light = cv::normalize(cv::Vec3d(0.3, 0.5, 0.8));
  const float lambert = static_cast<float>(std::fabs(n.dot(light)));
  if (seed == kPosterSeed) return 0.55f * (0.6f + 0.4f * lambert);
  if (seed == kStripeSeed)  // t runs along the wall (x)
    return (0.5f + 0.3f * static_cast<float>(std::sin(2.0 * CV_PI * t / 0.25))) *
           (0.6f + 0.4f * lambert);
  const float tex =
      textures_[std::min<size_t>(seed == 0 ? 0 : seed - 1, textures_.size() - 1)].at(s, t);
  return tex * (0.6f + 0.4f * lambert);
}

WalkingScene::Hit WalkingScene::cast(const cv::Vec3d& o, const cv::Vec3d& d, double t_s,
                                     bool shade) const {
  Hit best;
  best.t = 1e30;
  cv::Vec3d best_n(0, 0, 1);
  uint32_t best_seed = 0;
  double best_s = 0, best_t2 = 0;
  // Room: the ray leaves the box it starts in.
  for (int a = 0; a < 3; ++a) {
    if (std::fabs(d[a]) < kEps) continue;
    const double plane = d[a] > 0 ? room_hi_[a] : room_lo_[a];
    const double t = (plane - o[a]) / d[a];
    if (t > kEps && t < best.t) {
      best.t = t;
      best.id = 0;
      best_n = cv::Vec3d(0, 0, 0);
      best_n[a] = d[a] > 0 ? -1 : 1;
      best_seed = 1;
      const cv::Vec3d p = o + d * t;
      const int a1 = (a + 1) % 3, a2 = (a + 2) % 3;
      best_s = p[a1] + 37.0 * a;
      best_t2 = p[a2];
      // The family's untrustworthy surfaces on the side walls (y = +-4 m), x 3-9 m.
      if (a == 1 && p[0] >= 3.0 && p[0] <= 9.0 && p[2] >= 0.3 && p[2] <= 2.6) {
        if (d[a] > 0 && params_.untextured_poster) best_seed = kPosterSeed;
        if (d[a] < 0 && params_.repetitive_wall) best_seed = kStripeSeed;
      }
    }
  }
  for (const Box& b : boxes_) {
    double t0 = -1e30, t1 = 1e30;
    int axis = -1;
    bool miss = false;
    for (int a = 0; a < 3; ++a) {
      if (std::fabs(d[a]) < kEps) {
        if (o[a] < b.lo[a] || o[a] > b.hi[a]) miss = true;
        continue;
      }
      double ta = (b.lo[a] - o[a]) / d[a], tb = (b.hi[a] - o[a]) / d[a];
      if (ta > tb) std::swap(ta, tb);
      if (ta > t0) {
        t0 = ta;
        axis = a;
      }
      t1 = std::min(t1, tb);
    }
    if (miss || axis < 0 || t0 > t1 || t0 <= kEps || t0 >= best.t) continue;
    best.t = t0;
    best.id = 0;
    best_n = cv::Vec3d(0, 0, 0);
    best_n[axis] = d[axis] > 0 ? -1 : 1;
    best_seed = b.seed;
    const cv::Vec3d p = o + d * t0;
    best_s = p[(axis + 1) % 3];
    best_t2 = p[(axis + 2) % 3];
  }
  for (const WalkingPerson& person : people_) {
    const cv::Vec2d c = person.position_at(t_s);
    // Body: vertical cylinder.
    const double ox = o[0] - c[0], oy = o[1] - c[1];
    const double A = d[0] * d[0] + d[1] * d[1];
    if (A > kEps) {
      const double B = 2 * (ox * d[0] + oy * d[1]);
      const double C = ox * ox + oy * oy - person.radius_m * person.radius_m;
      const double disc = B * B - 4 * A * C;
      if (disc >= 0) {
        const double sq = std::sqrt(disc);
        for (double t : {(-B - sq) / (2 * A), (-B + sq) / (2 * A)}) {
          if (t <= kEps || t >= best.t) continue;
          const double z = o[2] + d[2] * t;
          if (z < 0 || z > person.height_m) continue;
          const double lx = ox + d[0] * t, ly = oy + d[1] * t;
          best.t = t;
          best.id = person.id;
          best_n = cv::Vec3d(lx, ly, 0) * (1.0 / person.radius_m);
          best_seed = person.texture_seed;
          best_s = std::atan2(ly, lx) * person.radius_m;
          best_t2 = z;
          break;
        }
      }
    }
    // Head: sphere above the body.
    const cv::Vec3d hc(c[0], c[1], person.height_m + person.head_radius_m * 0.9);
    const cv::Vec3d oc = o - hc;
    const double b2 = oc.dot(d), c2 = oc.dot(oc) - person.head_radius_m * person.head_radius_m;
    const double disc2 = b2 * b2 - c2;
    if (disc2 >= 0) {
      const double t = -b2 - std::sqrt(disc2);
      if (t > kEps && t < best.t) {
        const cv::Vec3d l = oc + d * t;
        best.t = t;
        best.id = person.id;
        best_n = l * (1.0 / person.head_radius_m);
        best_seed = person.texture_seed;
        best_s = std::atan2(l[1], l[0]) * person.head_radius_m + 5.0;
        best_t2 = l[2] + 5.0;
      }
    }
  }
  best.point = o + d * best.t;
  if (shade && best.id >= 0)
    best.shade = surface_shade(best.point, best_n, best_seed, best_s, best_t2);
  return best;
}

void WalkingScene::render_camera(const cv::Matx44d& T_wc, double t_s, double gain,
                                 uint32_t noise_seed, cv::Mat& out) const {
  const cv::Size size = params_.image_size;
  out.create(size, CV_8UC1);
  const cv::Matx33d R = rotation_of(T_wc);
  const cv::Vec3d C = translation_of(T_wc);
  const double f = params_.focal_px;
  const double cx = (size.width - 1) * 0.5, cy = (size.height - 1) * 0.5;
  const int ss = params_.supersample;
  const double light = 1.0 + params_.lighting_change * std::sin(2.0 * CV_PI * 0.4 * t_s);
  cv::parallel_for_(cv::Range(0, size.height), [&](const cv::Range& rows) {
    for (int v = rows.start; v < rows.end; ++v) {
      std::mt19937 rng(noise_seed * 1000003u + static_cast<uint32_t>(v));
      std::normal_distribution<double> noise(0.0, params_.noise_sigma);
      uint8_t* row = out.ptr<uint8_t>(v);
      for (int u = 0; u < size.width; ++u) {
        double sum = 0;
        for (int sy = 0; sy < ss; ++sy) {
          for (int sx = 0; sx < ss; ++sx) {
            const double pu = u + (sx + 0.5) / ss - 0.5, pv = v + (sy + 0.5) / ss - 0.5;
            const cv::Vec3d dc = cv::normalize(cv::Vec3d((pu - cx) / f, (pv - cy) / f, 1.0));
            const Hit h = cast(C, R * dc, t_s, true);
            sum += h.shade;
          }
        }
        const double value = (25.0 + 210.0 * sum / (ss * ss)) * gain * light +
                             (params_.noise_sigma > 0 ? noise(rng) : 0.0);
        row[u] = cv::saturate_cast<uint8_t>(value);
      }
    }
  });
}

void WalkingScene::render(int i, cv::Mat& left, cv::Mat& right) const {
  const double t = time_s(i);
  const uint32_t noise_seed = params_.seed * 2u + static_cast<uint32_t>(i) * 7u;
  render_side(t, Side::kLeft, noise_seed, left);
  render_side(t, Side::kRight, noise_seed + 3u, right);
}

void WalkingScene::render_side(double t_s, Side side, uint32_t noise_seed, cv::Mat& out) const {
  const cv::Matx44d T_wl = T_world_camera(t_s);
  if (side == Side::kLeft) {
    render_camera(T_wl, t_s, 1.0, noise_seed, out);
    return;
  }
  // The right camera sits at +baseline along the left camera's x axis.
  const cv::Matx44d T_lr = make_pose(cv::Matx33d::eye(), {params_.baseline_m, 0, 0});
  render_camera(T_wl * T_lr, t_s, params_.right_gain, noise_seed, out);
}

std::vector<std::string> walking_scenario_names() { return {"walking", "walking_static"}; }

WalkingFamilyKind walking_family_kind(uint32_t seed) {
  return static_cast<WalkingFamilyKind>(seed % 3u);
}

const char* walking_family_kind_name(WalkingFamilyKind kind) {
  switch (kind) {
    case WalkingFamilyKind::kStatic:
      return "static";
    case WalkingFamilyKind::kSlow:
      return "slow";
    case WalkingFamilyKind::kPeople:
      return "people";
  }
  return "";
}

WalkingSceneParams walking_family_member(uint32_t seed, int frames) {
  WalkingSceneParams p;
  p.seed = seed;
  p.frames = frames;
  // Its own generator: the member's draws, then the scene's own from p.seed.
  std::mt19937 rng(seed * 2654435761u + 977u);
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  switch (walking_family_kind(seed)) {
    case WalkingFamilyKind::kStatic:
      p.people = 0;
      p.robot_speed_mps = 0.0;
      p.robot_yaw_rate_radps = 0.0;
      break;
    case WalkingFamilyKind::kSlow:
      p.people = 0;
      p.robot_speed_mps = 0.15;
      p.robot_yaw_rate_radps = 0.02;
      break;
    case WalkingFamilyKind::kPeople:
      p.people = 1 + static_cast<int>(u01(rng) * 3.0 - 1e-9);
      break;
  }
  p.vibration_px = 0.5 * u01(rng);
  p.untextured_poster = u01(rng) < 0.5;
  p.repetitive_wall = u01(rng) < 0.5;
  p.lighting_change = 0.15 * u01(rng);
  p.odometry_noise_m = 0.003 * u01(rng);
  p.odometry_noise_deg = 0.1 * u01(rng);
  p.odometry_latency_s = 0.06 * u01(rng);
  // Drawn last, so the draws above are those of the family before it had acceleration.
  const bool accelerates = u01(rng) < 0.5;
  const double sign = u01(rng) < 0.5 ? -1.0 : 1.0, magnitude = 0.2 + 0.6 * u01(rng);
  if (walking_family_kind(seed) != WalkingFamilyKind::kStatic && accelerates)
    p.robot_accel_mps2 = sign * magnitude;
  return p;
}

bool is_walking_scenario(const std::string& name) {
  for (const std::string& n : walking_scenario_names())
    if (n == name) return true;
  return false;
}

WalkingSceneParams walking_scenario(const std::string& name, uint32_t seed, cv::Size size,
                                    double fps) {
  if (!is_walking_scenario(name))
    throw InputError("walking_scene.scenario", "unknown scenario '" + name + "'");
  WalkingSceneParams p;
  p.seed = seed;
  p.people = name == "walking_static" ? 0 : 3;
  p.focal_px *= static_cast<double>(size.width) / p.image_size.width;
  p.image_size = size;
  p.fps = fps;
  return p;
}

void WalkingScene::truth(int i, WalkingTruth& out) const {
  const cv::Size size = params_.image_size;
  out.disparity_px.create(size, CV_32F);
  out.prev_disparity_px.create(size, CV_32F);
  out.flow_px.create(size, CV_32FC2);
  out.flow_valid.create(size, CV_8UC1);
  out.ids.create(size, CV_8UC1);
  const double t = time_s(i);
  const double tp = i > 0 ? time_s(i - 1) : t;
  const cv::Matx44d T_wc = T_world_camera(t), T_wp = T_world_camera(tp);
  const cv::Matx33d R = rotation_of(T_wc), Rp = rotation_of(T_wp);
  const cv::Vec3d C = translation_of(T_wc), Cp = translation_of(T_wp);
  const double f = params_.focal_px, fb = f * params_.baseline_m;
  const double cx = (size.width - 1) * 0.5, cy = (size.height - 1) * 0.5;
  cv::parallel_for_(cv::Range(0, size.height), [&](const cv::Range& rows) {
    for (int v = rows.start; v < rows.end; ++v) {
      float* disp = out.disparity_px.ptr<float>(v);
      float* dprev = out.prev_disparity_px.ptr<float>(v);
      cv::Vec2f* flow = out.flow_px.ptr<cv::Vec2f>(v);
      uint8_t* ok = out.flow_valid.ptr<uint8_t>(v);
      uint8_t* ids = out.ids.ptr<uint8_t>(v);
      for (int u = 0; u < size.width; ++u) {
        const cv::Vec3d dc((u - cx) / f, (v - cy) / f, 1.0);
        const Hit h = cast(C, R * cv::normalize(dc), t, false);
        disp[u] = 0.f;
        dprev[u] = 0.f;
        flow[u] = {0.f, 0.f};
        ok[u] = 0;
        ids[u] = static_cast<uint8_t>(std::max(h.id, 0));
        if (h.id < 0) continue;
        const cv::Vec3d pc = R.t() * (h.point - C);
        disp[u] = static_cast<float>(fb / pc[2]);
        if (i == 0) continue;
        cv::Vec3d wp = h.point;
        if (h.id > 0) {
          const WalkingPerson& p = people_[static_cast<size_t>(h.id - 1)];
          const cv::Vec2d shift = p.position_at(t) - p.position_at(tp);
          wp -= cv::Vec3d(shift[0], shift[1], 0);
        }
        const cv::Vec3d q = Rp.t() * (wp - Cp);
        if (q[2] <= 0) continue;
        const double up = f * q[0] / q[2] + cx, vp = f * q[1] / q[2] + cy;
        if (up < 0 || vp < 0 || up > size.width - 1 || vp > size.height - 1) continue;
        flow[u] = {static_cast<float>(up - u), static_cast<float>(vp - v)};
        dprev[u] = static_cast<float>(fb / q[2]);
        ok[u] = 255;
      }
    }
  });
}

std::vector<WalkingPersonTruth> WalkingScene::people_truth(int i, const cv::Mat& ids) const {
  std::vector<WalkingPersonTruth> out;
  const double t = time_s(i);
  const cv::Matx44d T_wc = T_world_camera(t);
  const cv::Matx33d R = rotation_of(T_wc);
  const cv::Vec3d C = translation_of(T_wc);
  for (const WalkingPerson& p : people_) {
    WalkingPersonTruth pt;
    pt.id = p.id;
    const cv::Vec2d xy = p.position_at(t);
    pt.position_world = {xy[0], xy[1], p.height_m * 0.5};
    pt.velocity_world = {p.velocity_xy[0], p.velocity_xy[1], 0};
    pt.position_camera = R.t() * (pt.position_world - C);
    pt.velocity_camera = R.t() * pt.velocity_world;
    if (!ids.empty()) pt.visible_px = cv::countNonZero(ids == p.id);
    out.push_back(pt);
  }
  return out;
}

void write_disparity_png(const fs::path& path, const cv::Mat& disparity_px) {
  cv::Mat out(disparity_px.size(), CV_16UC1);
  for (int v = 0; v < disparity_px.rows; ++v) {
    const float* d = disparity_px.ptr<float>(v);
    uint16_t* o = out.ptr<uint16_t>(v);
    for (int u = 0; u < disparity_px.cols; ++u)
      o[u] = d[u] > 0 ? static_cast<uint16_t>(std::min(65535.0, std::round(d[u] * 256.0))) : 0;
  }
  if (!cv::imwrite(path.string(), out)) throw InputError(path.string(), "cannot write");
}

void read_disparity_png(const fs::path& path, cv::Mat& disparity_px) {
  const cv::Mat in = cv::imread(path.string(), cv::IMREAD_UNCHANGED);
  if (in.empty() || in.type() != CV_16UC1)
    throw InputError(path.string(), "not a 16-bit disparity png");
  disparity_px.create(in.size(), CV_32F);
  for (int v = 0; v < in.rows; ++v) {
    const uint16_t* s = in.ptr<uint16_t>(v);
    float* d = disparity_px.ptr<float>(v);
    for (int u = 0; u < in.cols; ++u) d[u] = s[u] ? static_cast<float>(s[u]) / 256.f : 0.f;
  }
}

void write_flow_png(const fs::path& path, const cv::Mat& flow_px, const cv::Mat& valid) {
  cv::Mat out(flow_px.size(), CV_16UC3);
  for (int v = 0; v < flow_px.rows; ++v) {
    const cv::Vec2f* f = flow_px.ptr<cv::Vec2f>(v);
    const uint8_t* ok = valid.ptr<uint8_t>(v);
    cv::Vec3w* o = out.ptr<cv::Vec3w>(v);
    for (int u = 0; u < flow_px.cols; ++u) {
      auto enc = [](float x) {
        return static_cast<uint16_t>(std::clamp(std::round(x * 64.0 + 32768.0), 0.0, 65535.0));
      };
      // OpenCV writes channel 0 as blue: KITTI's (R, G, B) = (u, v, valid).
      o[u] = ok[u] ? cv::Vec3w(1, enc(f[u][1]), enc(f[u][0])) : cv::Vec3w(0, 0, 0);
    }
  }
  if (!cv::imwrite(path.string(), out)) throw InputError(path.string(), "cannot write");
}

void read_flow_png(const fs::path& path, cv::Mat& flow_px, cv::Mat& valid) {
  const cv::Mat in = cv::imread(path.string(), cv::IMREAD_UNCHANGED);
  if (in.empty() || in.type() != CV_16UC3) throw InputError(path.string(), "not a 16-bit flow png");
  flow_px.create(in.size(), CV_32FC2);
  valid.create(in.size(), CV_8UC1);
  for (int v = 0; v < in.rows; ++v) {
    const cv::Vec3w* s = in.ptr<cv::Vec3w>(v);
    cv::Vec2f* f = flow_px.ptr<cv::Vec2f>(v);
    uint8_t* ok = valid.ptr<uint8_t>(v);
    for (int u = 0; u < in.cols; ++u) {
      ok[u] = s[u][0] ? 255 : 0;
      f[u] = {(static_cast<float>(s[u][2]) - 32768.f) / 64.f,
              (static_cast<float>(s[u][1]) - 32768.f) / 64.f};
    }
  }
}

void write_walking_sequence(const WalkingScene& scene, const fs::path& dir) {
  SequenceWriter writer(dir, scene.calibration(), "png");
  for (const char* sub : {"truth_disp", "truth_disp_prev", "truth_flow", "truth_ids"})
    fs::create_directories(dir / sub);
  std::ofstream rig(dir / "truth_rig.csv"), odometry(dir / "odometry.csv"),
      objects(dir / "truth_objects.csv");
  if (!rig || !odometry || !objects) throw InputError(dir.string(), "cannot write truth files");
  rig << "index,t_ns,x,y,z,qw,qx,qy,qz\n";
  odometry << "index,t_ns,x,y,z,qw,qx,qy,qz\n";
  odometry.precision(9);
  objects << "index,t_ns,id,x,y,z,vx,vy,vz,cam_x,cam_y,cam_z,cam_vx,cam_vy,cam_vz,visible_px\n";
  rig.precision(9);
  objects.precision(9);
  cv::Mat left, right;
  WalkingTruth truth;
  for (int i = 0; i < scene.params().frames; ++i) {
    scene.render(i, left, right);
    scene.truth(i, truth);
    const int64_t t = scene.t_ns(i);
    const int64_t index = writer.add(left, right, t, t);
    char name[32];
    std::snprintf(name, sizeof(name), "%06lld.png", static_cast<long long>(index));
    write_disparity_png(dir / "truth_disp" / name, truth.disparity_px);
    write_disparity_png(dir / "truth_disp_prev" / name, truth.prev_disparity_px);
    write_flow_png(dir / "truth_flow" / name, truth.flow_px, truth.flow_valid);
    if (!cv::imwrite((dir / "truth_ids" / name).string(), truth.ids))
      throw InputError((dir / "truth_ids" / name).string(), "cannot write");
    auto pose_row = [&](std::ofstream& out, const cv::Matx44d& T) {
      Eigen::Matrix3d R;
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) R(r, c) = T(r, c);
      const Eigen::Quaterniond q(R);
      out << index << ',' << t << ',' << T(0, 3) << ',' << T(1, 3) << ',' << T(2, 3) << ',' << q.w()
          << ',' << q.x() << ',' << q.y() << ',' << q.z() << '\n';
    };
    pose_row(rig, scene.T_world_base(scene.time_s(i)));
    pose_row(odometry, scene.reported_odometry(i));
    for (const WalkingPersonTruth& p : scene.people_truth(i, truth.ids)) {
      objects << index << ',' << t << ',' << p.id;
      for (const cv::Vec3d* v :
           {&p.position_world, &p.velocity_world, &p.position_camera, &p.velocity_camera})
        objects << ',' << (*v)[0] << ',' << (*v)[1] << ',' << (*v)[2];
      objects << ',' << p.visible_px << '\n';
    }
  }
  std::ofstream scene_yaml(dir / "scene.yaml");
  const WalkingSceneParams& p = scene.params();
  scene_yaml << "kind: walking_people\nseed: " << p.seed << "\npeople: " << p.people
             << "\nfps: " << p.fps << "\nframes: " << p.frames
             << "\nrobot_speed_mps: " << p.robot_speed_mps
             << "\nrobot_yaw_rate_radps: " << p.robot_yaw_rate_radps
             << "\nrobot_accel_mps2: " << p.robot_accel_mps2
             << "\nrobot_max_speed_mps: " << p.robot_max_speed_mps
             << "\nvibration_px: " << p.vibration_px
             << "\nuntextured_poster: " << (p.untextured_poster ? "true" : "false")
             << "\nrepetitive_wall: " << (p.repetitive_wall ? "true" : "false")
             << "\nlighting_change: " << p.lighting_change
             << "\nodometry_noise_m: " << p.odometry_noise_m
             << "\nodometry_noise_deg: " << p.odometry_noise_deg
             << "\nodometry_latency_s: " << p.odometry_latency_s << "\n";
}

}  // namespace stereoflow
