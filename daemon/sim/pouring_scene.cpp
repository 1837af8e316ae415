// Pouring scene: rig, static scene, source container, ballistic stream, rendering and truth.
// Rendering is split so that one camera frame costs ~1–2 ms: the static scene (table, tray,
// cup, wall) is ray cast once per camera at construction into an image and a depth map;
// each frame copies it, ray casts the container inside its bounding box using precomputed
// per-pixel rays, rasterizes the stream as capsules between projected parcels (projection
// with the exact distortion model of calib.yaml), then applies the rig vibration (sub-pixel
// shift), exposure flicker and sensor noise from a precomputed table.
#include "daemon/sim/pouring_scene.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "daemon/core/input_error.hpp"
#include "daemon/core/rigid_transform.hpp"

namespace stereoflow {

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kG = 9.81;
constexpr int64_t kT0Ns = 1'000'000'000;  // first left frame: 1 s on the sequence clock
constexpr double kEmitDt = 0.001;         // parcel emission step (s)
constexpr double kMaxFlight = 0.4;        // parcels older than this have landed (s)
constexpr float kInf = std::numeric_limits<float>::infinity();
constexpr int kW = 640, kH = 480;
constexpr double kWallX = 0.55;  // background wall plane x (m)
constexpr double kTrayFloor = 0.004;

// splitmix64: per-item randomness with random access (per frame, per parcel), derived from the
// scene seed, so any frame can be rendered on its own and repeats exactly.
uint64_t mix(uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}
uint64_t hash3(uint64_t a, uint64_t b, uint64_t c) { return mix(a ^ mix(b ^ mix(c))); }
double unit(uint64_t h) { return static_cast<double>(h >> 11) * (1.0 / 9007199254740992.0); }
double gauss(uint64_t h) {
  const double u1 = std::max(unit(h), 1e-12), u2 = unit(mix(h));
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(2 * kPi * u2);
}

// Value noise on an integer lattice, smooth interpolation, in [0, 1).
float lattice(int32_t x, int32_t y, uint32_t salt) {
  uint32_t h = static_cast<uint32_t>(x) * 0x8da6b343u ^ static_cast<uint32_t>(y) * 0xd8163841u ^
               salt * 0xcb1ab31fu;
  h ^= h >> 13;
  h *= 0x5bd1e995u;
  h ^= h >> 15;
  return static_cast<float>(h & 0xffffff) * (1.0f / 16777216.0f);
}
float smooth(float t) { return t * t * (3 - 2 * t); }
float noise2(double x, double y, uint32_t salt) {
  const double fx = std::floor(x), fy = std::floor(y);
  const int32_t ix = static_cast<int32_t>(fx), iy = static_cast<int32_t>(fy);
  const float tx = smooth(static_cast<float>(x - fx)), ty = smooth(static_cast<float>(y - fy));
  const float a = lattice(ix, iy, salt), b = lattice(ix + 1, iy, salt);
  const float c = lattice(ix, iy + 1, salt), d = lattice(ix + 1, iy + 1, salt);
  return (a + (b - a) * tx) + ((c + (d - c) * tx) - (a + (b - a) * tx)) * ty;
}
float fbm2(double x, double y, uint32_t salt, int octaves) {
  float sum = 0, amp = 0.5f, norm = 0;
  for (int i = 0; i < octaves; ++i) {
    sum += amp * noise2(x, y, salt + static_cast<uint32_t>(i) * 7919u);
    norm += amp;
    x *= 2.03;
    y *= 2.03;
    amp *= 0.5f;
  }
  return sum / norm;
}
float noise1(double x, uint32_t salt) { return noise2(x, 0.5, salt); }
// fbm2 with octaves finer than the pixel footprint (`fpu`, in lattice units) replaced by their
// mean: texture-space anti-aliasing, so that distant textures do not alias into moire.
float fbm2aa(double x, double y, uint32_t salt, int octaves, double fpu) {
  float sum = 0, amp = 0.5f, norm = 0;
  for (int i = 0; i < octaves; ++i) {
    const float fade = std::clamp(static_cast<float>(2.0 - 4.0 * fpu), 0.0f, 1.0f);
    const float n = fade > 0 ? noise2(x, y, salt + static_cast<uint32_t>(i) * 7919u) : 0.5f;
    sum += amp * (fade * n + (1 - fade) * 0.5f);
    norm += amp;
    x *= 2.03;
    y *= 2.03;
    fpu *= 2.03;
    amp *= 0.5f;
  }
  return sum / norm;
}

float smoothstep(float a, float b, float x) {
  const float t = std::clamp((x - a) / (b - a), 0.0f, 1.0f);
  return t * t * (3 - 2 * t);
}

// One camera: OpenCV's pinhole + (k1, k2, p1, p2, k3) model, world pose.
struct Camera {
  double fx, fy, cx, cy, k1, k2, p1, p2, k3;
  cv::Matx33d R_cw;  // world -> camera
  cv::Vec3d C_w;     // centre in world

  void distort(double x, double y, double& xd, double& yd) const {
    const double r2 = x * x + y * y;
    const double rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3));
    xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x);
    yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y;
  }
  // Pixel of a world point; false when behind the camera.
  bool project(const cv::Vec3d& Pw, double& u, double& v, double& dist) const {
    const cv::Vec3d X = R_cw * (Pw - C_w);
    if (X[2] < 0.02) return false;
    double xd, yd;
    distort(X[0] / X[2], X[1] / X[2], xd, yd);
    u = fx * xd + cx;
    v = fy * yd + cy;
    dist = cv::norm(X);
    return true;
  }
  // Normalized undistorted coordinates of a pixel (Newton on the forward model from the
  // initial guess in x, y; the lens is monotonic over the image, so this converges).
  void undistort(double u, double v, double& x, double& y) const {
    const double xd = (u - cx) / fx, yd = (v - cy) / fy;
    if (!std::isfinite(x) || !std::isfinite(y)) {
      x = xd;
      y = yd;
    }
    for (int it = 0; it < 30; ++it) {
      double fxv, fyv;
      distort(x, y, fxv, fyv);
      const double ex = fxv - xd, ey = fyv - yd;
      if (ex * ex + ey * ey < 1e-22) break;
      const double h = 1e-7;
      double ax, ay, bx, by;
      distort(x + h, y, ax, ay);
      distort(x, y + h, bx, by);
      const double j11 = (ax - fxv) / h, j21 = (ay - fyv) / h, j12 = (bx - fxv) / h,
                   j22 = (by - fyv) / h;
      const double det = j11 * j22 - j12 * j21;
      if (std::abs(det) < 1e-12) break;
      x -= (j22 * ex - j12 * ey) / det;
      y -= (-j21 * ex + j11 * ey) / det;
    }
  }
};

struct Hit {
  double t = std::numeric_limits<double>::infinity();
  int id = 0;
  cv::Vec3d n{0, 0, 1};
};

enum ObjId { kSky = 0, kTable, kWall, kTray, kCupOuter, kCupRim, kCupInner, kCupLiquid, kProp };

void hit_box(const cv::Vec3d& o, const cv::Vec3d& d, const cv::Vec3d& lo, const cv::Vec3d& hi,
             int id, Hit& best) {
  double t0 = 0, t1 = best.t;
  int axis = -1;
  double sign = 1;
  for (int a = 0; a < 3; ++a) {
    if (std::abs(d[a]) < 1e-12) {
      if (o[a] < lo[a] || o[a] > hi[a]) return;
      continue;
    }
    double ta = (lo[a] - o[a]) / d[a], tb = (hi[a] - o[a]) / d[a];
    double s = -1;
    if (ta > tb) {
      std::swap(ta, tb);
      s = 1;
    }
    if (ta > t0) {
      t0 = ta;
      axis = a;
      sign = s;
    }
    t1 = std::min(t1, tb);
    if (t0 > t1) return;
  }
  if (axis < 0 || t0 >= best.t) return;
  best.t = t0;
  best.id = id;
  best.n = cv::Vec3d(0, 0, 0);
  best.n[axis] = sign;
}

// Roots of |(o + t d)_xy - c|^2 = r^2 in increasing order; false when none.
bool cyl_roots(const cv::Vec3d& o, const cv::Vec3d& d, double cx, double cy, double r, double& t1,
               double& t2) {
  const double ox = o[0] - cx, oy = o[1] - cy;
  const double a = d[0] * d[0] + d[1] * d[1];
  if (a < 1e-14) return false;
  const double b = 2 * (ox * d[0] + oy * d[1]), c = ox * ox + oy * oy - r * r;
  const double disc = b * b - 4 * a * c;
  if (disc < 0) return false;
  const double s = std::sqrt(disc);
  t1 = (-b - s) / (2 * a);
  t2 = (-b + s) / (2 * a);
  return true;
}

// Container in its local frame: z along the opening normal, z = 0 at the opening, body
// z in [-h, 0], radius a. Returns the hit distance (inf if none) and what was hit.
struct ContainerHit {
  double t = std::numeric_limits<double>::infinity();
  int part = 0;  // 1 outer wall, 2 base, 3 inside through the opening
  cv::Vec3d p_local, n_local;
};
void hit_container(const cv::Vec3d& o, const cv::Vec3d& d, double a, double h, ContainerHit& out) {
  double t1, t2;
  out.t = std::numeric_limits<double>::infinity();
  if (cyl_roots(o, d, 0, 0, a, t1, t2)) {
    if (t1 > 0) {
      const double z = o[2] + t1 * d[2];
      if (z >= -h && z <= 0) {
        out.t = t1;
        out.part = 1;
      }
    }
    if (out.part != 1 && t2 > 0) {
      const double z = o[2] + t2 * d[2];
      // Entering through the opening (the ray is above z = 0 at t1).
      if (z >= -h && z <= 0 && o[2] + t1 * d[2] > 0) {
        out.t = t2;
        out.part = 3;
      }
    }
  }
  if (std::abs(d[2]) > 1e-12) {
    const double tb = (-h - o[2]) / d[2];
    if (tb > 0 && tb < out.t) {
      const cv::Vec3d p = o + tb * d;
      if (p[0] * p[0] + p[1] * p[1] <= a * a) {
        out.t = tb;
        out.part = 2;
      }
    }
  }
  if (std::isfinite(out.t)) {
    out.p_local = o + out.t * d;
    if (out.part == 2)
      out.n_local = {0, 0, -1};
    else if (out.part == 1)
      out.n_local = {out.p_local[0] / a, out.p_local[1] / a, 0};
    else
      out.n_local = {-out.p_local[0] / a, -out.p_local[1] / a, 0};
  }
}

// The box and the bottle (the cylinder is hit_container): same frame and parts; a bottle's
// shoulder is part 4 (shaded like its body, untextured).
void hit_box_container(const cv::Vec3d& o, const cv::Vec3d& d, double a, double h,
                       ContainerHit& out) {
  out.t = std::numeric_limits<double>::infinity();
  const cv::Vec3d lo(-a, -a, -h), hi(a, a, 0);
  double t_in = -1e300, t_out = 1e300;
  int ax_in = -1, ax_out = -1;
  for (int k = 0; k < 3; ++k) {
    if (std::abs(d[k]) < 1e-12) {
      if (o[k] < lo[k] || o[k] > hi[k]) return;
      continue;
    }
    double ta = (lo[k] - o[k]) / d[k], tb = (hi[k] - o[k]) / d[k];
    if (ta > tb) std::swap(ta, tb);
    if (ta > t_in) {
      t_in = ta;
      ax_in = k;
    }
    if (tb < t_out) {
      t_out = tb;
      ax_out = k;
    }
  }
  if (ax_in < 0 || t_in > t_out || t_in <= 0) return;
  cv::Vec3d n(0, 0, 0);
  if (ax_in == 2 && d[2] < 0) {
    // In through the open top: the inside of the far wall or the inside of the bottom.
    out.t = t_out;
    out.part = 3;
    n[ax_out] = d[ax_out] > 0 ? -1 : 1;
  } else {
    out.t = t_in;
    out.part = ax_in == 2 ? 2 : 1;
    n[ax_in] = d[ax_in] > 0 ? -1 : 1;
  }
  out.p_local = o + out.t * d;
  out.n_local = n;
}

