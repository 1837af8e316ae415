// Test support for the opening fit: a small ray tracer of cups on a table seen by a stereo rig,
// rendered directly in rectified coordinates (no dependency on daemon/sim). A cup is a real
// rim: an outer wall, a flat rim top of the wall's thickness, an inner wall and a liquid
// surface (or the bottom) inside; Lambert shading under one light. Tables: a checker, a plain
// light one, a printed mat with stripes and a printed ring (a distractor circle) beside the cup.
// random_cup_scene(seed) draws the family the held-out evaluation uses.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <random>
#include <vector>

#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>

#include "daemon/core/rectification.hpp"

namespace stereoflow::testing {

struct Cup {
  cv::Vec3d base_m{0.01, -0.005, 0.0};  ///< centre of the cup's base
  double tilt_deg = 0;                  ///< tilt about world x (a cup on a wedge)
  double radius_m = 0.05;               ///< outer radius of the rim
  double wall_m = 0.002;                ///< wall thickness: inner radius = radius - wall
  double height_m = 0.09;
  double fill_m = 0.03;  ///< liquid (or bottom) surface height inside
  // Albedos in [0, 1].
  double outer_albedo = 0.75, rim_albedo = 0.8, inner_albedo = 0.45, liquid_albedo = 0.2;
  /// Printed outer wall: vertical colour blocks and a dark band just below the rim (a
  /// concentric circle at another height, like the liquid surface).
  bool printed = false;
  uint32_t print_seed = 1;

  cv::Matx33d rotation() const {
    cv::Matx33d R;
    cv::Rodrigues(cv::Vec3d(tilt_deg * CV_PI / 180.0, 0, 0), R);
    return R;
  }
  cv::Vec3d rim_centre() const { return base_m + rotation() * cv::Vec3d(0, 0, height_m); }
  cv::Vec3d axis() const { return rotation() * cv::Vec3d(0, 0, 1); }
  cv::Matx44d T_world_container() const {
    const cv::Matx33d R = rotation();
    const cv::Vec3d c = rim_centre();
    return {R(0, 0), R(0, 1), R(0, 2), c[0], R(1, 0), R(1, 1), R(1, 2), c[1],
            R(2, 0), R(2, 1), R(2, 2), c[2], 0,       0,       0,       1};
  }

  double print_albedo(double ang, double z) const {
    if (z > height_m - 0.016 && z < height_m - 0.009) return 0.12;  // the band below the rim
    const double a = ang + (print_seed % 7) * 0.37;
    const int block = static_cast<int>(std::floor((a + CV_PI) / (2 * CV_PI) * 9));
    const double k = std::sin(block * 2.3 + print_seed) * std::sin(z * 140.0 + block);
    return k > 0.2 ? 0.25 : (k < -0.4 ? 0.9 : outer_albedo);
  }

