#include "daemon/core/stream_model.hpp"

#include <algorithm>
#include <cmath>

namespace stereoflow {

const char* to_string(StreamFitStatus s) {
  switch (s) {
    case StreamFitStatus::kNoPoints:
      return "no_points";
    case StreamFitStatus::kTooShort:
      return "too_short";
    case StreamFitStatus::kNotBallistic:
      return "not_ballistic";
    case StreamFitStatus::kBallistic:
      return "ballistic";
    case StreamFitStatus::kVertical:
      return "vertical";
  }
  return "?";
}

StreamPlane opening_plane(const OpeningFit& fit) { return {fit.centre_m, fit.axis}; }

cv::Vec3d StreamFit::point_at(double d) const {
  return origin + d * direction + cv::Vec3d(0, 0, c0 + c1 * d + c2 * d * d);
}

cv::Vec3d StreamFit::velocity_at(double d) const {
  return horizontal_speed_mps * (direction + cv::Vec3d(0, 0, c1 + 2 * c2 * d));
}

namespace {

// Deterministic xorshift64*: the same points give the same fit.
struct Rng {
  uint64_t s = 0x9e3779b97f4a7c15ull;
  uint64_t next() {
    s ^= s >> 12;
    s ^= s << 25;
    s ^= s >> 27;
    return s * 0x2545f4914f6cdd1dull;
  }
  int below(int n) { return static_cast<int>(next() % static_cast<uint64_t>(n)); }
};

// q-quantile of v[0, n) (reorders v).
double quantile(std::vector<double>& v, int n, double q) {
  const int k = std::clamp(static_cast<int>(q * (n - 1) + 0.5), 0, n - 1);
  std::nth_element(v.begin(), v.begin() + k, v.begin() + n);
  return v[static_cast<size_t>(k)];
}

struct Curve {
  double ox = 0, oy = 0, hx = 1, hy = 0, c0 = 0, c1 = 0, c2 = 0;
  double d(const cv::Vec3d& p) const { return hx * (p[0] - ox) + hy * (p[1] - oy); }
  double e(const cv::Vec3d& p) const { return -hy * (p[0] - ox) + hx * (p[1] - oy); }
  double z(double dd) const { return c0 + c1 * dd + c2 * dd * dd; }
  double slope(double dd) const { return c1 + 2 * c2 * dd; }
  // Squared distance to the curve: lateral offset, and the vertical residual scaled to the
  // normal of the (d, z) parabola (first order).
  double dist2(const cv::Vec3d& p) const {
    const double dd = d(p), ee = e(p), r = p[2] - z(dd), s = slope(dd);
    return ee * ee + r * r / (1 + s * s);
  }
  // The same with the offset's component along the viewing ray u shrunk: |o|^2 - q (o.u)^2,
  // q = 1 - (lateral / range error)^2 (0: isotropic). See range_shrink().
  double dist2(const cv::Vec3d& p, const cv::Vec3d& u, double q) const {
    const double dd = d(p), ee = e(p), r = p[2] - z(dd), s = slope(dd);
    const double k = 1 / std::sqrt(1 + s * s), n = r * k;
    // o = ee * (-hy, hx, 0) + n * (-s hx, -s hy, 1) k
    const double ou = ee * (-hy * u[0] + hx * u[1]) + n * k * (-s * (hx * u[0] + hy * u[1]) + u[2]);
    return ee * ee + n * n - q * ou * ou;
  }
};

double tukey(double dist2, double c2) {
  const double u = dist2 / c2;
  return u < 1 ? (1 - u) * (1 - u) : 0.0;
}

// Where the line A + t a (t >= 0) first meets the curve in the curve's (d, z) plane, at or
// below A: c2 d(t)^2 + c1 d(t) + c0 - z(t) = 0 with d(t) = dA + ah t, z(t) = Az + az t. An A on
// or below the curve is the meeting point itself (t = 0). False when the line passes above.
bool line_meets_curve(const Curve& c, const cv::Vec3d& A, const cv::Vec3d& a, double& t) {
  const double dA = c.d(A), ah = c.hx * a[0] + c.hy * a[1];
  const double qa = c.c2 * ah * ah, qb = 2 * c.c2 * dA * ah + c.c1 * ah - a[2], qc = c.z(dA) - A[2];
  t = 0;
  if (qc >= 0) return true;
  if (std::abs(qa) > 1e-12) {
    const double disc = qb * qb - 4 * qa * qc;
    if (disc < 0) return false;
    const double r1 = (-qb - std::sqrt(disc)) / (2 * qa), r2 = (-qb + std::sqrt(disc)) / (2 * qa);
    t = std::min(r1, r2) >= 0 ? std::min(r1, r2) : std::max(r1, r2);
  } else if (std::abs(qb) > 1e-12) {
    t = -qc / qb;
  } else {
    return false;
  }
  return t >= 0;
}

}  // namespace

// Each band keeps the share an even stride over the points in height order would give it.
void thin_by_height(const std::vector<cv::Point3f>& in, size_t cap, std::vector<cv::Point3f>& out) {
  const size_t n = in.size();
  if (n <= cap) {
    out.insert(out.end(), in.begin(), in.end());
    return;
  }
  constexpr int kBands = 64;
  float z_lo = in[0].z, z_hi = in[0].z;
  for (const cv::Point3f& p : in) {
    z_lo = std::min(z_lo, p.z);
    z_hi = std::max(z_hi, p.z);
  }
  const double scale = z_hi > z_lo ? kBands / (static_cast<double>(z_hi) - z_lo) : 0.0;
  auto band = [&](float z) {
    const double t = (z - z_lo) * scale;
    return t > 0 ? std::min(kBands - 1, static_cast<int>(t)) : 0;
  };
  std::array<size_t, kBands> count{}, quota{}, seen{};
  for (const cv::Point3f& p : in) ++count[static_cast<size_t>(band(p.z))];
  // Band b holds height ranks [r, r + count); the stride's picks floor(i n / cap) among them
  // number ceil((r + count) cap / n) - ceil(r cap / n).
  size_t r = 0;
  for (size_t b = 0; b < kBands; ++b) {
    quota[b] = ((r + count[b]) * cap + n - 1) / n - (r * cap + n - 1) / n;
    r += count[b];
  }
  for (const cv::Point3f& p : in) {
    const size_t b = static_cast<size_t>(band(p.z)), j = seen[b]++;
    if ((j + 1) * quota[b] / count[b] > j * quota[b] / count[b]) out.push_back(p);
  }
}

StreamModel::StreamModel() : StreamModel(Params{}) {}

StreamModel::StreamModel(const Params& p) { set_params(p); }

void StreamModel::set_params(const Params& p) {
  const bool same_size = !slots_.empty() && p.history_updates == params_.history_updates &&
                         p.max_fit_points == params_.max_fit_points &&
                         p.ransac_points == params_.ransac_points;
  params_ = p;
  params_.history_updates = std::max(0, p.history_updates);
  params_.max_fit_points = std::max(params_.history_updates + 1, p.max_fit_points);
  params_.ransac_points = std::max(3, p.ransac_points);
  if (same_size) return;  // the history stays
  const int slots = params_.history_updates + 1;
  slots_.assign(static_cast<size_t>(slots), {});
  for (auto& s : slots_) s.reserve(static_cast<size_t>(points_per_update()));
  slot_t_.assign(static_cast<size_t>(slots), 0);
  const size_t n = static_cast<size_t>(slots) * static_cast<size_t>(points_per_update());
  pts_.reserve(n);
  w_.resize(n);
  ray_.resize(n);
  shrink_.resize(n);
  tmp_.resize(n);
  d2_.resize(n);
  subset_.resize(static_cast<size_t>(params_.ransac_points));
  reset();
}

int StreamModel::points_per_update() const {
  return params_.max_fit_points / (params_.history_updates + 1);
}

void StreamModel::reset() {
  for (auto& s : slots_) s.clear();
  next_slot_ = 0;
  motion_n_ = 0;
}

bool StreamModel::track_exit(const cv::Vec3d& exit, cv::Vec3d& velocity) {
  velocity = {0, 0, 0};
  motion_[static_cast<size_t>(motion_next_)] = {t_ns_, exit[0], exit[1]};
  motion_next_ = (motion_next_ + 1) % kMotion;
  motion_n_ = std::min(motion_n_ + 1, kMotion);
  const double window_s = has_exit_ ? params_.spout_motion_window_s : params_.exit_motion_window_s;
  if (window_s <= 0) return false;
  // Least-squares line through the recent exits' horizontal positions over time.
  const int64_t window_ns = static_cast<int64_t>(window_s * 1e9);
  double st = 0, sx = 0, sy = 0, stt = 0, stx = 0, sty = 0, t_min = 0, t_max = 0;
  int n = 0;
  for (int k = 0; k < motion_n_; ++k) {
    const ExitSample& e = motion_[static_cast<size_t>(k)];
    if (t_ns_ - e.t_ns > window_ns || e.t_ns > t_ns_) continue;
    const double t = (e.t_ns - t_ns_) * 1e-9;
    st += t;
    sx += e.x;
    sy += e.y;
    stt += t * t;
    stx += t * e.x;
    sty += t * e.y;
    t_min = n == 0 ? t : std::min(t_min, t);
    t_max = n == 0 ? t : std::max(t_max, t);
    ++n;
  }
  if (n < 3 || t_max - t_min < params_.exit_motion_min_span_s) return false;
  const double den = n * stt - st * st;
  if (den <= 0) return false;
  velocity = {(n * stx - st * sx) / den, (n * sty - st * sy) / den, 0};
  return true;
}

bool StreamModel::landing_plane(StreamPlane& p) const {
  if (has_plane_) {
    p = plane_;
  } else if (std::isfinite(params_.landing_z_m)) {
    p.point = {0, 0, params_.landing_z_m};
    p.normal = {0, 0, 1};
  } else {
    return false;
  }
  if (p.normal[2] < 0) p.normal = -p.normal;  // "above" is the side the stream comes from
  return p.normal[2] > 1e-6;
}

void StreamModel::update(const std::vector<cv::Point3f>& points, int64_t t_ns, StreamFit& out) {
  t_ns_ = t_ns;
  const size_t cap = static_cast<size_t>(points_per_update());
  // A time going backwards (a replay loop) starts over.
  for (size_t k = 0; k < slots_.size(); ++k)
    if (!slots_[k].empty() && slot_t_[k] > t_ns) reset();
  std::vector<cv::Point3f>& slot = slots_[static_cast<size_t>(next_slot_)];
  slot.clear();
  thin_by_height(points, cap, slot);
  slot_t_[static_cast<size_t>(next_slot_)] = t_ns;
  next_slot_ = (next_slot_ + 1) % static_cast<int>(slots_.size());

  pts_.clear();
  const int64_t max_age_ns = static_cast<int64_t>(params_.history_max_age_s * 1e9);
  for (size_t k = 0; k < slots_.size(); ++k) {
    if (slots_[k].empty() || t_ns - slot_t_[k] > max_age_ns) continue;
    for (const cv::Point3f& p : slots_[k]) pts_.emplace_back(p.x, p.y, p.z);
  }
  // Each point's viewing ray and how much less its range is known than its position across
  // the ray: stereo's range error over its lateral one is about range / baseline.
  for (size_t i = 0; i < pts_.size(); ++i) {
    const cv::Vec3d r = pts_[i] - view_;
    const double len2 = r.dot(r);
    const bool aniso = has_view_ && len2 > baseline_ * baseline_;
    ray_[i] = aniso ? r / std::sqrt(len2) : cv::Vec3d(0, 0, 0);
    shrink_[i] = aniso ? 1 - baseline_ * baseline_ / len2 : 0.0;
  }
  fit(out);
}

void StreamModel::fit(StreamFit& out) {
  out = StreamFit{};
  const int n = static_cast<int>(pts_.size());
  out.n_points = n;
  if (n == 0) return;
  const double g = params_.gravity_mps2;
  const double tau = params_.inlier_distance_m, tau2 = tau * tau;
  for (int i = 0; i < n; ++i) tmp_[static_cast<size_t>(i)] = pts_[static_cast<size_t>(i)][2];
  const double z_lo = quantile(tmp_, n, 0.02), z_hi = quantile(tmp_, n, 0.98);
  out.height_span_m = z_hi - z_lo;
  out.status = StreamFitStatus::kTooShort;
  if (n < params_.min_points || out.height_span_m < params_.min_height_span_m) return;

  // RANSAC on an even subset, sorted from the top down.
  const int m = std::min(n, params_.ransac_points);
  for (int i = 0; i < m; ++i)
    subset_[static_cast<size_t>(i)] = static_cast<int>(static_cast<int64_t>(i) * n / m);
  std::sort(subset_.begin(), subset_.begin() + m, [&](int a, int b) {
    return pts_[static_cast<size_t>(a)][2] > pts_[static_cast<size_t>(b)][2];
  });
  auto sub = [&](int k) -> const cv::Vec3d& {
    return pts_[static_cast<size_t>(subset_[static_cast<size_t>(k)])];
  };
  auto ray = [&](int i) -> const cv::Vec3d& { return ray_[static_cast<size_t>(i)]; };
  auto shrink = [&](int i) { return shrink_[static_cast<size_t>(i)]; };
  // The vertical line through the median xy.
  for (int k = 0; k < m; ++k) tmp_[static_cast<size_t>(k)] = sub(k)[0];
  const double mx = quantile(tmp_, m, 0.5);
  for (int k = 0; k < m; ++k) tmp_[static_cast<size_t>(k)] = sub(k)[1];
  const double my = quantile(tmp_, m, 0.5);
  double cost_vertical = 0;
  for (int k = 0; k < m; ++k) {
    const int i = subset_[static_cast<size_t>(k)];
    const double dx = sub(k)[0] - mx, dy = sub(k)[1] - my, du = dx * ray(i)[0] + dy * ray(i)[1];
    cost_vertical += std::min(dx * dx + dy * dy - shrink(i) * du * du, tau2);
  }
  Curve best;
  double cost_best = INFINITY;
  Rng rng;
  const int third = std::max(1, m / 3);
  for (int it = 0; it < params_.ransac_iterations && m >= 3; ++it) {
    const cv::Vec3d& a = sub(rng.below(third));
    const cv::Vec3d& b = sub(third + rng.below(std::max(1, m - 2 * third)));
    const cv::Vec3d& c = sub(m - 1 - rng.below(third));
    const double hx = c[0] - a[0], hy = c[1] - a[1], L = std::hypot(hx, hy);
    if (L < 1e-3) continue;
    Curve h;
    h.ox = a[0];
    h.oy = a[1];
    h.hx = hx / L;
    h.hy = hy / L;
    const double d2 = h.d(b), d3 = L;
    if (std::abs(d2) < 1e-4 || std::abs(d3 - d2) < 1e-4) continue;
    const double s2 = (b[2] - a[2]) / d2, s3 = (c[2] - a[2]) / d3;
    h.c2 = (s3 - s2) / (d3 - d2);
    h.c1 = s2 - h.c2 * d2;
    h.c0 = a[2];
    if (!(h.c2 < 0)) continue;
    double cost = 0;
    for (int k = 0; k < m && cost < cost_best; ++k) {
      const int i = subset_[static_cast<size_t>(k)];
      cost += std::min(h.dist2(sub(k), ray(i), shrink(i)), tau2);
    }
    if (cost < cost_best) {
      cost_best = cost;
      best = h;
    }
  }

  StreamPlane plane;
  const bool have_plane = landing_plane(plane);
  const double k_plane = have_plane ? plane.normal.dot(plane.point) : 0.0;
  const double c_tukey2 = 4 * tau2;  // Tukey's cut-off at twice the inlier distance

  // --- ballistic refinement -----------------------------------------------------------------
  bool ballistic = cost_best < cost_vertical;
  Curve cv_ = best;
  double sw = 0, swdd = 0, var_e = 0;
  cv::Matx33d N = cv::Matx33d::zeros();
  double var_r = 0;
  if (ballistic) {
    // d2_ holds each point's squared distance to cv_, so that a pass computes it once: the
    // weights and moments read it, the step's acceptance test writes the new curve's.
    for (int i = 0; i < n; ++i)
      d2_[static_cast<size_t>(i)] = cv_.dist2(pts_[static_cast<size_t>(i)], ray(i), shrink(i));
    const int iterations = params_.refine_iterations + params_.odr_iterations;
    for (int iter = 0; iter < iterations && ballistic; ++iter) {
      const bool odr = iter >= params_.refine_iterations;
      // Weights, the robust cost and the weighted moments of (x, y) about the current origin.
      double sx = 0, sy = 0, sxx = 0, sxy = 0, syy = 0, cost_old = 0, swl = 0;
      sw = 0;
      for (int i = 0; i < n; ++i) {
        const cv::Vec3d& p = pts_[static_cast<size_t>(i)];
        const double q = d2_[static_cast<size_t>(i)], w = tukey(q, c_tukey2);
        const double dx = p[0] - cv_.ox, dy = p[1] - cv_.oy;
        w_[static_cast<size_t>(i)] = w;
        cost_old += std::min(q, c_tukey2);
        sw += w;
        // The line's offset across the stream is known to the point's across-ray precision.
        const double a = -cv_.hy * ray(i)[0] + cv_.hx * ray(i)[1], wl = w * (1 - shrink(i) * a * a);
        sx += wl * dx;
        sy += wl * dy;
        sxx += wl * dx * dx;
        sxy += wl * dx * dy;
        syy += wl * dy * dy;
        swl += wl;
      }
      if (sw < 3) {
        ballistic = false;
        break;
      }
      // A known exit point joins as one heavy point (a soft constraint through the spout); a
      // line the spout lies on, as its point where the current curve meets it (the line's
      // position across the stream anchors the curve's vertical plane).
      cv::Vec3d pull_at = exit_;
      bool pull = has_exit_;
      double t_line = 0;
      if (has_line_ && line_meets_curve(cv_, line_apex_, line_axis_, t_line)) {
        pull_at = line_apex_ + t_line * line_axis_;
        pull = true;
      }
      const double ws = pull ? params_.exit_point_weight * swl : 0.0;
      if (pull) {
        const double ex = pull_at[0] - cv_.ox, ey = pull_at[1] - cv_.oy;
        sx += ws * ex;
        sy += ws * ey;
        sxx += ws * ex * ex;
        sxy += ws * ex * ey;
        syy += ws * ey * ey;
      }
      const double W = swl + ws, mx_ = sx / W, my_ = sy / W;
      const double ox = cv_.ox + mx_, oy = cv_.oy + my_;
      sxx -= W * mx_ * mx_;
      sxy -= W * mx_ * my_;
      syy -= W * my_ * my_;
      const double th = 0.5 * std::atan2(2 * sxy, sxx - syy);
      double hx = std::cos(th), hy = std::sin(th);
      if (hx * cv_.hx + hy * cv_.hy < 0) {
        hx = -hx;
        hy = -hy;
      }
      // Re-express the old parabola in the new frame's d for the slopes of the weights.
      Curve nc = cv_;
      nc.ox = ox;
      nc.oy = oy;
      nc.hx = hx;
      nc.hy = hy;
      N = cv::Matx33d::zeros();
      cv::Vec3d rhs(0, 0, 0);
      double swp = 0;
      for (int i = 0; i < n; ++i) {
        const double w = w_[static_cast<size_t>(i)];
        if (w <= 0) continue;
        const cv::Vec3d& p = pts_[static_cast<size_t>(i)];
        const double di = nc.d(p), zi = p[2];
        double df = di;  // where the residual is taken
        if (odr) {
          // Gauss-Newton on the orthogonal distance in the (d, z) plane: the foot point on
          // the curve (Newton from the point's own d), the residual along the normal there.
          for (int k = 0; k < 3; ++k) {
            const double zf = nc.z(df), s = nc.slope(df);
            const double g1 = (df - di) + (zf - zi) * s, g2 = 1 + s * s + (zf - zi) * 2 * nc.c2;
            if (g2 <= 1e-9) break;
            df -= g1 / g2;
          }
        }
        // Sampson (first order) until then: the vertical residual scaled by the slope, which
        // converges from afar but flattens a tight bend.
        const double s = odr ? nc.slope(df) : cv_.slope(cv_.d(p)), nz2 = 1 / (1 + s * s);
        const double y = odr ? nc.z(df) + (zi - nc.z(df)) - s * (di - df) : zi;
        const cv::Vec3d a(1, df, df * df);
        // The residual along the curve's normal is known to the point's precision along it.
        const cv::Vec3d& u = ray(i);
        const double b = (-s * (nc.hx * u[0] + nc.hy * u[1]) + u[2]) * std::sqrt(nz2);
        const double wp = w * nz2 * (1 - shrink(i) * b * b);
        N += wp * a * a.t();
        rhs += wp * y * a;
        swp += wp;
      }
      if (pull) {
        const double dd = nc.d(pull_at), wp = params_.exit_point_weight * swp;
        const cv::Vec3d a(1, dd, dd * dd);
        N += wp * a * a.t();
        rhs += wp * pull_at[2] * a;
      }
      cv::Vec3d c;
      const bool solved = cv::solve(N, rhs, c, cv::DECOMP_CHOLESKY) && c[2] < 0;
      if (!solved && !odr) {
        ballistic = false;
        break;
      }
      if (!solved) break;
      nc.c0 = c[0];
      nc.c1 = c[1];
      nc.c2 = c[2];
      double cost_new = 0;
      for (int i = 0; i < n; ++i) {
        const double q = nc.dist2(pts_[static_cast<size_t>(i)], ray(i), shrink(i));
        d2_[static_cast<size_t>(i)] = q;
        cost_new += std::min(q, c_tukey2);
      }
      // An orthogonal step is kept only while it lowers the robust cost (d2_ is not used
      // after the loop: the final pass recomputes it).
      if (odr && cost_new >= cost_old) break;
      cv_ = nc;
    }
  }
  double d_hi = 0;
  if (ballistic) {
    // Final weights, inliers, spreads and the covariance of (c0, c1, c2).
    int ni = 0;
    double ss = 0, swr = 0;
    sw = swdd = var_e = 0;
    N = cv::Matx33d::zeros();
    for (int i = 0; i < n; ++i) {
      const cv::Vec3d& p = pts_[static_cast<size_t>(i)];
      const double dd = cv_.d(p), ee = cv_.e(p), r = p[2] - cv_.z(dd), s = cv_.slope(dd);
      const double q = cv_.dist2(p, ray(i), shrink(i));
      d2_[static_cast<size_t>(i)] = q;  // unchanged by the flip of the direction below
      const cv::Vec3d& u = ray(i);
      const double b = (-s * (cv_.hx * u[0] + cv_.hy * u[1]) + u[2]) / std::sqrt(1 + s * s);
      const double w = tukey(q, c_tukey2), wp = w / (1 + s * s) * (1 - shrink(i) * b * b);
      sw += w;
      swdd += w * dd * dd;
      var_e += w * ee * ee;
      swr += wp * r * r;
      const cv::Vec3d a(1, dd, dd * dd);
      N += wp * a * a.t();
      if (q < tau2) {
        tmp_[static_cast<size_t>(ni)] = dd;
        ss += q;
        ++ni;
      }
    }
    var_e /= std::max(1.0, sw - 2);
    var_r = swr / std::max(1.0, sw - 3);
    out.n_inliers = ni;
    out.residual_rms_m = ni > 0 ? std::sqrt(ss / ni) : 0;
    double e_lo = 0, e_hi = 0;
    if (ni >= 3) {
      d_hi = *std::max_element(tmp_.begin(), tmp_.begin() + ni);
      const double q_lo = quantile(tmp_, ni, 0.02), q_hi = quantile(tmp_, ni, 0.98);
      int k = 0;
      for (int i = 0; i < n; ++i)
        if (d2_[static_cast<size_t>(i)] < tau2)
          tmp_[static_cast<size_t>(k++)] = cv_.e(pts_[static_cast<size_t>(i)]);
      e_lo = quantile(tmp_, k, 0.02);
      e_hi = quantile(tmp_, k, 0.98);
      // Travel along the stream beyond the spread across it (a vertical stream has as much of
      // one as of the other).
      if ((q_hi - q_lo) - (e_hi - e_lo) < params_.min_horizontal_travel_m) ballistic = false;
      // Parcels travel towards the lower end.
      if (ballistic && cv_.z(q_lo) < cv_.z(q_hi)) {
        cv_.hx = -cv_.hx;
        cv_.hy = -cv_.hy;
        cv_.c1 = -cv_.c1;
        int j = 0;
        for (int i = 0; i < n; ++i)
          if (d2_[static_cast<size_t>(i)] < tau2)
            tmp_[static_cast<size_t>(j++)] = cv_.d(pts_[static_cast<size_t>(i)]);
        d_hi = *std::max_element(tmp_.begin(), tmp_.begin() + j);
        N(0, 1) = -N(0, 1);
        N(1, 0) = -N(1, 0);
        N(1, 2) = -N(1, 2);
        N(2, 1) = -N(2, 1);
      }
    } else {
      ballistic = false;
    }
  }

  if (ballistic) {
    out.inlier_share = static_cast<double>(out.n_inliers) / n;
    double z_top = 0;
    {
      int k = 0;
      for (int i = 0; i < n; ++i)
        if (d2_[static_cast<size_t>(i)] < tau2)
          tmp_[static_cast<size_t>(k++)] = pts_[static_cast<size_t>(i)][2];
      z_top = quantile(tmp_, k, 0.99);
      out.height_span_m = quantile(tmp_, k, 0.98) - quantile(tmp_, k, 0.02);
    }
    out.origin = {cv_.ox, cv_.oy, 0};
    out.direction = {cv_.hx, cv_.hy, 0};
    out.c0 = cv_.c0;
    out.c1 = cv_.c1;
    out.c2 = cv_.c2;
    if (out.height_span_m < params_.min_height_span_m) {
      out.status = StreamFitStatus::kTooShort;
      return;
    }
    if (out.inlier_share < params_.min_inlier_share) {
      out.status = StreamFitStatus::kNotBallistic;
      return;
    }
    out.status = StreamFitStatus::kBallistic;
    const double vh = std::sqrt(g / (-2 * cv_.c2));
    out.horizontal_speed_mps = vh;
    // The stream's upstream end. Points there are sparse along d (the stream is flattest
    // there, and stereo samples it per image row), so it is found by height: the top of the
    // inliers within apex_tolerance_m of the apex is the apex (a pour over a lip leaves
    // horizontally or downwards, and a smaller drop is not resolved); a lower top is a
    // point of the falling side. A known exit point (the spout) replaces it.
    const double d_apex = -cv_.c1 / (2 * cv_.c2), z_apex = cv_.z(d_apex);
    double d_e = d_apex;
    bool spout_known = has_exit_;
    cv::Vec3d spout = exit_;
    double t_line = 0;
    if (has_line_ && line_meets_curve(cv_, line_apex_, line_axis_, t_line)) {
      spout = line_apex_ + t_line * line_axis_;
      spout_known = true;
    }
    if (spout_known) {
      d_e = cv_.hx * (spout[0] - cv_.ox) + cv_.hy * (spout[1] - cv_.oy);
      out.exit_from_spout = true;
    } else if (z_apex - z_top > params_.apex_tolerance_m) {
      d_e = d_apex + std::sqrt((z_apex - z_top) / -cv_.c2);
    }
    out.exit_travel_m = d_e;
    out.end_travel_m = d_hi;
    out.exit_point = out.point_at(d_e);
    // The curve is the locus of parcels that left a moving exit: with the exit moving at u,
    // a parcel that left tau ago left from S - u tau with u added to its velocity, and the
    // locus is the parabola of the relative velocity from today's exit. So the exit's own
    // horizontal motion is added to the velocity of the parcel leaving now.
    // A known spout is tracked itself (the container's pose is exact; the stream's points lag
    // behind a moving container by the flow detection's temporal support).
    out.exit_motion_known = track_exit(spout_known ? spout : out.exit_point, out.exit_motion);
    out.exit_velocity = out.velocity_at(d_e) + out.exit_motion;
    out.exit_speed_mps = cv::norm(out.exit_velocity);
    if (!have_plane) return;
    // n . p(d) = k: A d^2 + B d + C = 0; the first crossing downstream of the exit, which lies
    // above the plane.
    const cv::Vec3d& nn = plane.normal;
    if (nn.dot(out.exit_point) - k_plane <= 0) return;
    const double A = nn[2] * cv_.c2, B = nn[0] * cv_.hx + nn[1] * cv_.hy + nn[2] * cv_.c1,
                 C = nn[0] * cv_.ox + nn[1] * cv_.oy + nn[2] * cv_.c0 - k_plane;
    const double disc = B * B - 4 * A * C;
    if (disc < 0) return;
    const double r1 = (-B + std::sqrt(disc)) / (2 * A), r2 = (-B - std::sqrt(disc)) / (2 * A);
    double dl = INFINITY;
    for (double r : {r1, r2})
      if (r >= d_e && r < dl) dl = r;
    if (!std::isfinite(dl)) return;
    out.landing_valid = true;
    out.crossing_point = out.point_at(dl);
    out.landing_speed_mps = cv::norm(out.velocity_at(dl) + out.exit_motion);
    out.fall_time_s = (dl - d_e) / vh;
    out.landing_point = out.crossing_point + out.fall_time_s * out.exit_motion;
    if (spout_known) {
      // From the spout itself with the parcel's velocity: the plane crossing of
      // S + v tau - g tau^2 / 2 z.
      const double a = -0.5 * g * nn[2], b = nn.dot(out.exit_velocity),
                   cc = nn.dot(spout) - k_plane;
      const double disc_s = b * b - 4 * a * cc;
      if (cc > 0 && disc_s >= 0) {
        const double tau_s = (-b - std::sqrt(disc_s)) / (2 * a);  // a < 0: the positive root
        if (tau_s > 0) {
          out.fall_time_s = tau_s;
          out.landing_point =
              spout + tau_s * out.exit_velocity + cv::Vec3d(0, 0, -0.5 * g * tau_s * tau_s);
          out.landing_speed_mps = cv::norm(out.exit_velocity + cv::Vec3d(0, 0, -g * tau_s));
        }
      }
    }
    out.landing_extrapolated = dl > d_hi;
    // Along the stream: d's sensitivity to the parabola's coefficients; across: the xy line's
    // offset and direction.
    cv::Matx33d Ninv;
    if (cv::invert(N, Ninv, cv::DECOMP_CHOLESKY) == 0) Ninv = cv::Matx33d::zeros();
    const double Fp = 2 * A * dl + B;
    const cv::Vec3d J = (-nn[2] / Fp) * cv::Vec3d(1, dl, dl * dl);
    const double var_d = var_r * (J.t() * Ninv * J)(0);
    const double var_lat = var_e * (1.0 / std::max(sw, 1.0) + dl * dl / std::max(swdd, 1e-12));
    out.landing_sigma_m = std::sqrt(std::max(0.0, var_d) + var_lat);
    return;
  }

  // --- vertical line ------------------------------------------------------------------------
  double ox = mx, oy = my;
  auto hdist2 = [&](int i, double dx, double dy) {
    const double du = dx * ray(i)[0] + dy * ray(i)[1];
    return dx * dx + dy * dy - shrink(i) * du * du;
  };
  for (int iter = 0; iter < params_.refine_iterations; ++iter) {
    double sx = 0, sy = 0;
    sw = 0;
    for (int i = 0; i < n; ++i) {
      const cv::Vec3d& p = pts_[static_cast<size_t>(i)];
      const double dx = p[0] - ox, dy = p[1] - oy, w = tukey(hdist2(i, dx, dy), c_tukey2);
      sw += w;
      sx += w * p[0];
      sy += w * p[1];
    }
    if (sw <= 0) break;
    ox = sx / sw;
    oy = sy / sw;
  }
  int ni = 0;
  double ss = 0, se = 0;
  sw = 0;
  for (int i = 0; i < n; ++i) {
    const cv::Vec3d& p = pts_[static_cast<size_t>(i)];
    const double dx = p[0] - ox, dy = p[1] - oy, q = hdist2(i, dx, dy);
    const double w = tukey(q, c_tukey2);
    sw += w;
    se += w * q;
    if (q < tau2) {
      tmp_[static_cast<size_t>(ni++)] = p[2];
      ss += q;
    }
  }
  out.n_inliers = ni;
  out.inlier_share = static_cast<double>(ni) / n;
  out.residual_rms_m = ni > 0 ? std::sqrt(ss / ni) : 0;
  out.origin = {ox, oy, 0};
  if (ni < 3) {
    out.status = StreamFitStatus::kNotBallistic;
    return;
  }
  const double zi_lo = quantile(tmp_, ni, 0.02), zi_hi = quantile(tmp_, ni, 0.98);
  out.height_span_m = zi_hi - zi_lo;
  if (out.inlier_share < params_.min_inlier_share ||
      out.height_span_m < params_.min_height_span_m) {
    out.status = StreamFitStatus::kNotBallistic;
    return;
  }
  out.status = StreamFitStatus::kVertical;
  const double z_exit = has_exit_ ? exit_[2] : zi_hi;
  out.exit_from_spout = has_exit_;
  out.exit_point = {ox, oy, z_exit};
  if (!have_plane) return;
  const cv::Vec3d& nn = plane.normal;
  const double z = (k_plane - nn[0] * ox - nn[1] * oy) / nn[2];
  if (!(z < z_exit)) return;
  out.landing_valid = true;
  out.landing_point = {ox, oy, z};
  out.crossing_point = out.landing_point;
  out.landing_extrapolated = z < zi_lo;
  // The mean's error, per axis (2 of the distance's mean square each).
  out.landing_sigma_m = std::sqrt(se / std::max(1.0, sw - 2) / std::max(1.0, sw));
}

}  // namespace stereoflow