void hit_bottle(const cv::Vec3d& o, const cv::Vec3d& d, double a, double h, double rn, double nh,
                ContainerHit& out) {
  out.t = std::numeric_limits<double>::infinity();
  auto take = [&](double t, int part, const cv::Vec3d& n) {
    if (t > 0 && t < out.t) {
      out.t = t;
      out.part = part;
      out.n_local = n;
    }
  };
  double t1, t2;
  if (cyl_roots(o, d, 0, 0, a, t1, t2)) {
    const cv::Vec3d p = o + t1 * d;
    if (p[2] >= -h && p[2] <= -nh) take(t1, 1, {p[0] / a, p[1] / a, 0});
  }
  if (cyl_roots(o, d, 0, 0, rn, t1, t2)) {
    const cv::Vec3d p = o + t1 * d;
    if (p[2] >= -nh && p[2] <= 0) take(t1, 1, {p[0] / rn, p[1] / rn, 0});
  }
  if (std::abs(d[2]) > 1e-12) {
    for (const double z : {-nh, -h, 0.0}) {
      const double t = (z - o[2]) / d[2];
      const cv::Vec3d p = o + t * d;
      const double r2 = p[0] * p[0] + p[1] * p[1];
      if (z == -nh && d[2] < 0 && r2 >= rn * rn && r2 <= a * a) take(t, 4, {0, 0, 1});
      if (z == -h && d[2] > 0 && r2 <= a * a) take(t, 2, {0, 0, -1});
      if (z == 0.0 && d[2] < 0 && r2 < rn * rn) take(t, 3, {0, 0, 1});
    }
  }
  if (std::isfinite(out.t)) out.p_local = o + out.t * d;
}

void hit_source(const SourceContainer& c, const cv::Vec3d& o, const cv::Vec3d& d,
                ContainerHit& out) {
  switch (c.shape) {
    case SourceContainer::Shape::kCylinder:
      hit_container(o, d, c.radius_m, c.height_m, out);
      return;
    case SourceContainer::Shape::kBox:
      hit_box_container(o, d, c.radius_m, c.height_m, out);
      return;
    case SourceContainer::Shape::kBottle:
      hit_bottle(o, d, c.radius_m, c.height_m, c.neck_radius_m, c.neck_height_m, out);
      return;
  }
}

double smooth01(double x) {
  x = std::clamp(x, 0.0, 1.0);
  return x * x * (3 - 2 * x);
}

}  // namespace

std::vector<cv::Point3d> PouringLayout::rim_polyline(int n) const {
  std::vector<cv::Point3d> out;
  for (int i = 0; i < n; ++i) {
    const double a = 2 * kPi * i / n;
    out.emplace_back(receiver_centre_m[0] + receiver_radius_m * std::cos(a),
                     receiver_centre_m[1] + receiver_radius_m * std::sin(a),
                     receiver_centre_m[2] + rim_height_m);
  }
  return out;
}

// ---------------------------------------------------------------------------------------------

struct PouringScene::Impl {
  // One point of the stream's centreline at a given time.
  struct StreamPoint {
    cv::Vec3d p;
    double s = 0;    // emission time: the texture coordinate carried by the parcel
    double r_m = 0;  // radius
    bool run_start = false;
  };
  struct Particle {
    cv::Vec3d p, v;
    float bright = 1;
  };
  struct StreamState {
    std::vector<StreamPoint> pts;
    std::vector<Particle> particles;
  };
  struct Emission {
    bool on = false;
    double r_m = 0;
    cv::Vec3d S, v0;
  };
  struct ProjPt {
    float u = 0, v = 0, dist = 0, r = 0, s = 0;
    bool ok = false;
  };
  struct StreamPix {
    float e = kInf, w = 0, s = 0, dist = 0, r = 0, nx = 0, ny = 0;
  };
  struct SideData {
    Camera cam;
    cv::Mat bg;                   // CV_8UC1 static scene
    cv::Mat depth;                // CV_32F distance along the pixel ray to the static scene
    std::vector<cv::Vec3f> rays;  // world unit ray per pixel
    std::vector<int8_t> noise;    // sensor noise table
    double flicker_phase = 0;
    // per-frame workspace
    cv::Mat composed, cont_depth;
    std::vector<int> col0, col1;      // shifted column indices
    std::vector<int> row_off, row_w;  // per column: vertical offset and its 1/256 weight
    cv::Rect cont_rect;
    std::vector<StreamPix> spix;
    std::vector<int> touched;
    std::vector<float> newval;
    std::vector<ProjPt> proj;
    StreamState stream;
  };

  const PouringScene& scene;
  SideData side[2];
  cv::Vec3d light;
  double vib_f[3], vib_phase[6];
  float container_albedo = 0.6f;

  explicit Impl(const PouringScene& s) : scene(s) {}

  const PouringScenario& sc() const { return scene.scenario_; }
  const PouringLayout& lay() const { return scene.layout_; }

  // --- scenario kinematics ---------------------------------------------------------------
  cv::Vec2d target(double t) const {
    const auto& path = sc().path;
    if (path.empty()) return {0, 0};
    auto eval = [&](const PathSegment& g, double tt) -> cv::Vec2d {
      const double len = std::max(g.t1_s - g.t0_s, 1e-9);
      const double a = std::clamp((tt - g.t0_s) / len, 0.0, 1.0);
      if (g.kind == PathSegment::Kind::kMove) {
        const double e = a * a * (3 - 2 * a);
        return g.from_m + e * (g.to_m - g.from_m);
      }
      const double ang = g.phase0_rad + 2 * kPi * g.turns * a;
      return g.centre_m + g.radius_m * cv::Vec2d(std::cos(ang), std::sin(ang));
    };
    if (t <= path.front().t0_s) return eval(path.front(), path.front().t0_s);
    for (const auto& g : path)
      if (t < g.t1_s) return eval(g, t);
    return eval(path.back(), path.back().t1_s);
  }
  double pourness(double t) const {
    // 1 while pouring, ramping over 0.15 s before and after: the container tips in and out.
    double best = 0;
    for (const auto& iv : sc().pour_intervals_s) {
      double v;
      if (t < iv[0])
        v = 1 - (iv[0] - t) / 0.15;
      else if (t > iv[1])
        v = 1 - (t - iv[1]) / 0.15;
      else
        v = 1;
      best = std::max(best, std::clamp(v, 0.0, 1.0));
    }
    return smoothstep(0, 1, static_cast<float>(best));
  }
  bool pouring(double t) const {
    if (sc().material == PourMaterial::kNone) return false;
    for (const auto& iv : sc().pour_intervals_s)
      if (t >= iv[0] && t < iv[1]) return true;
    return false;
  }
  cv::Vec3d pour_dir() const {
    const double a = sc().pour_azimuth_deg * kPi / 180;
    return {std::cos(a), std::sin(a), 0};
  }
  // Material leaves along the pouring direction, a little downward (the lip bends it).
  cv::Vec3d exit_velocity() const {
    return sc().exit_speed_mps * pour_dir() + cv::Vec3d(0, 0, -0.05);
  }
  double drift_m() const {
    // Horizontal travel of a steady stream from the spout down to the rim plane.
    return sc().exit_speed_mps * std::sqrt(2 * (lay().spout_height_m - lay().rim_height_m) / kG);
  }
  cv::Vec3d spout(double t) const {
    const cv::Vec2d tg = target(t);
    const cv::Vec3d p = pour_dir();
    cv::Vec3d s(lay().receiver_centre_m[0] + tg[0], lay().receiver_centre_m[1] + tg[1],
                lay().receiver_centre_m[2] + lay().spout_height_m);
    s -= drift_m() * p;
    if (sc().shake_amplitude_m > 0)
      s += sc().shake_amplitude_m * std::sin(2 * kPi * sc().shake_hz * t) * p;
    if (sc().approach_m > 0 || sc().retreat_m > 0) {
      // Away = back against the pouring direction and up, at 45°.
      const cv::Vec3d away = (cv::Vec3d(0, 0, 1) - p) * (1.0 / std::sqrt(2.0));
      const double T = std::max(sc().approach_s, 1e-3);
      s += sc().approach_m * (1 - smooth01(t / T)) * away;
      s += sc().retreat_m * smooth01((t - (sc().duration_s - T)) / T) * away;
    }
    return s;
  }
  double tilt_rad(double t) const {
    double deg = sc().tilt_deg;
    if (sc().material != PourMaterial::kNone) deg -= 25.0 * (1.0 - pourness(t));
    if (sc().wobble_deg > 0) deg += sc().wobble_deg * std::sin(2 * kPi * sc().wobble_hz * t);
    return deg * kPi / 180;
  }
  cv::Vec3d normal(double t) const {
    const double th = tilt_rad(t);
    return std::sin(th) * pour_dir() + std::cos(th) * cv::Vec3d(0, 0, 1);
  }
  const SourceContainer& cont() const { return sc().container; }
  cv::Vec3d opening_centre(double t) const {
    const double th = tilt_rad(t);
    const cv::Vec3d n = normal(t);
    const cv::Vec3d lip = (cv::Vec3d(0, 0, -1) + std::cos(th) * n) * (1.0 / std::sin(th));
    return spout(t) - cont().opening_radius_m() * lip;
  }
  // local -> world rotation of the container
  cv::Matx33d container_R(double t) const {
    const cv::Vec3d n = normal(t);
    const cv::Vec3d q = cv::Vec3d(0, 0, 1).cross(pour_dir());
    const cv::Vec3d y = n.cross(q);
    return cv::Matx33d(q[0], y[0], n[0], q[1], y[1], n[1], q[2], y[2], n[2]);
  }

  Emission emission(double te) const {
    Emission e;
    if (!pouring(te)) return e;
    const auto m = sc().material;
    const uint64_t seed = scene.seed_;
    double r = 0.5 * sc().stream_diameter_m;
    // Flow rate fluctuates slowly (the operator's hand) and the surface carries ripples.
    r *= 1.0 + 0.08 * (noise1(te * 3.0, static_cast<uint32_t>(seed) + 11) - 0.5) * 2;
    // Varicose (Plateau–Rayleigh) waves: thickness ripples carried by the fluid. The fastest
    // growing wavelength of a jet is ≈ 9 r (2.2 cm for a 5 mm stream), i.e. ~50 Hz of emission
    // time at the 1–1.5 m/s of the falling stream; viscous dish liquid stays smooth.
    const double varicose = m == PourMaterial::kDish    ? 0.04
                            : m == PourMaterial::kJelly ? 0.0
                                                        : 0.15;
    r *= 1.0 + varicose * (noise1(te * 50.0, static_cast<uint32_t>(seed) + 13) - 0.5) * 2;
    if (m == PourMaterial::kJelly) {
      const double slot = sc().jelly_slot_s;
      const double k = std::floor(te / slot);
      const uint64_t h = hash3(seed, 0x6a, static_cast<uint64_t>(static_cast<int64_t>(k)));
      const double frac = sc().jelly_on_min + 0.35 * unit(h);
      const double phi = (te - k * slot) / (slot * frac);
      if (phi >= 1) return e;
      r *= std::max(0.35, std::sqrt(std::sin(kPi * phi))) * (0.8 + 0.4 * unit(mix(h)));
    } else if (m == PourMaterial::kPowder && sc().shake_hz > 0) {
      // Powder comes out in pulses with the shaking.
      r *= 0.6 + 0.4 * std::abs(std::sin(kPi * sc().shake_hz * te));
    }
    e.on = true;
    e.r_m = r;
    e.S = spout(te);
    const double h = 1e-3;
    const cv::Vec3d vs = (spout(te + h) - spout(te - h)) * (0.5 / h);
    const cv::Vec3d q = cv::Vec3d(0, 0, 1).cross(pour_dir());
    double wave = 0;
    if (sc().wave_speed_mps > 0)
      wave = sc().wave_speed_mps * (std::sin(2 * kPi * 1.3 * te + static_cast<double>(seed % 7)) +
                                    0.5 * std::sin(2 * kPi * 3.1 * te));
    e.v0 = vs + exit_velocity() + wave * q;
    return e;
  }
  static double fall_time(double z0, double vz, double z1) {
    const double dz = z0 - z1;
    if (dz <= 0) return 0;
    return (vz + std::sqrt(vz * vz + 2 * kG * dz)) / kG;
  }
  double land_time(const Emission& e, double* z_land) const {
    const auto& L = lay();
    const double zr = L.receiver_centre_m[2] + L.rim_height_m;
    const double tr = fall_time(e.S[2], e.v0[2], zr);
    const cv::Vec3d pr = e.S + e.v0 * tr;
    const double dx = pr[0] - L.receiver_centre_m[0], dy = pr[1] - L.receiver_centre_m[1];
    double zl;
    if (std::hypot(dx, dy) < L.receiver_radius_m - L.wall_m)
      zl = L.receiver_centre_m[2] + L.liquid_level_m;
    else if (std::abs(dx) < L.tray_half_size_m && std::abs(dy) < L.tray_half_size_m)
      zl = kTrayFloor;
    else
      zl = 0;
    if (z_land) *z_land = zl;
    return fall_time(e.S[2], e.v0[2], zl);
  }
  // Continuity: the stream thins as it accelerates.
  static double stream_radius(double r_exit_m, double speed_mps) {
    return r_exit_m * std::sqrt(0.7 / std::max(speed_mps, 0.7));
  }
  static cv::Vec3d ballistic(const Emission& e, double tau) {
    return e.S + e.v0 * tau + cv::Vec3d(0, 0, -0.5 * kG * tau * tau);
  }