  /// Nearest hit of a world ray with this cup: distance t and the shade (0..255) there.
  bool hit(const cv::Vec3d& o_w, const cv::Vec3d& d_w, const cv::Vec3d& light, double& t_hit,
           double& shade) const {
    const cv::Matx33d R = rotation(), Rt = R.t();
    const cv::Vec3d o = Rt * (o_w - base_m), d = Rt * d_w, l = Rt * light;
    const double ri = radius_m - wall_m;
    double best = 1e30;
    int what = 0;  // 1 outer wall, 2 rim top, 3 inside (inner wall or liquid)
    const double a = d[0] * d[0] + d[1] * d[1];
    if (a > 1e-14) {
      const double b = 2 * (o[0] * d[0] + o[1] * d[1]);
      const double c = o[0] * o[0] + o[1] * o[1] - radius_m * radius_m;
      const double disc = b * b - 4 * a * c;
      if (disc > 0) {
        const double t1 = (-b - std::sqrt(disc)) / (2 * a);
        const double z1 = o[2] + t1 * d[2];
        if (t1 > 0 && z1 >= 0 && z1 <= height_m) best = t1, what = 1;
      }
    }
    double t_open = -1;
    if (std::abs(d[2]) > 1e-14) {
      const double tt = (height_m - o[2]) / d[2];
      if (tt > 0 && tt < best) {
        const double rho = std::hypot(o[0] + tt * d[0], o[1] + tt * d[1]);
        if (rho <= radius_m && rho >= ri)
          best = tt, what = 2;
        else if (rho < ri && d[2] < 0)
          t_open = tt;
      }
    }
    if (t_open > 0 && t_open < best) {
      // Inside the opening going down: the inner wall (exit of the inner cylinder) or the fill.
      what = 3;
      const double b = 2 * (o[0] * d[0] + o[1] * d[1]);
      const double c = o[0] * o[0] + o[1] * o[1] - ri * ri;
      const double disc = b * b - 4 * a * c;
      double t2 = 1e30;
      if (a > 1e-14 && disc > 0) t2 = (-b + std::sqrt(disc)) / (2 * a);
      const double tf = (fill_m - o[2]) / d[2];
      if (t2 < tf) {
        best = t2;
        const cv::Vec3d p = o + t2 * d;
        const cv::Vec3d n(-p[0] / ri, -p[1] / ri, 0);
        shade = 255 * inner_albedo * (0.25 + 0.55 * std::max(0.0, n.dot(l)));
      } else {
        best = tf;
        const cv::Vec3d p = o + tf * d;
        shade =
            255 * liquid_albedo * (0.35 + 0.65 * std::max(0.0, l[2])) + 6 * std::sin(200 * p[0]);
      }
    }
    if (what == 0) return false;
    t_hit = best;
    if (what == 1) {
      const cv::Vec3d p = o + best * d;
      const cv::Vec3d n(p[0] / radius_m, p[1] / radius_m, 0);
      const double alb = printed ? print_albedo(std::atan2(p[1], p[0]), p[2]) : outer_albedo;
      shade = 255 * alb * (0.3 + 0.7 * std::max(0.0, n.dot(l)));
    } else if (what == 2) {
      shade = 255 * rim_albedo * (0.3 + 0.7 * std::max(0.0, l[2]));
    }
    return true;
  }
};

/// Table looks.
enum class Table { kChecker, kLight, kDark };

struct CupScene {
  std::vector<Cup> cups{Cup{}};
  Table table = Table::kChecker;
  /// A printed mat on the table beside the cup: high-contrast stripes and a ring of the cup's
  /// size (a distractor circle). Centre and half-size in metres (world x, y).
  bool mat = false;
  cv::Vec2d mat_centre_m{0.11, 0.02};
  double mat_half_m = 0.06;
  double ring_radius_m = 0.05;  ///< the printed ring's radius (0: none)
  cv::Vec3d light = cv::normalize(cv::Vec3d(0.3, -0.4, 1.0));
  double noise_sigma = 1.5;  ///< sensor noise (8-bit units), seeded by render()'s seed

  StereoCalibration calib;
  cv::Matx44d T_world_camera;

  CupScene() { set_camera(cv::Vec3d(0.02, -0.33, 0.42), cv::Vec3d(0.0, 0.0, 0.06), 420, 0.096); }

  void set_camera(const cv::Vec3d& pos, const cv::Vec3d& target, double focal_px,
                  double baseline_m) {
    calib.image_size = {640, 480};
    calib.K1 = calib.K2 = cv::Matx33d(focal_px, 0, 320, 0, focal_px, 240, 0, 0, 1);
    // A slightly non-parallel rig so that R1 is not the identity.
    cv::Matx33d R;
    cv::Rodrigues(cv::Vec3d(0.004, -0.012, 0.003), R);
    calib.R = R;
    calib.T = {-baseline_m, 0.001, 0.0005};
    const cv::Vec3d up(0, 0, 1);
    const cv::Vec3d z = cv::normalize(target - pos);
    const cv::Vec3d x = cv::normalize(z.cross(up));
    const cv::Vec3d y = z.cross(x);
    T_world_camera = cv::Matx44d(x[0], y[0], z[0], pos[0], x[1], y[1], z[1], pos[1], x[2], y[2],
                                 z[2], pos[2], 0, 0, 0, 1);
    calib.T_world_camera = T_world_camera;
  }