  void compute_stream(double t, StreamState& st) const {
    st.pts.clear();
    st.particles.clear();
    if (sc().material == PourMaterial::kNone) return;
    const int64_t k_hi = static_cast<int64_t>(std::floor(t / kEmitDt));
    const int64_t k_lo = static_cast<int64_t>(std::floor((t - kMaxFlight) / kEmitDt));
    bool in_run = false;
    bool have_landing = false;
    StreamPoint landing;
    const bool powder = sc().material == PourMaterial::kPowder;
    auto push = [&](const StreamPoint& p) {
      StreamPoint q = p;
      q.run_start = !in_run;
      st.pts.push_back(q);
      in_run = true;
    };
    auto emit_particles = [&](int64_t k, const Emission& e, double tau, double zl) {
      for (int j = 0; j < sc().powder_particles; ++j) {
        const uint64_t h = hash3(scene.seed_, static_cast<uint64_t>(k), 0x900 + j);
        const cv::Vec3d dv(0.045 * gauss(h), 0.045 * gauss(mix(h)), 0.02 * gauss(mix(h + 1)));
        const double ang = 2 * kPi * unit(mix(h + 2)), rr = e.r_m * std::sqrt(unit(mix(h + 3)));
        cv::Vec3d p = e.S + (e.v0 + dv) * tau + cv::Vec3d(0, 0, -0.5 * kG * tau * tau);
        p += cv::Vec3d(rr * std::cos(ang), rr * std::sin(ang), 0);
        const cv::Vec3d v = e.v0 + dv + cv::Vec3d(0, 0, -kG * tau);
        if (p[2] > zl)
          st.particles.push_back({p, v, static_cast<float>(0.6 + 0.4 * unit(mix(h + 4)))});
      }
    };
    for (int64_t k = k_lo; k <= k_hi + 1; ++k) {
      double te = static_cast<double>(k) * kEmitDt;
      if (k == k_hi + 1) te = t;  // the parcel leaving the spout right now
      const double tau = t - te;
      if (tau < 0 || (k == k_hi && tau < 1e-7)) continue;
      const Emission e = emission(te);
      if (!e.on) {
        in_run = false;
        have_landing = false;
        continue;
      }
      double zl;
      const double tl = land_time(e, &zl);
      if (tau >= tl) {
        landing.p = ballistic(e, tl);
        landing.s = te;
        landing.r_m = e.r_m;
        have_landing = true;
        in_run = false;
        continue;
      }
      if (!in_run && have_landing) push(landing);
      have_landing = false;
      StreamPoint p;
      p.p = ballistic(e, tau);
      p.s = te;
      const cv::Vec3d v = e.v0 + cv::Vec3d(0, 0, -kG * tau);
      p.r_m = stream_radius(e.r_m, cv::norm(v));
      push(p);
      if (powder) emit_particles(k, e, tau, zl);
    }
  }

  // --- static scene ----------------------------------------------------------------------
  void trace_static(const cv::Vec3d& o, const cv::Vec3d& d, Hit& hit) const {
    const auto& L = lay();
    hit = Hit();
    if (d[2] < -1e-9) {
      const double t = (0 - o[2]) / d[2];
      const cv::Vec3d p = o + t * d;
      if (t > 0 && p[0] < kWallX) {
        hit.t = t;
        hit.id = kTable;
        hit.n = {0, 0, 1};
      }
    }
    if (d[0] > 1e-9) {
      const double t = (kWallX - o[0]) / d[0];
      if (t > 0 && t < hit.t && o[2] + t * d[2] >= 0) {
        hit.t = t;
        hit.id = kWall;
        hit.n = {-1, 0, 0};
      }
    }
    const cv::Vec3d c = L.receiver_centre_m;
    const double th = L.tray_half_size_m, tw = 0.003, twh = L.tray_wall_height_m;
    hit_box(o, d, {c[0] - th, c[1] - th, 0}, {c[0] + th, c[1] + th, kTrayFloor}, kTray, hit);
    hit_box(o, d, {c[0] - th, c[1] - th, 0}, {c[0] - th + tw, c[1] + th, twh}, kTray, hit);
    hit_box(o, d, {c[0] + th - tw, c[1] - th, 0}, {c[0] + th, c[1] + th, twh}, kTray, hit);
    hit_box(o, d, {c[0] - th, c[1] - th, 0}, {c[0] + th, c[1] - th + tw, twh}, kTray, hit);
    hit_box(o, d, {c[0] - th, c[1] + th - tw, 0}, {c[0] + th, c[1] + th, twh}, kTray, hit);
    // Props on the table: a box and a second, taller box at the back.
    hit_box(o, d, {0.22, -0.32, 0}, {0.34, -0.20, 0.09}, kProp, hit);
    hit_box(o, d, {0.30, 0.16, 0}, {0.40, 0.26, 0.16}, kProp, hit);
    // Cup: outer wall, rim annulus, inner wall, liquid.
    const double R = L.receiver_radius_m, Ri = R - L.wall_m;
    const double z0 = c[2] + kTrayFloor, zr = c[2] + L.rim_height_m, zl = c[2] + L.liquid_level_m;
    double t1, t2;
    if (cyl_roots(o, d, c[0], c[1], R, t1, t2)) {
      for (double t : {t1, t2}) {
        const double z = o[2] + t * d[2];
        if (t > 0 && t < hit.t && z >= z0 && z <= zr) {
          const cv::Vec3d p = o + t * d;
          hit.t = t;
          hit.id = kCupOuter;
          hit.n = cv::Vec3d(p[0] - c[0], p[1] - c[1], 0) * (1.0 / R);
          break;
        }
      }
    }
    if (cyl_roots(o, d, c[0], c[1], Ri, t1, t2)) {
      const double z = o[2] + t2 * d[2];
      if (t2 > 0 && t2 < hit.t && z >= zl && z <= zr) {
        const cv::Vec3d p = o + t2 * d;
        hit.t = t2;
        hit.id = kCupInner;
        hit.n = cv::Vec3d(c[0] - p[0], c[1] - p[1], 0) * (1.0 / Ri);
      }
    }
    if (std::abs(d[2]) > 1e-12) {
      const double t = (zr - o[2]) / d[2];
      const cv::Vec3d p = o + t * d;
      const double rr = std::hypot(p[0] - c[0], p[1] - c[1]);
      if (t > 0 && t < hit.t && rr >= Ri && rr <= R) {
        hit.t = t;
        hit.id = kCupRim;
        hit.n = {0, 0, 1};
      }
      const double tl = (zl - o[2]) / d[2];
      const cv::Vec3d pl = o + tl * d;
      if (tl > 0 && tl < hit.t && std::hypot(pl[0] - c[0], pl[1] - c[1]) < Ri) {
        hit.t = tl;
        hit.id = kCupLiquid;
        hit.n = {0, 0, 1};
      }
    }
  }
  // Shadows on the table and tray from the cup and the props (the only casters there).
  bool in_shadow(const cv::Vec3d& p) const {
    const cv::Vec3d o = p + light * 1e-4;
    const auto& L = lay();
    const cv::Vec3d c = L.receiver_centre_m;
    double t1, t2;
    if (cyl_roots(o, light, c[0], c[1], L.receiver_radius_m, t1, t2)) {
      for (double t : {t1, t2})
        if (t > 0 && o[2] + t * light[2] <= c[2] + L.rim_height_m) return true;
    }
    Hit h;
    hit_box(o, light, {0.22, -0.32, 0}, {0.34, -0.20, 0.09}, kProp, h);
    hit_box(o, light, {0.30, 0.16, 0}, {0.40, 0.26, 0.16}, kProp, h);
    return h.id == kProp;
  }
  // A periodic square wave of `period` at coordinate x, box-filtered over the pixel footprint
  // fp (so that fine stripes far away fade to their mean instead of aliasing): in [0, 1].
  static double stripes(double x, double period, double fp) {
    const double w = std::clamp(fp / period, 1e-6, 1.0);
    auto integral = [&](double u) {  // integral of the 0/1 wave (on for the first half period)
      const double k = std::floor(u);
      return 0.5 * k + std::min(u - k, 0.5);
    };
    const double u0 = x / period - 0.5 * w, u1 = x / period + 0.5 * w;
    return (integral(u1) - integral(u0)) / w;
  }
  static double mix_to(double albedo, double contrast, double on) {
    return albedo * (1 - contrast) + contrast * (0.08 + 0.84 * on);
  }
  double structure_on_wall(const cv::Vec3d& p, double albedo, double fp) const {
    const StaticStructure& st = sc().structure;
    // On a 60 cm x 45 cm panel behind the cup.
    if (std::abs(p[1]) > 0.3 || p[2] < 0.02 || p[2] > 0.47) return albedo;
    if (st.wall_band_contrast > 0)
      albedo = mix_to(albedo, st.wall_band_contrast, stripes(p[2], st.wall_band_period_m, fp));
    if (st.wall_stripe_contrast > 0)
      albedo = mix_to(albedo, st.wall_stripe_contrast, stripes(p[1], st.wall_stripe_period_m, fp));
    return albedo;
  }
  double structure_on_table(const cv::Vec3d& p, double albedo, double fp) const {
    const StaticStructure& st = sc().structure;
    if (st.table_edge_contrast > 0 && std::abs(p[0] - st.table_edge_x_m) < 0.008)
      albedo = mix_to(albedo, st.table_edge_contrast, 0.0);
    if (st.mat_contrast > 0 && std::abs(p[0] - st.mat_centre_m[0]) < 0.08 &&
        std::abs(p[1] - st.mat_centre_m[1]) < 0.06) {
      const double a = stripes(p[0], st.mat_period_m, fp), b = stripes(p[1], st.mat_period_m, fp);
      albedo = mix_to(albedo, st.mat_contrast, a * b + (1 - a) * (1 - b));  // a checker
    }
    return albedo;
  }
  double distractors_on_tray(const cv::Vec3d& p, double albedo, double fp) const {
    const PouringLayout& L = lay();
    const cv::Vec3d& c = L.receiver_centre_m;
    const double r = std::hypot(p[0] - c[0], p[1] - c[1]);
    for (int k = 1; k <= L.distractor_rings; ++k) {
      const double rk = L.receiver_radius_m + k * L.distractor_ring_gap_m;
      const double cover =
          std::clamp((0.0015 + 0.5 * fp - std::abs(r - rk)) / std::max(fp, 1e-6), 0.0, 1.0);
      albedo = albedo * (1 - cover) + 0.08 * cover;
    }
    // Stripes across the tray on the camera's side of the cup (world -x), 4 mm dark every 1 cm.
    if (L.distractor_stripes && p[0] < c[0] - L.receiver_radius_m - 0.004)
      albedo = mix_to(albedo, 0.8, stripes(p[1] - c[1], 0.01, fp));
    return albedo;
  }
  // fp: the pixel footprint on the surface (m), for texture anti-aliasing.
  double shade_static(const cv::Vec3d& o, const cv::Vec3d& d, const Hit& h, double fp) const {
    if (h.id == kSky) return 0.7;
    const cv::Vec3d p = o + h.t * d;
    const uint32_t salt = static_cast<uint32_t>(scene.seed_ * 2654435761u);
    double albedo = 0.5, ambient = 0.5;
    switch (h.id) {
      case kTable: {
        // Wood: broad colour variation, streaky grain along x, fine pores.
        albedo = 0.5 + 0.12 * (fbm2aa(p[0] * 8, p[1] * 8, salt + 1, 3, fp * 8) - 0.5) +
                 0.10 * (fbm2aa(p[0] * 30, p[1] * 260, salt + 2, 3, fp * 260) - 0.5) +
                 0.14 * (fbm2aa(p[0] * 350, p[1] * 350, salt + 12, 2, fp * 350) - 0.5);
        albedo = structure_on_table(p, albedo, fp);
        break;
      }
      case kWall: {
        // Painted wall with a poster and a calendar: large shapes plus print-like detail.
        albedo = 0.62 + 0.15 * (fbm2aa(p[1] * 6, p[2] * 6, salt + 3, 4, fp * 6) - 0.5);
        const bool poster = p[1] > -0.25 && p[1] < 0.15 && p[2] > 0.08 && p[2] < 0.55;
        const bool cal = p[1] > 0.3 && p[1] < 0.6 && p[2] > 0.2 && p[2] < 0.6;
        if (poster) {
          albedo = 0.25 + 0.6 * fbm2aa(p[1] * 25, p[2] * 25, salt + 4, 5, fp * 25);
          if (noise2(p[1] * 90, p[2] * 140, salt + 5) > 0.7) albedo *= 0.5;
        } else if (cal) {
          const double gy = std::fmod(p[1] * 30 + 100, 1.0), gz = std::fmod(p[2] * 30 + 100, 1.0);
          albedo = (gy < 0.08 || gz < 0.08) ? 0.2 : 0.85;
          if (lattice(static_cast<int>(p[1] * 90), static_cast<int>(p[2] * 90), salt + 6) > 0.6)
            albedo -= 0.35;
        }
        albedo = structure_on_wall(p, albedo, fp);
        ambient = 0.75;
        break;
      }
      case kTray:
        albedo = 0.42 + 0.08 * (fbm2aa(p[0] * 300, p[1] * 300, salt + 7, 3, fp * 300) - 0.5) +
                 0.05 * (fbm2aa(p[0] * 20, p[1] * 20, salt + 8, 2, fp * 20) - 0.5);
        if (h.n[2] > 0.5) albedo = distractors_on_tray(p, albedo, fp);
        break;
      case kCupOuter: {
        // Ribbed plastic cup, a bright rolled lip just below the rim (white); a dark cup; a
        // printed one (blocks of print under the same lip).
        const cv::Vec3d c = lay().receiver_centre_m;
        const double ang = std::atan2(p[1] - c[1], p[0] - c[0]);
        const double zr = c[2] + lay().rim_height_m;
        const ReceiverLook look = lay().look;
        const double base = look == ReceiverLook::kDark ? 0.16 : 0.62;
        albedo = base + (look == ReceiverLook::kDark ? 0.02 : 0.05) * std::sin(ang * 48);
        if (look == ReceiverLook::kPrinted && p[2] < zr - 0.012 && p[2] > c[2] + 0.012)
          albedo = lattice(static_cast<int>(std::floor((ang + kPi) * 8)),
                           static_cast<int>(std::floor(p[2] * 90)), salt + 13) > 0.5
                       ? 0.85
                       : 0.18;
        if (p[2] > zr - 0.005)
          albedo = look == ReceiverLook::kDark ? 0.35 : 0.92;
        else if (p[2] > zr - 0.008)
          albedo = look == ReceiverLook::kDark ? 0.12 : 0.45;
        albedo += 0.04 * (fbm2aa(ang * 20, p[2] * 200, salt + 9, 2, fp * 200) - 0.5);
        break;
      }
      case kCupRim:
        albedo = lay().look == ReceiverLook::kDark ? 0.3 : 0.97;
        ambient = 0.8;
        break;
      case kCupInner:
        albedo = (lay().look == ReceiverLook::kDark ? 0.15 : 0.55) +
                 0.03 * std::sin(std::atan2(p[1], p[0]) * 48);
        ambient = 0.35;
        break;
      case kCupLiquid:
        if (lay().has_liquid) {
          albedo = 0.30 + 0.1 * (fbm2aa(p[0] * 120, p[1] * 120, salt + 10, 3, fp * 120) - 0.5);
        } else {
          albedo = lay().look == ReceiverLook::kDark ? 0.13 : 0.5;  // the empty cup's floor
        }
        ambient = 0.4;
        break;
      case kProp: {
        const double u = (std::abs(h.n[0]) > 0.5) ? p[1] : p[0];
        albedo = 0.35 + 0.5 * fbm2aa(u * 40, p[2] * 40, salt + 11, 4, fp * 40);
        break;
      }
      default:
        break;
    }
    double diff = std::max(0.0, h.n.dot(light));
    if (diff > 0 && (h.id == kTable || h.id == kTray) && in_shadow(p)) diff = 0;
    const double val = albedo * (ambient + (1 - ambient) * 1.1 * diff);
    return std::clamp(val, 0.0, 1.2);
  }

  // --- construction -----------------------------------------------------------------------
  void build() {
    const StereoCalibration& cal = scene.calib_;
    light = cv::normalize(sc().light.direction);
    std::mt19937_64 rng(scene.seed_ ^ 0x5eed5eedULL);
    std::uniform_real_distribution<double> u01(0, 1);
    for (int i = 0; i < 3; ++i)
      vib_f[i] = std::array<double, 3>{7.3, 13.1, 21.7}[i] * (0.9 + 0.2 * u01(rng));
    for (double& p : vib_phase) p = 2 * kPi * u01(rng);
    const auto m = sc().material;
    container_albedo = m == PourMaterial::kCoke     ? 0.42f
                       : m == PourMaterial::kJelly  ? 0.5f
                       : m == PourMaterial::kPowder ? 0.75f
                                                    : 0.62f;
    if (cont().albedo >= 0) container_albedo = static_cast<float>(cont().albedo);

    const cv::Matx44d& Twc = cal.T_world_camera;
    const cv::Matx33d R_wl(Twc(0, 0), Twc(0, 1), Twc(0, 2), Twc(1, 0), Twc(1, 1), Twc(1, 2),
                           Twc(2, 0), Twc(2, 1), Twc(2, 2));
    const cv::Vec3d C_l(Twc(0, 3), Twc(1, 3), Twc(2, 3));
    for (int s = 0; s < 2; ++s) {
      SideData& sd = side[s];
      const cv::Matx33d& K = s == 0 ? cal.K1 : cal.K2;
      const cv::Mat& D = s == 0 ? cal.D1 : cal.D2;
      Camera& c = sd.cam;
      c.fx = K(0, 0);
      c.fy = K(1, 1);
      c.cx = K(0, 2);
      c.cy = K(1, 2);
      c.k1 = D.at<double>(0);
      c.k2 = D.at<double>(1);
      c.p1 = D.at<double>(2);
      c.p2 = D.at<double>(3);
      c.k3 = D.total() > 4 ? D.at<double>(4) : 0.0;
      if (s == 0) {
        c.R_cw = R_wl.t();
        c.C_w = C_l;
      } else {
        // X_r = R X_l + T, X_l = R_wl^T (X_w - C_l)  =>  X_r = R R_wl^T (X_w - C_l) + T.
        c.R_cw = cal.R * R_wl.t();
        c.C_w = C_l - R_wl * (cal.R.t() * cal.T);
      }
      const cv::Matx33d R_wc = c.R_cw.t();
      sd.rays.resize(static_cast<size_t>(kW) * kH);
      sd.depth.create(kH, kW, CV_32F);
      cv::Mat bgf(kH, kW, CV_32F);
      cv::Mat ids(kH, kW, CV_8U);
      std::vector<cv::Vec2d> xy(static_cast<size_t>(kW) * kH);
      auto ray_at = [&](double u, double v, cv::Vec2d& guess) {
        c.undistort(u, v, guess[0], guess[1]);
        return cv::normalize(R_wc * cv::Vec3d(guess[0], guess[1], 1.0));
      };
      auto shade_ray = [&](const cv::Vec3d& d, Hit& h) {
        trace_static(c.C_w, d, h);
        const double fp =
            std::isfinite(h.t) ? h.t / c.fx / std::max(std::abs(h.n.dot(d)), 0.15) : 1.0;
        return shade_static(c.C_w, d, h, fp);
      };
      // Rows are independent (each starts from its own guess), so they run in parallel and the
      // result does not depend on the thread count.
      cv::parallel_for_(cv::Range(0, kH), [&](const cv::Range& rows) {
        for (int y = rows.start; y < rows.end; ++y) {
          for (int x = 0; x < kW; ++x) {
            const size_t i = static_cast<size_t>(y) * kW + x;
            cv::Vec2d g = x > 0 ? xy[i - 1] : cv::Vec2d((x - c.cx) / c.fx, (y - c.cy) / c.fy);
            const cv::Vec3d d = ray_at(x, y, g);
            xy[i] = g;
            sd.rays[i] = cv::Vec3f(d);
            Hit h;
            bgf.at<float>(y, x) = static_cast<float>(shade_ray(d, h) * 200.0);
            sd.depth.at<float>(y, x) = std::isfinite(h.t) ? static_cast<float>(h.t) : 1e6f;
            ids.at<uint8_t>(y, x) = static_cast<uint8_t>(h.id);
          }
        }
      });
      // Geometric anti-aliasing: 4 more samples where objects meet (the cup rim, box edges).
      // Reads the first pass only (sums go to `aa`), so rows are independent again.
      cv::Mat aa = bgf.clone();
      cv::parallel_for_(cv::Range(1, kH - 1), [&](const cv::Range& rows) {
        for (int y = rows.start; y < rows.end; ++y) {
          for (int x = 1; x < kW - 1; ++x) {
            const uint8_t id = ids.at<uint8_t>(y, x);
            const float dz = sd.depth.at<float>(y, x);
            bool edge = false;
            for (const cv::Point o :
                 {cv::Point(1, 0), cv::Point(-1, 0), cv::Point(0, 1), cv::Point(0, -1)}) {
              edge |= ids.at<uint8_t>(y + o.y, x + o.x) != id ||
                      std::abs(sd.depth.at<float>(y + o.y, x + o.x) - dz) > 0.03f * dz;
            }
            if (!edge) continue;
            double sum = bgf.at<float>(y, x);
            for (const cv::Point2d o : {cv::Point2d(-0.3, -0.3), cv::Point2d(0.3, -0.3),
                                        cv::Point2d(-0.3, 0.3), cv::Point2d(0.3, 0.3)}) {
              cv::Vec2d g = xy[static_cast<size_t>(y) * kW + x];
              Hit h;
              sum += shade_ray(ray_at(x + o.x, y + o.y, g), h) * 200.0;
            }
            aa.at<float>(y, x) = static_cast<float>(sum / 5);
          }
        }
      });
      bgf = aa;
      // Lens blur and vignetting of a cheap wide lens.
      cv::GaussianBlur(bgf, bgf, cv::Size(0, 0), 0.5);
      for (int y = 0; y < kH; ++y) {
        float* row = bgf.ptr<float>(y);
        for (int x = 0; x < kW; ++x) {
          const double rx = (x - c.cx) / 400.0, ry = (y - c.cy) / 400.0;
          row[x] *= static_cast<float>(1.0 - 0.25 * (rx * rx + ry * ry));
        }
      }
      bgf.convertTo(sd.bg, CV_8U);
      sd.noise.resize(static_cast<size_t>(kW) * kH + 65536);
      std::normal_distribution<double> nd(0, sc().noise_sigma);
      for (auto& v : sd.noise)
        v = static_cast<int8_t>(std::clamp(std::lround(nd(rng)), -127L, 127L));
      sd.flicker_phase = 2 * kPi * u01(rng);
      sd.spix.assign(static_cast<size_t>(kW) * kH, StreamPix());
      sd.touched.reserve(static_cast<size_t>(kW) * kH / 4);
      sd.newval.reserve(static_cast<size_t>(kW) * kH / 4);
      sd.proj.reserve(1024);
      sd.stream.pts.reserve(1024);
      sd.stream.particles.reserve(4096);
      sd.composed.create(kH, kW, CV_8U);
      sd.col0.resize(kW);
      sd.col1.resize(kW);
      sd.row_off.resize(kW);
      sd.row_w.resize(kW);
      sd.cont_depth.create(kH, kW, CV_32F);
    }
  }