  double table_albedo(double x, double y) const {
    if (mat && std::abs(x - mat_centre_m[0]) < mat_half_m &&
        std::abs(y - mat_centre_m[1]) < mat_half_m) {
      const double dx = x - mat_centre_m[0], dy = y - mat_centre_m[1];
      if (ring_radius_m > 0 && std::abs(std::hypot(dx, dy) - ring_radius_m) < 0.003) return 0.08;
      return std::sin(2 * CV_PI * (dx + 0.4 * dy) / 0.012) > 0 ? 0.85 : 0.15;  // stripes
    }
    switch (table) {
      case Table::kLight:
        return 0.82 + 0.02 * std::sin(41 * x + 3 * std::sin(23 * y));
      case Table::kDark:
        return 0.22 + 0.06 * std::sin(60 * x + 5 * std::sin(31 * y)) * std::cos(17 * y);
      case Table::kChecker:
      default: {
        const double checker =
            std::sin(2 * CV_PI * x / 0.03) * std::sin(2 * CV_PI * y / 0.03) > 0 ? 0.1 : -0.1;
        return 0.47 + checker + 0.1 * std::sin(41 * x + 3 * std::sin(23 * y)) * std::cos(37 * y) +
               0.06 * std::sin(97 * x * y + 13 * x);
      }
    }
  }

  double shade(const cv::Vec3d& o, const cv::Vec3d& d) const {
    double best = 1e30, value = 0, t, s;
    for (const Cup& c : cups)
      if (c.hit(o, d, light, t, s) && t < best) best = t, value = s;
    if (std::abs(d[2]) > 1e-12) {
      const double tt = -o[2] / d[2];
      if (tt > 0 && tt < best) {
        const cv::Vec3d p = o + tt * d;
        value = 255 * table_albedo(p[0], p[1]) * (0.3 + 0.7 * light[2]);
      }
    }
    return value;
  }