  // --- per frame ------------------------------------------------------------------------
  double scene_time(int64_t t_ns) const {
    double t = static_cast<double>(t_ns - kT0Ns) * 1e-9;
    const double D = sc().duration_s;
    if (t >= D) t = std::fmod(t, D);
    return t;
  }

  // Container ray cast inside its projected bounding box; writes `composed` and cont_depth.
  // The gripper/forearm holding the container: a box in the container frame, above its body.
  // Its box in the container frame: beside the body (just inside its surface), along the
  // body below a bottle's neck.
  void gripper_box(cv::Vec3d& lo, cv::Vec3d& hi) const {
    const SourceContainer& c = cont();
    const double z1 =
        c.shape == SourceContainer::Shape::kBottle ? -(c.neck_height_m + 0.005) : -0.040;
    lo = {-0.022, c.radius_m - 0.005, -std::min(0.095, c.height_m - 0.01)};
    hi = {0.022, 0.40, std::max(z1, lo[2] + 0.02)};
  }
  // Image rectangle containing the local box [lo, hi] of the container frame.
  static cv::Rect project_box(const SideData& sd, const cv::Vec3d& Co, const cv::Matx33d& R,
                              const cv::Vec3d& lo, const cv::Vec3d& hi) {
    double umin = 1e9, umax = -1e9, vmin = 1e9, vmax = -1e9;
    for (int i = 0; i < 8; ++i) {
      const cv::Vec3d pl((i & 1) ? hi[0] : lo[0], (i & 2) ? hi[1] : lo[1], (i & 4) ? hi[2] : lo[2]);
      double u, v, dist;
      if (!sd.cam.project(Co + R * pl, u, v, dist)) return cv::Rect(0, 0, kW, kH);
      umin = std::min(umin, u);
      umax = std::max(umax, u);
      vmin = std::min(vmin, v);
      vmax = std::max(vmax, v);
    }
    umin = std::clamp(umin, -10.0, kW + 10.0);
    umax = std::clamp(umax, -10.0, kW + 10.0);
    vmin = std::clamp(vmin, -10.0, kH + 10.0);
    vmax = std::clamp(vmax, -10.0, kH + 10.0);
    // Distortion bends straight box edges outward a little: pad.
    const cv::Rect box(static_cast<int>(umin) - 6, static_cast<int>(vmin) - 6,
                       static_cast<int>(umax - umin) + 13, static_cast<int>(vmax - vmin) + 13);
    return box & cv::Rect(0, 0, kW, kH);
  }

  // Calls fn(out_pixel, container_depth, static_depth, ray_in_container_frame) for each pixel
  // of `r`.
  template <typename Fn>
  static void for_each_ray(SideData& sd, const cv::Rect& r, const cv::Matx33d& Rt, Fn&& fn) {
    for (int y = r.y; y < r.y + r.height; ++y) {
      uint8_t* out = sd.composed.ptr<uint8_t>(y);
      float* cd = sd.cont_depth.ptr<float>(y);
      const float* sdp = sd.depth.ptr<float>(y);
      for (int x = r.x; x < r.x + r.width; ++x) {
        const cv::Vec3f& rw = sd.rays[static_cast<size_t>(y) * kW + x];
        fn(out[x], cd[x], sdp[x], Rt * cv::Vec3d(rw[0], rw[1], rw[2]));
      }
    }
  }

  void draw_gripper(SideData& sd, const cv::Vec3d& Co, const cv::Matx33d& Rt, const cv::Rect& r) {
    const cv::Vec3d o = Rt * (sd.cam.C_w - Co);
    const cv::Vec3d light_l = Rt * light;
    const uint32_t salt = static_cast<uint32_t>(scene.seed_) + 91;
    cv::Vec3d lo, hi;
    gripper_box(lo, hi);
    for_each_ray(sd, r, Rt, [&](uint8_t& out, float& cd, float sdp, const cv::Vec3d& d) {
      Hit h;
      h.t = std::min<double>(sdp, cd);
      hit_box(o, d, lo, hi, 1, h);
      if (h.id != 1) return;
      cd = static_cast<float>(h.t);
      const cv::Vec3d p = o + h.t * d;
      // Dark anodized gripper with lighter screws and a cable.
      double albedo = 0.22 + 0.12 * (fbm2(p[1] * 60, (p[0] + p[2]) * 60, salt, 3) - 0.5);
      if (lattice(static_cast<int>(std::floor(p[1] * 40)),
                  static_cast<int>(std::floor((p[0] + p[2]) * 40)), salt) > 0.88)
        albedo = 0.7;
      const double diff = std::max(0.0, h.n.dot(light_l));
      out = cv::saturate_cast<uint8_t>(albedo * (0.5 + 0.55 * diff) * 200.0);
    });
  }

  // Container and gripper ray cast inside their projected boxes; writes `composed` and
  // cont_depth.
  void draw_container(SideData& sd, double t) {
    const cv::Vec3d Co = opening_centre(t);
    const cv::Matx33d R = container_R(t), Rt = R.t();
    const SourceContainer& C = cont();
    const double a = C.radius_m, h = C.height_m;
    const cv::Rect rc = project_box(sd, Co, R, {-a, -a, -h}, {a, a, 0});
    cv::Vec3d glo, ghi;
    gripper_box(glo, ghi);
    const cv::Rect rg = project_box(sd, Co, R, glo, ghi);
    sd.cont_rect = rc | rg;
    if (sc().plain_arm.enabled) {
      cv::Vec3d lo, hi;
      sc().plain_arm.box_at(t, lo, hi);
      sd.cont_rect |= project_box(sd, cv::Vec3d(0, 0, 0), cv::Matx33d::eye(), lo, hi);
    }
    sd.cont_depth(sd.cont_rect).setTo(kInf);
    const cv::Vec3d o = Rt * (sd.cam.C_w - Co);
    const uint32_t salt = static_cast<uint32_t>(scene.seed_) + 77;
    const cv::Vec3d light_l = Rt * light;
    const bool box = C.shape == SourceContainer::Shape::kBox;
    // The label and pattern cover the body between 27 % and 73 % of its height (a bottle's
    // neck and shoulder stay plain).
    const double label_lo = -0.095 * h / 0.13, label_hi = -0.035 * h / 0.13;
    for_each_ray(sd, rc, Rt, [&](uint8_t& out, float& cd, float sdp, const cv::Vec3d& d) {
      ContainerHit ch;
      hit_source(C, o, d, ch);
      if (!std::isfinite(ch.t) || ch.t >= sdp) return;
      cd = static_cast<float>(ch.t);
      const cv::Vec3d& p = ch.p_local;
      double albedo = container_albedo, ambient = 0.5;
      const bool neck = C.shape == SourceContainer::Shape::kBottle && p[2] > -C.neck_height_m;
      if (ch.part == 1) {
        // Surface coordinates: angle around the axis (a box: along the face, as if it were
        // an angle) and height.
        const double ang = box ? (std::abs(ch.n_local[0]) > 0.5 ? p[1] : p[0]) / a +
                                     (ch.n_local[0] + 2 * ch.n_local[1]) * 2.0
                               : std::atan2(p[1], p[0]);
        const double z = p[2];
        if (z > -0.005) {
          albedo = 0.9;  // lip
        } else if (!neck && z < label_hi && z > label_lo) {
          if (C.texture == SourceContainer::Texture::kLabel) {
            // Label with print-like blocks; moves rigidly with the container.
            const int cu = static_cast<int>(std::floor((ang + kPi) * 6)),
                      cv_ = static_cast<int>(std::floor(z * 120));
            albedo = lattice(cu, cv_, salt) > 0.45 ? 0.85 : 0.2;
            if (z < label_lo + 0.007 || z > label_hi - 0.007) albedo = 0.3;
          } else if (C.texture == SourceContainer::Texture::kPattern) {
            const double su = stripes(ang * a, C.pattern_period_m, 0),
                         sz = stripes(z, C.pattern_period_m, 0);
            albedo = (su > 0.5) != (sz > 0.5) ? 0.88 : 0.1;
          }
        }
        albedo += 0.12 * (fbm2(ang * 8, z * 80, salt + 1, 2) - 0.5);
      } else if (ch.part == 3) {
        albedo = 0.25;
        ambient = 0.3;
      } else if (ch.part == 2) {
        albedo = 0.5;
      }
      const double diff = std::max(0.0, ch.n_local.dot(light_l));
      double val = albedo * (ambient + (1 - ambient) * 1.1 * diff);
      if (ch.part == 1) {
        // A specular band on the curved wall (a sharp glint on a flat face).
        const cv::Vec3d vdir = -d;
        const cv::Vec3d hv = cv::normalize(vdir + light_l);
        val += 0.5 * std::pow(std::max(0.0, ch.n_local.dot(hv)), 40.0);
      }
      out = cv::saturate_cast<uint8_t>(val * 200.0);
    });
    draw_gripper(sd, Co, Rt, rg);
    if (sc().plain_arm.enabled) draw_plain_arm(sd, t);
  }

  // The untextured arm (PlainArm): ray cast with 2x2 sub-samples per pixel, blended by
  // coverage, so its edges move smoothly with a sub-pixel sway (a hard edge jumping whole
  // pixels would look like no real camera's image of it). Depth-tested against the static
  // scene and the container; it occludes the stream like the container does.
  void draw_plain_arm(SideData& sd, double t) {
    const PlainArm& arm = sc().plain_arm;
    cv::Vec3d lo, hi;
    arm.box_at(t, lo, hi);
    const cv::Rect r = project_box(sd, cv::Vec3d(0, 0, 0), cv::Matx33d::eye(), lo, hi);
    const cv::Vec3d& o = sd.cam.C_w;
    for (int y = r.y; y < r.y + r.height; ++y) {
      uint8_t* out = sd.composed.ptr<uint8_t>(y);
      float* cd = sd.cont_depth.ptr<float>(y);
      const float* sdp = sd.depth.ptr<float>(y);
      const int yn = y + 1 < kH ? y + 1 : y - 1;
      for (int x = r.x; x < r.x + r.width; ++x) {
        const cv::Vec3f& c = sd.rays[static_cast<size_t>(y) * kW + x];
        const int xn = x + 1 < kW ? x + 1 : x - 1;
        // Rays of the neighbouring pixel centres, per pixel step (signed at the border).
        const cv::Vec3f dx =
            (sd.rays[static_cast<size_t>(y) * kW + xn] - c) * static_cast<float>(xn - x);
        const cv::Vec3f dy =
            (sd.rays[static_cast<size_t>(yn) * kW + x] - c) * static_cast<float>(yn - y);
        const double occ = std::min<double>(sdp[x], cd[x]);
        int hits = 0;
        double shade = 0, nearest = kInf;
        for (int k = 0; k < 4; ++k) {
          const float fx = (k & 1) ? 0.25f : -0.25f, fy = (k & 2) ? 0.25f : -0.25f;
          const cv::Vec3f rf = c + fx * dx + fy * dy;
          const cv::Vec3d d = cv::normalize(cv::Vec3d(rf[0], rf[1], rf[2]));
          Hit h;
          h.t = occ;
          hit_box(o, d, lo, hi, 1, h);
          if (h.id != 1) continue;
          ++hits;
          shade += arm.albedo * (0.5 + 0.5 * 1.1 * std::max(0.0, h.n.dot(light))) * 200.0;
          nearest = std::min(nearest, h.t);
        }
        if (hits == 0) continue;
        out[x] = cv::saturate_cast<uint8_t>((out[x] * (4 - hits) + shade) / 4.0);
        if (hits >= 2) cd[x] = static_cast<float>(nearest);
      }
    }
  }

  float sample(const cv::Mat& img, float x, float y) const {
    x = std::clamp(x, 0.0f, kW - 1.001f);
    y = std::clamp(y, 0.0f, kH - 1.001f);
    const int ix = static_cast<int>(x), iy = static_cast<int>(y);
    const float fx = x - ix, fy = y - iy;
    const uint8_t* r0 = img.ptr<uint8_t>(iy);
    const uint8_t* r1 = img.ptr<uint8_t>(iy + 1);
    const float a = r0[ix] + (r0[ix + 1] - r0[ix]) * fx;
    const float b = r1[ix] + (r1[ix + 1] - r1[ix]) * fx;
    return a + (b - a) * fy;
  }