  /// Renders the rectified image of `side` (what the Rectifier would output); 2x2 supersampled.
  cv::Mat render(const Rectifier& rect, Side side, uint32_t noise_seed = 1) const {
    const cv::Matx34d P = side == Side::kLeft ? rect.P1() : rect.P2();
    const double f = P(0, 0), cx = P(0, 2), cy = P(1, 2);
    const double bx = side == Side::kLeft ? 0.0 : -P(0, 3) / f;  // camera centre, rectified frame
    const cv::Matx33d R1t = rect.R1().t();
    const cv::Matx33d Rwc(T_world_camera(0, 0), T_world_camera(0, 1), T_world_camera(0, 2),
                          T_world_camera(1, 0), T_world_camera(1, 1), T_world_camera(1, 2),
                          T_world_camera(2, 0), T_world_camera(2, 1), T_world_camera(2, 2));
    const cv::Vec3d twc(T_world_camera(0, 3), T_world_camera(1, 3), T_world_camera(2, 3));
    const cv::Matx33d R_world_rect = Rwc * R1t;
    const cv::Vec3d origin = R_world_rect * cv::Vec3d(bx, 0, 0) + twc;
    std::mt19937 rng(noise_seed * 2 + (side == Side::kLeft ? 0 : 1));
    std::normal_distribution<double> noise(0.0, noise_sigma);
    cv::Mat img(rect.size(), CV_8UC1);
    for (int v = 0; v < img.rows; ++v)
      for (int u = 0; u < img.cols; ++u) {
        double sum = 0;
        for (int sy = 0; sy < 2; ++sy)
          for (int sx = 0; sx < 2; ++sx) {
            const cv::Vec3d dr((u - 0.25 + 0.5 * sx - cx) / f, (v - 0.25 + 0.5 * sy - cy) / f, 1.0);
            sum += shade(origin, R_world_rect * dr);
          }
        img.at<uchar>(v, u) =
            cv::saturate_cast<uchar>(sum / 4 + (noise_sigma > 0 ? noise(rng) : 0.0));
      }
    return img;
  }
};

/// A cup scene drawn from the family of `seed`: radius 3.5–6.5 cm, wall 2–6 mm, height 7–12 cm,
/// empty or filled to 30–85 %, white / grey / dark / printed, on a checker, light or dark
/// table, half of them with a printed mat (stripes and a ring of the cup's size) beside the cup,
/// a tilt up to 8° for a quarter; camera 0.35–0.6 m away, 35–70° above the table, ±40° in
/// azimuth, focal 300–520 px, baseline 6–12 cm. Cup 0 is the one to fit.
inline CupScene random_cup_scene(uint32_t seed) {
  std::mt19937 rng(seed * 7919u + 17u);
  auto U = [&](double lo, double hi) {
    return std::uniform_real_distribution<double>(lo, hi)(rng);
  };
  CupScene s;
  Cup& c = s.cups[0];
  c.radius_m = U(0.035, 0.065);
  c.wall_m = U(0.002, 0.006);
  c.height_m = U(0.07, 0.12);
  c.fill_m = U(0.0, 1.0) < 0.5 ? 0.005 : U(0.3, 0.85) * c.height_m;
  c.base_m = {U(-0.02, 0.02), U(-0.02, 0.02), 0.0};
  c.tilt_deg = U(0.0, 1.0) < 0.25 ? U(-8.0, 8.0) : 0.0;
  const int look = static_cast<int>(U(0.0, 4.0));
  if (look == 0) {  // white
    c.outer_albedo = c.rim_albedo = 0.9;
    c.inner_albedo = 0.85;
  } else if (look == 1) {  // grey
    c.outer_albedo = 0.6, c.rim_albedo = 0.65, c.inner_albedo = 0.5;
  } else if (look == 2) {  // dark
    c.outer_albedo = 0.18, c.rim_albedo = 0.22, c.inner_albedo = 0.15;
  } else {  // printed white cup
    c.outer_albedo = c.rim_albedo = 0.9;
    c.inner_albedo = 0.85;
    c.printed = true;
    c.print_seed = seed;
  }
  c.liquid_albedo = U(0.1, 0.6);
  const int table = static_cast<int>(U(0.0, 3.0));
  s.table = table == 0 ? Table::kChecker : (table == 1 ? Table::kLight : Table::kDark);
  s.mat = U(0.0, 1.0) < 0.5;
  const double mat_dir = U(0.0, 2 * CV_PI);
  s.mat_half_m = U(0.04, 0.07);
  const double mat_dist = c.radius_m + s.mat_half_m + U(0.005, 0.03);
  s.mat_centre_m = {c.base_m[0] + mat_dist * std::cos(mat_dir),
                    c.base_m[1] + mat_dist * std::sin(mat_dir)};
  s.ring_radius_m = U(0.0, 1.0) < 0.6 ? c.radius_m * U(0.9, 1.1) : 0.0;
  s.ring_radius_m = std::min(s.ring_radius_m, s.mat_half_m - 0.004);
  s.light = cv::normalize(cv::Vec3d(U(-0.5, 0.5), U(-0.5, 0.5), 1.0));
  const double dist = U(0.35, 0.6), elev = U(35.0, 70.0) * CV_PI / 180,
               az = U(-40.0, 40.0) * CV_PI / 180;
  const cv::Vec3d target =
      c.rim_centre() + cv::Vec3d(U(-0.02, 0.02), U(-0.02, 0.02), U(-0.03, 0.0));
  const cv::Vec3d pos = target + dist * cv::Vec3d(std::sin(az) * std::cos(elev),
                                                  -std::cos(az) * std::cos(elev), std::sin(elev));
  s.set_camera(pos, target, U(300.0, 520.0), U(0.06, 0.12));
  return s;
}

/// Start `k` of a 2 cm / 5° perturbation of `T`: shift direction and tilt axis drawn from `k`.
inline cv::Matx44d perturbed_start(const cv::Matx44d& T, uint32_t k, double shift_m = 0.02,
                                   double tilt_deg = 5.0) {
  std::mt19937 rng(k * 104729u + 3u);
  std::normal_distribution<double> n(0.0, 1.0);
  const cv::Vec3d dir = cv::normalize(cv::Vec3d(n(rng), n(rng), n(rng)));
  const cv::Vec3d ax = cv::normalize(cv::Vec3d(n(rng), n(rng), 0.0));
  cv::Matx33d dR;
  cv::Rodrigues(ax * (tilt_deg * CV_PI / 180.0), dR);
  const cv::Matx33d R(T(0, 0), T(0, 1), T(0, 2), T(1, 0), T(1, 1), T(1, 2), T(2, 0), T(2, 1),
                      T(2, 2));
  const cv::Matx33d Rn = dR * R;
  const cv::Vec3d t = cv::Vec3d(T(0, 3), T(1, 3), T(2, 3)) + dir * shift_m;
  return {Rn(0, 0), Rn(0, 1), Rn(0, 2), t[0], Rn(1, 0), Rn(1, 1), Rn(1, 2), t[1],
          Rn(2, 0), Rn(2, 1), Rn(2, 2), t[2], 0,        0,        0,        1};
}

inline double angle_deg(const cv::Vec3d& a, const cv::Vec3d& b) {
  return std::acos(std::clamp(a.dot(b) / (cv::norm(a) * cv::norm(b)), -1.0, 1.0)) * 180.0 / CV_PI;
}

}  // namespace stereoflow::testing