  float occluder_depth(const SideData& sd, int x, int y) const {
    float d = sd.depth.at<float>(y, x);
    if (sd.cont_rect.contains(cv::Point(x, y))) d = std::min(d, sd.cont_depth.at<float>(y, x));
    return d;
  }

  void draw_stream(SideData& sd) {
    const StreamState& st = sd.stream;
    const auto m = sc().material;
    auto& proj = sd.proj;
    proj.resize(st.pts.size());
    for (size_t i = 0; i < st.pts.size(); ++i) {
      const auto& sp = st.pts[i];
      ProjPt& pp = proj[i];
      double u, v, dist;
      pp.ok = sd.cam.project(sp.p, u, v, dist);
      if (!pp.ok) continue;
      // Pixel radius: project a point one radius to the side (camera x axis).
      const cv::Vec3d side_w = sd.cam.R_cw.t() * cv::Vec3d(1, 0, 0);
      double u2 = u, v2 = v, d2 = 0;
      sd.cam.project(sp.p + sp.r_m * side_w, u2, v2, d2);
      pp.u = static_cast<float>(u);
      pp.v = static_cast<float>(v);
      pp.dist = static_cast<float>(dist);
      pp.r = static_cast<float>(std::hypot(u2 - u, v2 - v));
      pp.s = static_cast<float>(sp.s);
    }
    sd.touched.clear();
    for (size_t i = 1; i < st.pts.size(); ++i) {
      if (st.pts[i].run_start || !proj[i].ok || !proj[i - 1].ok) continue;
      const ProjPt& A = proj[i - 1];
      const ProjPt& B = proj[i];
      const float rmax = std::max(A.r, B.r) + 1.0f;
      const int x0 = std::max(0, static_cast<int>(std::floor(std::min(A.u, B.u) - rmax)));
      const int x1 = std::min(kW - 1, static_cast<int>(std::ceil(std::max(A.u, B.u) + rmax)));
      const int y0 = std::max(0, static_cast<int>(std::floor(std::min(A.v, B.v) - rmax)));
      const int y1 = std::min(kH - 1, static_cast<int>(std::ceil(std::max(A.v, B.v) + rmax)));
      if (x0 > x1 || y0 > y1) continue;
      const float dx = B.u - A.u, dy = B.v - A.v, L2 = dx * dx + dy * dy;
      const float inv = L2 > 1e-9f ? 1.0f / L2 : 0.0f;
      const float Ln = std::sqrt(L2);
      const float nx = Ln > 1e-6f ? -dy / Ln : 1.0f, ny = Ln > 1e-6f ? dx / Ln : 0.0f;
      for (int y = y0; y <= y1; ++y) {
        for (int x = x0; x <= x1; ++x) {
          const float px = x - A.u, py = y - A.v;
          const float lam = std::clamp((px * dx + py * dy) * inv, 0.0f, 1.0f);
          const float qx = px - lam * dx, qy = py - lam * dy;
          const float d = std::sqrt(qx * qx + qy * qy);
          const float r = A.r + lam * (B.r - A.r);
          const float e = d - r;
          if (e >= 0.5f) continue;
          const size_t idx = static_cast<size_t>(y) * kW + x;
          StreamPix& sp = sd.spix[idx];
          if (e >= sp.e) continue;
          if (sp.e == kInf) sd.touched.push_back(static_cast<int>(idx));
          const float sgn = (qx * nx + qy * ny) >= 0 ? 1.0f : -1.0f;
          sp.e = e;
          sp.w = sgn * std::min(d / std::max(r, 0.3f), 1.0f);
          sp.s = A.s + lam * (B.s - A.s);
          sp.dist = A.dist + lam * (B.dist - A.dist);
          sp.r = r;
          sp.nx = nx;
          sp.ny = ny;
        }
      }
    }
    const uint32_t salt = static_cast<uint32_t>(scene.seed_) + 501;
    // Exposure blur: a pixel on a steady stream sees the parcels emitted during the last
    // exposure_s pass by (emission time advances 1:1 with time at a fixed place), so texture is
    // averaged over s in [s - exposure, s].
    const double T = sc().exposure_s;
    auto tex1 = [&](double s, double f, double off, uint32_t salt1) {
      float sum = 0;
      for (int k = 0; k < 4; ++k) sum += noise1((s - T * (k + 0.5) / 4) * f + off, salt1);
      return sum * 0.25f;
    };
    auto tex2 = [&](double s, double f, double w2, uint32_t salt1) {
      float sum = 0;
      for (int k = 0; k < 4; ++k) sum += noise2((s - T * (k + 0.5) / 4) * f, w2, salt1);
      return sum * 0.25f;
    };
    sd.newval.resize(sd.touched.size());
    for (size_t j = 0; j < sd.touched.size(); ++j) {
      const int idx = sd.touched[j];
      const int x = idx % kW, y = idx / kW;
      StreamPix& sp = sd.spix[idx];
      const float B = sd.composed.data[idx];
      float out = B;
      if (sp.dist <= occluder_depth(sd, x, y) + 0.002f) {
        const float alpha = std::clamp(0.5f - sp.e, 0.0f, 1.0f);
        const float w = sp.w, aw = std::abs(w);
        const double s = sp.s;
        float val = B;
        switch (m) {
          case PourMaterial::kWater: {
            // A liquid cylinder is a lens: it shows the background displaced (and flipped)
            // across its width, a little darker, with dark edges and a highlight.
            // The varicose waves (≈ 50 Hz of emission time, see emission()) tilt the surface:
            // the refracted background shifts and the highlight glints on the wave crests, the
            // sparkle by which a thin water stream is seen in video. Fine ripples add a little.
            const float wave = tex1(s, 50.0, 3.0, salt + 2);
            const float off = -1.6f * w * sp.r * (0.6f + 0.8f * wave);
            const float Br = sample(sd.composed, x + off * sp.nx, y + off * sp.ny);
            const float tex = 0.3f * tex1(s, 400.0, 0.0, salt) + 0.7f * wave;
            val = 0.9f * Br + 8.0f - 22.0f * smoothstep(0.55f, 1.0f, aw) +
                  70.0f * std::exp(-((w + 0.4f) / 0.25f) * ((w + 0.4f) / 0.25f)) *
                      smoothstep(0.25f, 0.85f, tex);
            break;
          }
          case PourMaterial::kCoke: {
            const float tex =
                0.6f * tex1(s, 500.0, 0.0, salt) + 0.4f * tex1(s, 110.0, 5.0, salt + 2);
            val = 34.0f + 14.0f * (1 - w * w) + 16.0f * (tex - 0.5f) +
                  70.0f * std::exp(-((w + 0.35f) / 0.16f) * ((w + 0.35f) / 0.16f)) *
                      (0.6f + 0.4f * tex1(s, 300.0, 7.0, salt + 1));
            break;
          }
          case PourMaterial::kDish: {
            // Viscous, tinted (green reads darker in gray), smooth: no ripple texture.
            const float off = -1.2f * w * sp.r;
            const float Br = sample(sd.composed, x + off * sp.nx, y + off * sp.ny);
            const float op = static_cast<float>(sc().dish_opacity);
            val = (1 - op) * Br + op * 80.0f +
                  30.0f * std::exp(-((w + 0.35f) / 0.22f) * ((w + 0.35f) / 0.22f)) -
                  18.0f * smoothstep(0.55f, 1.0f, aw);
            break;
          }
          case PourMaterial::kJelly: {
            const float tex = tex2(s, 250.0, w * 2.0, salt);
            val = 34.0f + 26.0f * (1 - w * w) + 24.0f * (tex - 0.5f) +
                  55.0f * std::exp(-((w + 0.3f) / 0.2f) * ((w + 0.3f) / 0.2f));
            break;
          }
          case PourMaterial::kPowder: {
            const float dens =
                static_cast<float>(sc().powder_density) * (0.4f + tex2(s, 600.0, w * 3.0, salt));
            val = B + dens * (228.0f - B);
            break;
          }
          case PourMaterial::kNone:
            break;
        }
        out = B + alpha * (val - B);
      }
      sd.newval[j] = out;
      sp = StreamPix();
    }
    for (size_t j = 0; j < sd.touched.size(); ++j)
      sd.composed.data[sd.touched[j]] = cv::saturate_cast<uint8_t>(sd.newval[j]);

    // Powder particles: small soft dots.
    // Powder particles: soft dots streaked over the exposure (3 sub-positions).
    for (const auto& pt : st.particles) {
      for (int sub = 0; sub < 3; ++sub) {
        const cv::Vec3d q = pt.p - pt.v * (T * sub / 2.0);
        double u, v, dist;
        if (!sd.cam.project(q, u, v, dist)) continue;
        const int ix = static_cast<int>(std::floor(u)), iy = static_cast<int>(std::floor(v));
        if (ix < 0 || iy < 0 || ix >= kW - 1 || iy >= kH - 1) continue;
        if (dist > occluder_depth(sd, ix, iy) + 0.002) continue;
        const float fx = static_cast<float>(u - ix), fy = static_cast<float>(v - iy);
        const float wts[4] = {(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy};
        const int offs[4] = {0, 1, kW, kW + 1};
        for (int k = 0; k < 4; ++k) {
          uint8_t& px = sd.composed.data[static_cast<size_t>(iy) * kW + ix + offs[k]];
          const float a = 0.45f * pt.bright * wts[k];
          px = cv::saturate_cast<uint8_t>(px + a * (235.0f - px));
        }
      }
    }
  }

  // Rig vibration at time t: image shift (px) and rotation (rad) about the image centre, each
  // a sum of three sines, the rotation with its own phases.
  struct Shake {
    double sx = 0, sy = 0, rot = 0;
  };
  Shake vibration(double t) const {
    const double amp = sc().vibration_px / std::sqrt(1.5);  // RMS of the three-sine sum
    double sx = 0, sy = 0, sr = 0;
    const double w[3] = {1.0, 0.7, 0.4};
    for (int i = 0; i < 3; ++i) {
      sx += w[i] * std::sin(2 * kPi * vib_f[i] * t + vib_phase[i]);
      sy += w[i] * std::sin(2 * kPi * vib_f[i] * 1.07 * t + vib_phase[i + 3]);
      sr += w[i] * std::sin(2 * kPi * vib_f[i] * 0.93 * t + vib_phase[i] + vib_phase[i + 3]);
    }
    Shake out;
    out.sx = std::clamp(amp * sx, -1.0, 1.0);
    out.sy = std::clamp(amp * sy, -1.0, 1.0);
    // vibration_rotation_px RMS at the corners (400 px from the centre).
    out.rot = std::clamp(sc().vibration_rotation_px / std::sqrt(1.5) * sr, -1.0, 1.0) / 400.0;
    return out;
  }

  void render(Side s, int64_t frame, cv::Mat& out, bool with_stream) {
    SideData& sd = side[static_cast<int>(s)];
    const int64_t t_ns = scene.capture_time_ns(s, frame);
    const double t = scene_time(t_ns);
    sd.bg.copyTo(sd.composed);
    draw_container(sd, t);
    if (with_stream) {
      compute_stream(t, sd.stream);
      draw_stream(sd);
    }
    // Rig vibration: a small rotation of the whole rig, i.e. a global sub-pixel shift
    // (dst(x, y) = src(x - sx, y - sy), bilinear, replicated border) plus a rotation about the
    // image centre (to first order: row y shifts by -rot (y - cy) in x, column x by
    // +rot (x - cx) in y), fused with the exposure flicker (mains-lit room), the light level
    // and sensor noise in one pass that allocates nothing.
    const Shake sh = vibration(static_cast<double>(t_ns) * 1e-9);
    const double cx = 0.5 * (kW - 1), cy = 0.5 * (kH - 1);
    for (int x = 0; x < kW; ++x) {
      const double by = -(sh.sy + sh.rot * (x - cx));
      const int oy = static_cast<int>(std::floor(by));
      sd.row_off[x] = oy;
      sd.row_w[x] = static_cast<int>(std::lround((by - oy) * 256));
    }
    const uint64_t h =
        hash3(scene.seed_, static_cast<uint64_t>(s) + 10, static_cast<uint64_t>(frame));
    const double tt = static_cast<double>(t_ns) * 1e-9;
    const double gain =
        sc().light.level *
        (1.0 + sc().flicker * (0.7 * std::sin(2 * kPi * 100.0 * tt + sd.flicker_phase) +
                               0.3 * (2 * unit(h) - 1)));
    const int64_t g = std::lround(gain * 256);
    const int8_t* nz = sd.noise.data() + (mix(h) % 65536);
    out.create(kH, kW, CV_8UC1);
    const bool rotates = sh.rot != 0;
    for (int y = 0; y < kH; ++y) {
      const double bx = -(sh.sx - sh.rot * (y - cy));
      const int ox = static_cast<int>(std::floor(bx));
      const int fx = static_cast<int>(std::lround((bx - ox) * 256));
      if (y == 0 || rotates) {
        for (int x = 0; x < kW; ++x) {
          sd.col0[x] = std::clamp(x + ox, 0, kW - 1);
          sd.col1[x] = std::clamp(x + ox + 1, 0, kW - 1);
        }
      }
      uint8_t* dst = out.ptr<uint8_t>(y);
      const int8_t* nrow = nz + static_cast<size_t>(y) * kW;
      if (!rotates) {
        // One vertical offset for the whole row: today's fast path.
        const int oy = sd.row_off[0], fy = sd.row_w[0];
        const uint8_t* r0 = sd.composed.ptr<uint8_t>(std::clamp(y + oy, 0, kH - 1));
        const uint8_t* r1 = sd.composed.ptr<uint8_t>(std::clamp(y + oy + 1, 0, kH - 1));
        const int w00 = (256 - fx) * (256 - fy), w01 = fx * (256 - fy), w10 = (256 - fx) * fy,
                  w11 = fx * fy;
        for (int x = 0; x < kW; ++x) {
          const int c0 = sd.col0[x], c1 = sd.col1[x];
          const int64_t bil = int64_t{w00} * r0[c0] + int64_t{w01} * r0[c1] +
                              int64_t{w10} * r1[c0] + int64_t{w11} * r1[c1];
          const int v = static_cast<int>((bil * g + (int64_t{1} << 23)) >> 24) + nrow[x];
          dst[x] = static_cast<uint8_t>(v < 0 ? 0 : v > 255 ? 255 : v);
        }
        continue;
      }
      for (int x = 0; x < kW; ++x) {
        const int oy = sd.row_off[x], fy = sd.row_w[x];
        const uint8_t* r0 = sd.composed.ptr<uint8_t>(std::clamp(y + oy, 0, kH - 1));
        const uint8_t* r1 = sd.composed.ptr<uint8_t>(std::clamp(y + oy + 1, 0, kH - 1));
        const int c0 = sd.col0[x], c1 = sd.col1[x];
        const int64_t bil = int64_t{(256 - fx) * (256 - fy)} * r0[c0] +
                            int64_t{fx * (256 - fy)} * r0[c1] + int64_t{(256 - fx) * fy} * r1[c0] +
                            int64_t{fx * fy} * r1[c1];
        const int v = static_cast<int>((bil * g + (int64_t{1} << 23)) >> 24) + nrow[x];
        dst[x] = static_cast<uint8_t>(v < 0 ? 0 : v > 255 ? 255 : v);
      }
    }
  }

  // --- truth -----------------------------------------------------------------------------
  bool visible_left(const cv::Vec3d& p, double t) const {
    const SideData& sd = side[0];
    double u, v, dist;
    if (!sd.cam.project(p, u, v, dist)) return false;
    const int x = static_cast<int>(std::lround(u)), y = static_cast<int>(std::lround(v));
    if (x < 0 || y < 0 || x >= kW || y >= kH) return false;
    if (dist > sd.depth.at<float>(y, x) + 0.003) return false;
    const cv::Vec3d Co = opening_centre(t);
    const cv::Matx33d Rt = container_R(t).t();
    ContainerHit ch;
    const cv::Vec3d d = (p - sd.cam.C_w) * (1.0 / dist);
    const cv::Vec3d o = Rt * (sd.cam.C_w - Co), dl = Rt * d;
    hit_source(cont(), o, dl, ch);
    if (ch.t < dist - 0.001) return false;
    Hit h;
    h.t = dist - 0.001;
    cv::Vec3d glo, ghi;
    gripper_box(glo, ghi);
    hit_box(o, dl, glo, ghi, 1, h);
    if (h.id == 1) return false;
    if (sc().plain_arm.enabled) {
      cv::Vec3d lo, hi;
      sc().plain_arm.box_at(t, lo, hi);
      Hit ha;
      ha.t = dist - 0.001;
      hit_box(sd.cam.C_w, d, lo, hi, 1, ha);
      if (ha.id == 1) return false;
    }
    return true;
  }

  // Centreline samples every ~2 mm of arc length; visible flags for the left camera.
  void centreline(double t, std::vector<cv::Vec3d>& samples, std::vector<char>& vis,
                  StreamState& st) const {
    compute_stream(t, st);
    samples.clear();
    vis.clear();
    const double step = 0.002;
    for (size_t i = 0; i < st.pts.size();) {
      size_t j = i + 1;
      while (j < st.pts.size() && !st.pts[j].run_start) ++j;
      // run [i, j)
      samples.push_back(st.pts[i].p);
      double carry = 0;
      for (size_t k = i + 1; k < j; ++k) {
        const cv::Vec3d a = st.pts[k - 1].p, b = st.pts[k].p;
        const double len = cv::norm(b - a);
        double pos = step - carry;
        while (pos <= len) {
          samples.push_back(a + (b - a) * (pos / len));
          pos += step;
        }
        carry = len - (pos - step);
      }
      i = j;
    }
    for (const auto& p : samples) vis.push_back(visible_left(p, t) ? 1 : 0);
  }
};

// ---------------------------------------------------------------------------------------------

void PlainArm::box_at(double t_s, cv::Vec3d& lo, cv::Vec3d& hi) const {
  const cv::Vec3d c = centre_m + sway_m * std::sin(2 * kPi * sway_hz * t_s);
  lo = c - half_size_m;
  hi = c + half_size_m;
}

void PlainArm::swept_box(double margin_m, cv::Vec3d& lo, cv::Vec3d& hi) const {
  for (int a = 0; a < 3; ++a) {
    const double e = half_size_m[a] + std::abs(sway_m[a]) + margin_m;
    lo[a] = centre_m[a] - e;
    hi[a] = centre_m[a] + e;
  }
}

void PouringRig::place(double distance, double azimuth_deg, double elevation_deg) {
  const double az = azimuth_deg * kPi / 180, el = elevation_deg * kPi / 180;
  camera_m = look_at_m + distance * cv::Vec3d(std::cos(el) * std::cos(az),
                                              std::cos(el) * std::sin(az), std::sin(el));
}
double PouringRig::distance_m() const { return cv::norm(camera_m - look_at_m); }
double PouringRig::azimuth_deg() const {
  const double a = std::atan2(camera_m[1] - look_at_m[1], camera_m[0] - look_at_m[0]) * 180 / kPi;
  return a < 0 ? a + 360 : a;
}
double PouringRig::elevation_deg() const {
  return std::asin((camera_m[2] - look_at_m[2]) / distance_m()) * 180 / kPi;
}

void PouringLight::aim(double azimuth_deg, double elevation_deg) {
  const double az = azimuth_deg * kPi / 180, el = elevation_deg * kPi / 180;
  direction = {std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el)};
}
double PouringLight::azimuth_deg() const {
  const double a = std::atan2(direction[1], direction[0]) * 180 / kPi;
  return a < 0 ? a + 360 : a;
}
double PouringLight::elevation_deg() const {
  return std::asin(direction[2] / cv::norm(direction)) * 180 / kPi;
}

StereoCalibration pouring_rig_calibration(const PouringRig& r) {
  StereoCalibration rig;
  // The rig: two ELP-like wide-angle cameras, 640x480, f ~ 213 px, strong barrel distortion,
  // 9.6 cm baseline, a slight relative rotation and principal-point offsets (paper §IV);
  // `r` scales the focal lengths and the baseline and places it.
  rig.image_size = cv::Size(kW, kH);
  const double f = r.focal_scale;
  rig.K1 = cv::Matx33d(212.8 * f, 0, 323.1, 0, 213.4 * f, 237.6, 0, 0, 1);
  rig.K2 = cv::Matx33d(214.9 * f, 0, 316.4, 0, 215.2 * f, 243.9, 0, 0, 1);
  rig.D1 = (cv::Mat_<double>(1, 5) << -0.262, 0.0521, 0.00091, -0.00062, 0.0);
  rig.D2 = (cv::Mat_<double>(1, 5) << -0.254, 0.0494, -0.00071, 0.00043, 0.0);
  cv::Matx31d rv(0.0061, -0.0112, 0.0043);  // ~0.75 deg
  cv::Mat Rm;
  cv::Rodrigues(cv::Mat(rv), Rm);
  rig.R = cv::Matx33d(Rm);
  rig.T = cv::Vec3d(-0.0958, 0.0007, -0.0011) * (r.baseline_m / 0.0958);
  rig.model = LensModel::kPinhole;
  // Left camera beside the pour, looking at it slightly from above (Baxter wrist camera).
  const cv::Vec3d C = r.camera_m, target = r.look_at_m;
  const cv::Vec3d zc = cv::normalize(target - C);
  cv::Vec3d xc = cv::normalize(zc.cross(cv::Vec3d(0, 0, 1)));
  cv::Vec3d yc = zc.cross(xc);
  if (r.roll_deg != 0) {
    const double a = r.roll_deg * kPi / 180;
    const cv::Vec3d x2 = std::cos(a) * xc + std::sin(a) * yc,
                    y2 = -std::sin(a) * xc + std::cos(a) * yc;
    xc = x2;
    yc = y2;
  }
  rig.T_world_camera = cv::Matx44d(xc[0], yc[0], zc[0], C[0], xc[1], yc[1], zc[1], C[1], xc[2],
                                   yc[2], zc[2], C[2], 0, 0, 0, 1);
  return rig;
}

PouringScene::PouringScene(const PouringScenario& s, uint64_t seed, int64_t right_offset_ns)
    : scenario_(s), seed_(seed), calib_(pouring_rig_calibration(s.rig)) {
  if (!(scenario_.duration_s > 0)) throw InputError("scenario " + s.name, "duration must be > 0");
  std::mt19937_64 rng(seed ^ 0xc0ffee1234ULL);
  const int64_t period = static_cast<int64_t>(std::llround(1e9 / fps()));
  right_offset_ns_ = static_cast<int64_t>(std::uniform_real_distribution<double>(0.05, 0.95)(rng) *
                                          static_cast<double>(period));
  if (right_offset_ns >= 0) {
    if (right_offset_ns >= period)
      throw InputError("scenario " + s.name, "the right camera's offset must be below one frame");
    right_offset_ns_ = right_offset_ns;
  }
  impl_ = std::make_unique<Impl>(*this);
  impl_->build();
}

PouringScene::~PouringScene() = default;

int64_t PouringScene::frame_count() const {
  return static_cast<int64_t>(std::floor(scenario_.duration_s * fps()));
}

int64_t PouringScene::capture_time_ns(Side side, int64_t frame) const {
  const double period = 1e9 / fps();
  const uint64_t h =
      hash3(seed_, 0x7137 + static_cast<uint64_t>(side), static_cast<uint64_t>(frame));
  // ~0.5 ms jitter, bounded well below half a frame so each camera's clock stays monotonic.
  const double jitter = std::clamp(0.5e6 * gauss(h), -2.0e6, 2.0e6);
  int64_t t =
      kT0Ns + static_cast<int64_t>(std::llround(static_cast<double>(frame) * period + jitter));
  if (side == Side::kRight) t += right_offset_ns_;
  return t;
}

void PouringScene::render(Side side, int64_t frame, cv::Mat& gray_out) {
  impl_->render(side, frame, gray_out, true);
}
void PouringScene::render(Side side, int64_t frame, cv::Mat& gray_out, bool draw_stream) {
  impl_->render(side, frame, gray_out, draw_stream);
}

TruthRow PouringScene::truth(int64_t frame) const {
  TruthRow row;
  row.index = frame;
  row.t_ns = capture_time_ns(Side::kLeft, frame);
  const double t = impl_->scene_time(row.t_ns);
  std::vector<cv::Vec3d> samples;
  std::vector<char> vis;
  Impl::StreamState st;
  impl_->centreline(t, samples, vis, st);
  int n_vis = 0;
  cv::Vec3d band(0, 0, 0), all(0, 0, 0);
  int n_band = 0;
  const double zmin = layout_.receiver_centre_m[2] + layout_.avg_z_min_m;
  const double zmax = layout_.receiver_centre_m[2] + layout_.avg_z_max_m;
  for (size_t i = 0; i < samples.size(); ++i) {
    if (vis[i]) {
      ++n_vis;
      all += samples[i];
    }
    if (samples[i][2] >= zmin && samples[i][2] <= zmax) {
      band += samples[i];
      ++n_band;
    }
  }
  row.n_visible = n_vis;
  row.flow = n_vis >= 3;
  if (row.flow) row.avg = n_band > 0 ? band * (1.0 / n_band) : all * (1.0 / n_vis);
  return row;
}

void PouringScene::truth_points(int64_t frame, std::vector<cv::Point3f>& out) const {
  out.clear();
  const double t = impl_->scene_time(capture_time_ns(Side::kLeft, frame));
  std::vector<cv::Vec3d> samples;
  std::vector<char> vis;
  Impl::StreamState st;
  impl_->centreline(t, samples, vis, st);
  for (size_t i = 0; i < samples.size(); ++i)
    if (vis[i]) out.emplace_back(cv::Vec3f(samples[i]));
  for (size_t i = 0; i < st.particles.size(); i += 3)
    if (impl_->visible_left(st.particles[i].p, t)) out.emplace_back(cv::Vec3f(st.particles[i].p));
}

cv::Vec3d PouringScene::opening_centre(double t_s) const { return impl_->opening_centre(t_s); }
cv::Vec3d PouringScene::spout(double t_s) const { return impl_->spout(t_s); }
cv::Vec3d PouringScene::opening_normal(double t_s) const { return impl_->normal(t_s); }
cv::Vec3d PouringScene::pour_direction(double t_s) const {
  const double tau = std::sqrt(2 * 0.10 / kG);
  const cv::Vec3d p10 =
      spout(t_s) + scenario_.exit_speed_mps * tau * impl_->pour_dir() + cv::Vec3d(0, 0, -0.10);
  return cv::normalize(p10 - opening_centre(t_s));
}

cv::Vec3d PouringScene::planned_exit_velocity() const { return impl_->exit_velocity(); }

TruthDynamicsRow PouringScene::truth_dynamics(int64_t frame) const {
  TruthDynamicsRow row;
  row.index = frame;
  row.t_ns = capture_time_ns(Side::kLeft, frame);
  const double t = impl_->scene_time(row.t_ns);
  const Impl::Emission e = impl_->emission(t);
  if (!e.on) return row;
  row.stream = true;
  row.exit_point = e.S;
  row.exit_velocity = e.v0;
  const double z_rim = layout_.receiver_centre_m[2] + layout_.rim_height_m;
  const double tau = Impl::fall_time(e.S[2], e.v0[2], z_rim);
  row.landing_point = Impl::ballistic(e, tau);
  const double v = cv::norm(e.v0 + cv::Vec3d(0, 0, -kG * tau));
  row.rim_speed_mps = v;
  const double r = Impl::stream_radius(e.r_m, v);
  row.rate_m3ps = kPi * r * r * v;
  // Where the stream crosses the rim plane now: the parcel whose fall reaches it at t (the
  // first such emission back in time, to 0.1 ms).
  double prev_gap = 0;
  for (int k = 1; k * 1e-4 <= kMaxFlight; ++k) {
    const double te = t - k * 1e-4;
    const Impl::Emission ek = impl_->emission(te);
    if (!ek.on) break;
    const double gap = (t - te) - Impl::fall_time(ek.S[2], ek.v0[2], z_rim);
    if (gap >= 0 && prev_gap < 0) {
      row.crossing = true;
      row.crossing_point = Impl::ballistic(ek, t - te);
      row.crossing_point[2] = z_rim;
      break;
    }
    prev_gap = gap;
  }
  return row;
}

cv::Vec3d PouringScene::predicted_landing(double t_s) const {
  const cv::Vec3d S = spout(t_s), v = planned_exit_velocity();
  const double z_rim = layout_.receiver_centre_m[2] + layout_.rim_height_m;
  const double tau = Impl::fall_time(S[2], v[2], z_rim);
  return S + v * tau + cv::Vec3d(0, 0, -0.5 * kG * tau * tau);
}

namespace {
// Largest angle (deg) between `axis` and the direction from `apex` to the planner's predicted
// arc (leaving S with velocity v), over the arc from `below_spout_m` under the spout down to
// the plane z = z_end.
double arc_angle_deg(const cv::Vec3d& apex, const cv::Vec3d& axis, const cv::Vec3d& S,
                     const cv::Vec3d& v, double below_spout_m, double z_end) {
  double worst = 0;
  const cv::Vec3d a = cv::normalize(axis);
  for (double tau = 0;; tau += 0.002) {
    const cv::Vec3d p = S + v * tau + cv::Vec3d(0, 0, -0.5 * kG * tau * tau);
    if (p[2] < z_end || tau > 2.0) break;
    if (p[2] > S[2] - below_spout_m) continue;
    const cv::Vec3d d = p - apex;
    const double n = cv::norm(d);
    if (n < 1e-9) continue;
    worst = std::max(worst, std::acos(std::clamp(d.dot(a) / n, -1.0, 1.0)) * 180.0 / kPi);
  }
  return worst;
}
}  // namespace

// What the planner adds to the predicted arc's angle: the hand moves the spout by up to ~1 cm
// between two requests (100 ms apart) and bends the stream, which the prediction leaves out.
constexpr double kArcMarginDeg = 8.0;
constexpr double kSpoutTravelM = 0.01;

Roi PouringScene::planner_roi(double t, PlannerProtocol protocol) const {
  Roi roi;
  roi.apply = RoiApply::kBoth;
  const cv::Vec3d S = spout(t), v = planned_exit_velocity();
  const double z_rim = layout_.receiver_centre_m[2] + layout_.rim_height_m;
  if (protocol == PlannerProtocol::kPaper) {
    RoiCone up;  // ROI-1: upright, on the image planes (paper: 15° half angle)
    up.apex = opening_centre(t);
    up.axis = {0, 0, -1};
    // Widened, as a planner that knows the exit speed would, to hold the predicted arc from
    // 2 cm below the spout to the rim plane, with kArcMarginDeg to spare.
    up.half_angle_deg = std::min(
        60.0, std::max(15.0, arc_angle_deg(up.apex, up.axis, S, v, 0.02, z_rim) + kArcMarginDeg));
    up.length_m = 0.30;
    up.apply = RoiApply::kImage;
    RoiCone along = up;  // ROI-2: along the pouring direction, 60 deg, on the 3D points
    along.axis = pour_direction(t);
    along.half_angle_deg = 30;
    along.length_m = 0.35;
    along.apply = RoiApply::kPoints;
    roi.cones = {up, along};
  } else {
    RoiCone chord;
    chord.apex = S;
    const cv::Vec3d L = predicted_landing(t);
    chord.axis = cv::normalize(L - S);
    // The arc bows out of its chord most near the spout; from 2 cm below it to the rim plane,
    // with kArcMarginDeg to spare, and never narrower than 20°.
    chord.half_angle_deg = std::min(
        60.0, std::max(20.0, arc_angle_deg(S, chord.axis, S, v, 0.02, z_rim) + kArcMarginDeg));
    // The apex sits upstream of the spout so that the cone is kSpoutTravelM wide there: the
    // hand moves the spout (<= ~10 cm/s) by up to that much before the next request.
    const double back = kSpoutTravelM / std::tan(chord.half_angle_deg * kPi / 180);
    chord.apex = S - back * chord.axis;
    // On through the rim plane to the liquid or the tray floor below it.
    chord.length_m = back + 1.5 * cv::norm(L - S);
    chord.apply = RoiApply::kBoth;
    roi.cones = {chord};
  }
  return roi;
}

SourceContainerModel PouringScene::container_model() const {
  const SourceContainer& C = scenario_.container;
  SourceContainerModel m;
  if (C.shape == SourceContainer::Shape::kBox) {
    m.shape = SourceContainerModel::Shape::kBox;
    m.box_min = {-C.radius_m, -C.radius_m, -C.height_m};
    m.box_max = {C.radius_m, C.radius_m, 0.0};
  } else {  // a cylinder, or the cylinder around a bottle's body and neck
    m.shape = SourceContainerModel::Shape::kCylinder;
    m.radius_m = C.radius_m;
    m.z_min_m = -C.height_m;
    m.z_max_m = 0.0;
  }
  // The spout is fixed on the container: where it is at t = 0, in the container frame.
  const cv::Matx44d T = container_pose(0.0);
  const cv::Matx33d R(T(0, 0), T(0, 1), T(0, 2), T(1, 0), T(1, 1), T(1, 2), T(2, 0), T(2, 1),
                      T(2, 2));
  m.spout = R.t() * (spout(0.0) - cv::Vec3d(T(0, 3), T(1, 3), T(2, 3)));
  // The planned exit velocity, in the container frame of the first pour's middle (the tilt
  // while pouring): the keep tube then follows the stream's start below the lip.
  const auto& pours = scenario_.pour_intervals_s;
  const double t_pour = pours.empty() ? 0.0 : 0.5 * (pours.front()[0] + pours.front()[1]);
  m.exit_velocity = rotation_of(container_pose(t_pour)).t() * planned_exit_velocity();
  return m;
}

cv::Matx44d PouringScene::container_pose(double t_s) const {
  const cv::Matx33d R = impl_->container_R(t_s);
  const cv::Vec3d o = impl_->opening_centre(t_s);
  return {R(0, 0), R(0, 1), R(0, 2), o[0], R(1, 0), R(1, 1), R(1, 2), o[1],
          R(2, 0), R(2, 1), R(2, 2), o[2], 0,       0,       0,       1};
}

namespace {
// The container protocol's additions: the container at the start and its pose every 10 ms
// (a robot reports its gripper's pose far more often than a planner resends its ROI).
void append_container_requests(const PouringScene& scene, int64_t t0_ns, int64_t end_ns,
                               std::vector<ControlEntry>& out) {
  ControlEntry set;
  set.t_ns = t0_ns;
  set.kind = ControlEntry::Kind::kSetSourceContainer;
  set.container = scene.container_model();
  out.push_back(set);
  for (int64_t t_ns = t0_ns; t_ns <= end_ns + 10'000'000; t_ns += 10'000'000) {
    ControlEntry e;
    e.t_ns = t_ns;
    e.kind = ControlEntry::Kind::kSetContainerPose;
    e.T_world_container = scene.container_pose(static_cast<double>(t_ns - t0_ns) * 1e-9);
    out.push_back(e);
  }
  std::stable_sort(out.begin(), out.end(),
                   [](const ControlEntry& a, const ControlEntry& b) { return a.t_ns < b.t_ns; });
}
}  // namespace

std::vector<ControlEntry> PouringScene::planner_requests(PlannerProtocol protocol) const {
  std::vector<ControlEntry> out;
  ControlEntry pose;
  pose.t_ns = kT0Ns;
  pose.kind = ControlEntry::Kind::kSetCameraPose;
  pose.T_world_camera = calib_.T_world_camera;
  out.push_back(pose);
  const int64_t step_ns = 100'000'000;
  const int64_t end_ns = capture_time_ns(Side::kLeft, std::max<int64_t>(frame_count() - 1, 0));
  for (int64_t t_ns = kT0Ns; t_ns <= end_ns; t_ns += step_ns) {
    const double t = static_cast<double>(t_ns - kT0Ns) * 1e-9;
    ControlEntry e;
    e.t_ns = t_ns;
    e.kind = ControlEntry::Kind::kSetRoi;
    e.roi = planner_roi(t, protocol);
    e.roi.version = static_cast<uint64_t>(out.size());
    out.push_back(e);
  }
  if (protocol == PlannerProtocol::kContainer) append_container_requests(*this, kT0Ns, end_ns, out);
  return out;
}

}  // namespace stereoflow
