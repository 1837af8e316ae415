#include "daemon/core/moving_objects.hpp"

#include <algorithm>
#include <cmath>

#include <opencv2/core/utility.hpp>

#include "daemon/core/input_error.hpp"

namespace stereoflow {
namespace {

float median_of(std::vector<float>& v) {
  const size_t mid = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(mid), v.end());
  return v[mid];
}

}  // namespace

MovingObjects::MovingObjects(const DisparityGeometry& geometry, const Params& params)
    : geometry_(geometry), params_(params) {
  if (params_.cell_px < 2) throw InputError("moving_objects.cell_px", "must be >= 2");
  if (params_.sample_step_px < 1 || params_.sample_step_px > params_.cell_px)
    throw InputError("moving_objects.sample_step_px", "must be in 1..cell_px");
  if (params_.min_cells < 1) throw InputError("moving_objects.min_cells", "must be >= 1");
  if (params_.gate_sigmas <= 0.f) throw InputError("moving_objects.gate_sigmas", "must be > 0");
  if (!(params_.max_extent_m > params_.min_extent_m))
    throw InputError("moving_objects.max_extent_m", "must be > min_extent_m");
  if (params_.min_texture_snr < 0.f)
    throw InputError("moving_objects.min_texture_snr", "must be >= 0");
  if (params_.min_check_margin < 0.f || params_.min_check_margin > 1.f)
    throw InputError("moving_objects.min_check_margin", "must be in 0..1");
  if (!(params_.image_noise_sigma > 0.f))
    throw InputError("moving_objects.image_noise_sigma", "must be > 0");
  if (!(params_.grow_velocity_ratio >= 0.f))
    throw InputError("moving_objects.grow_velocity_ratio", "must be >= 0");
}

void MovingObjects::ensure_grid(cv::Size image) {
  if (image == image_) return;
  image_ = image;
  grid_ = {(image.width + params_.cell_px - 1) / params_.cell_px,
           (image.height + params_.cell_px - 1) / params_.cell_px};
  const size_t n = static_cast<size_t>(grid_.area());
  cells_.assign(n, FlowCell{});
  labels_.assign(n, -1);
  owner_.assign(n, -1);
  stack_.reserve(n);
  acc_.reserve(n);
  grown_.reserve(n);
  for (auto& stripe : scratch_)
    for (auto& s : stripe) s.reserve(static_cast<size_t>(params_.cell_px * params_.cell_px));
}

int MovingObjects::label_components(bool use_depth) {
  std::fill(labels_.begin(), labels_.end(), -1);
  int next = 0;
  const int gw = grid_.width, gh = grid_.height;
  for (int start = 0; start < gw * gh; ++start) {
    if (!cells_[start].moving || labels_[start] >= 0) continue;
    stack_.clear();
    stack_.push_back(start);
    labels_[start] = next;
    while (!stack_.empty()) {
      const int c = stack_.back();
      stack_.pop_back();
      const int cx = c % gw, cy = c / gw;
      const float z = cells_[c].position_m[2];
      for (int dy = -1; dy <= 1; ++dy) {
        for (int dx = -1; dx <= 1; ++dx) {
          const int nx = cx + dx, ny = cy + dy;
          if ((dx == 0 && dy == 0) || nx < 0 || ny < 0 || nx >= gw || ny >= gh) continue;
          const int n = ny * gw + nx;
          if (!cells_[n].moving || labels_[n] >= 0) continue;
          if (use_depth) {
            const float gap = std::max(params_.depth_gap_m, params_.depth_gap_ratio * z);
            if (std::fabs(cells_[n].position_m[2] - z) > gap) continue;
          }
          labels_[n] = next;
          stack_.push_back(n);
        }
      }
    }
    ++next;
  }
  return next;
}

float MovingObjects::texture_snr(const cv::Mat& image, int gx, int gy) const {
  const int cp = params_.cell_px;
  const int u0 = gx * cp, v0 = gy * cp;
  const int u1 = std::min(u0 + cp, image_.width), v1 = std::min(v0 + cp, image_.height);
  double sxx = 0, syy = 0, sxy = 0;
  for (int v = v0; v < v1; ++v) {
    const uint8_t* up = image.ptr<uint8_t>(std::max(v - 1, 0));
    const uint8_t* row = image.ptr<uint8_t>(v);
    const uint8_t* down = image.ptr<uint8_t>(std::min(v + 1, image_.height - 1));
    int ixx = 0, iyy = 0, ixy = 0;  // doubled central differences: exact in int
    for (int u = u0; u < u1; ++u) {
      const int gxx = row[std::min(u + 1, image_.width - 1)] - row[std::max(u - 1, 0)];
      const int gyy = down[u] - up[u];
      ixx += gxx * gxx, iyy += gyy * gyy, ixy += gxx * gyy;
    }
    sxx += ixx, syy += iyy, sxy += ixy;
  }
  const double n = 4.0 * (u1 - u0) * (v1 - v0);  // the doubled differences: 4x the squares
  const double a = sxx / n, b = syy / n, c = sxy / n;
  const double lambda_min = 0.5 * (a + b) - std::sqrt(0.25 * (a - b) * (a - b) + c * c);
  // A central difference of pure noise of sigma s has the variance s^2 / 2.
  const double noise = 0.5 * params_.image_noise_sigma * params_.image_noise_sigma;
  return static_cast<float>(std::max(0.0, lambda_min) / noise);
}

void MovingObjects::measure_cells(const DepthFlowField& field, const RelativeFlow& relative,
                                  const cv::Mat& image, int gy0, int gy1,
                                  std::vector<float> (&scratch)[6]) {
  const int cp = params_.cell_px;
  const int step = params_.sample_step_px;
  const int per_side = (cp + step - 1) / step;
  const int min_count = std::max(
      1, static_cast<int>(params_.min_cell_fill * static_cast<float>(per_side * per_side)));
  const double f = geometry_.focal_px(), fb = f * geometry_.baseline_m();
  const float dt = static_cast<float>(field.dt_s);
  const float min_speed2 = params_.min_speed_mps * params_.min_speed_mps;
  const bool gate_texture = !image.empty() && params_.min_texture_snr > 0.f;
  const bool gate_margin = !field.margin.empty() && params_.min_check_margin > 0.f;

  for (int gy = gy0; gy < gy1; ++gy) {
    for (int gx = 0; gx < grid_.width; ++gx) {
      FlowCell& cell = cells_[static_cast<size_t>(gy * grid_.width + gx)];
      cell = FlowCell{};
      for (auto& s : scratch) s.clear();
      const int u0 = gx * cp, v0 = gy * cp;
      const int u1 = std::min(u0 + cp, image_.width), v1 = std::min(v0 + cp, image_.height);
      int valid_px = 0;
      for (int v = v0; v < v1; ++v) {
        const uint8_t* ok = field.valid.ptr<uint8_t>(v);
        for (int u = u0; u < u1; ++u) valid_px += ok[u] != 0;
      }
      for (int v = v0; v < v1; v += step) {
        const uint8_t* ok = field.valid.ptr<uint8_t>(v);
        const cv::Vec3f* p = field.position_m.ptr<cv::Vec3f>(v);
        const cv::Vec3f* w = relative.velocity_mps.ptr<cv::Vec3f>(v);
        for (int u = u0; u < u1; u += step) {
          if (!ok[u]) continue;
          for (int k = 0; k < 3; ++k) {
            scratch[k].push_back(p[u][k]);
            scratch[3 + k].push_back(w[u][k]);
          }
        }
      }
      if (static_cast<int>(scratch[0].size()) < min_count) continue;
      cell.count = valid_px;
      for (int k = 0; k < 3; ++k) {
        cell.position_m[k] = median_of(scratch[k]);
        cell.velocity_mps[k] = median_of(scratch[3 + k]);
      }
      if (!relative.has_motion) continue;
      // Noise-normalised displacement: across the ray flow noise, along it disparity noise
      // (both endpoints, hence the factor 2 in the variances).
      const cv::Vec3f disp = cell.velocity_mps * dt;
      const float range = static_cast<float>(cv::norm(cell.position_m));
      if (range <= 0.f) continue;
      const cv::Vec3f ray = cell.position_m * (1.f / range);
      const float along = disp.dot(ray);
      const float perp2 = std::max(0.f, disp.dot(disp) - along * along);
      const float z = cell.position_m[2];
      const float s_perp = static_cast<float>(range / f) * params_.flow_sigma_px;
      const float s_ray = static_cast<float>(z * z / fb) * params_.disparity_sigma_px;
      cell.score =
          std::sqrt(perp2 / (2.f * s_perp * s_perp) + along * along / (2.f * s_ray * s_ray));
      cell.candidate =
          cell.score > params_.gate_sigmas && cell.velocity_mps.dot(cell.velocity_mps) > min_speed2;
      cell.moving = cell.candidate;
      // Only candidates pay for the texture measure (a few percent of the cells).
      if (cell.moving && gate_texture) {
        cell.texture_snr = texture_snr(image, gx, gy);
        cell.moving = cell.texture_snr >= params_.min_texture_snr;
      }
      if (cell.moving && gate_margin) {
        int sum = 0, n = 0;
        for (int v = v0; v < v1; v += step) {
          const uint8_t* ok = field.valid.ptr<uint8_t>(v);
          const uint8_t* m = field.margin.ptr<uint8_t>(v);
          for (int u = u0; u < u1; u += step)
            if (ok[u]) sum += m[u], ++n;
        }
        cell.check_margin = static_cast<float>(sum) / (255.f * static_cast<float>(n));
        cell.moving = cell.check_margin >= params_.min_check_margin;
      }
    }
  }
}

void MovingObjects::process(const DepthFlowField& field, const RelativeFlow& relative,
                            std::vector<MovingObject>& objects, const cv::Mat& image) {
  if (field.valid.empty() || relative.velocity_mps.size() != field.valid.size())
    throw InputError("MovingObjects::process", "depth flow and relative flow sizes differ");
  if (!field.margin.empty() &&
      (field.margin.size() != field.valid.size() || field.margin.type() != CV_8UC1))
    throw InputError("MovingObjects::process",
                     "the depth flow's margin must be CV_8UC1 of its size");
  if (!image.empty() && (image.size() != field.valid.size() || image.type() != CV_8UC1))
    throw InputError("MovingObjects::process", "image must be CV_8UC1 of the depth flow's size");
  ensure_grid(field.valid.size());
  objects.clear();
  const int cp = params_.cell_px;
  // Cells are independent: fixed bands of grid rows, one scratch per band.
  cv::parallel_for_(cv::Range(0, kStripes), [&](const cv::Range& r) {
    for (int s = r.start; s < r.end; ++s)
      measure_cells(field, relative, image, grid_.height * s / kStripes,
                    grid_.height * (s + 1) / kStripes, scratch_[s]);
  });

  const int n_labels = label_components(true);
  // One pass over the grid accumulates every group (the buffer was reserved for the grid).
  acc_.assign(static_cast<size_t>(n_labels), Group{});
  for (int c = 0; c < grid_.area(); ++c)
    if (labels_[c] >= 0) add_cell(acc_[static_cast<size_t>(labels_[c])], c, true);
  // The groups that pass the size filter own their cells; growth adds gated-out candidates.
  for (int c = 0; c < grid_.area(); ++c) {
    cells_[c].grown = false;
    owner_[c] = labels_[c] >= 0 && passes(acc_[static_cast<size_t>(labels_[c])]) ? labels_[c] : -1;
  }
  grown_.assign(static_cast<size_t>(n_labels), Group{});
  if (params_.grow_velocity_ratio > 0.f) grow_groups();
  for (int c = 0; c < grid_.area(); ++c)
    if (owner_[c] >= 0) add_cell(grown_[static_cast<size_t>(owner_[c])], c, cells_[c].moving);
  for (int label = 0; label < n_labels; ++label) {
    const Group& strong = acc_[static_cast<size_t>(label)];
    if (!passes(strong)) continue;
    // A group grown beyond a person's size keeps the cells that passed every gate.
    const Group& grown = grown_[static_cast<size_t>(label)];
    const Group& g = passes(grown) ? grown : strong;
    MovingObject o;
    o.points = g.points;
    o.cells = g.cells;
    o.centroid_m = g.psum * (1.f / static_cast<float>(g.points));
    // The velocity and the confidence are the evidence: the cells that passed every gate.
    o.velocity_mps = strong.vsum * (1.f / static_cast<float>(strong.points));
    o.min_m = g.lo;
    o.max_m = g.hi;
    o.bbox_px =
        cv::Rect(g.gx0 * cp, g.gy0 * cp, (g.gx1 - g.gx0 + 1) * cp, (g.gy1 - g.gy0 + 1) * cp) &
        cv::Rect(0, 0, image_.width, image_.height);
    const float mean_score = strong.score_sum / static_cast<float>(strong.cells);
    o.confidence = std::min(1.f, mean_score / (3.f * params_.gate_sigmas));
    objects.push_back(o);
  }
}

void MovingObjects::add_cell(Group& g, int c, bool evidence) const {
  const FlowCell& cell = cells_[c];
  const float w = static_cast<float>(cell.count);
  g.psum += cell.position_m * w;
  for (int k = 0; k < 3; ++k) {
    g.lo[k] = std::min(g.lo[k], cell.position_m[k]);
    g.hi[k] = std::max(g.hi[k], cell.position_m[k]);
  }
  const int gx = c % grid_.width, gy = c / grid_.width;
  g.gx0 = std::min(g.gx0, gx), g.gy0 = std::min(g.gy0, gy);
  g.gx1 = std::max(g.gx1, gx), g.gy1 = std::max(g.gy1, gy);
  g.points += cell.count;
  ++g.cells;
  if (evidence) {
    g.vsum += cell.velocity_mps * w;
    g.score_sum += cell.score;
  }
}

bool MovingObjects::passes(const Group& g) const {
  if (g.cells < params_.min_cells || g.points < params_.min_points) return false;
  const cv::Vec3f ext = g.hi - g.lo;
  const float side = std::max(ext[0], ext[1]);
  return side >= params_.min_extent_m && side <= params_.max_extent_m;
}

void MovingObjects::grow_groups() {
  // Breadth-first from every owned cell at once, so that a cell between two groups goes to the
  // nearer one; each group's velocity is that of its cells that passed every gate.
  const int gw = grid_.width, gh = grid_.height;
  stack_.clear();
  for (int c = 0; c < gw * gh; ++c)
    if (owner_[c] >= 0) stack_.push_back(c);
  for (size_t head = 0; head < stack_.size(); ++head) {
    const int c = stack_[head];
    const Group& g = acc_[static_cast<size_t>(owner_[c])];
    const cv::Vec3f v = g.vsum * (1.f / static_cast<float>(g.points));
    const float tol = std::max(params_.min_speed_mps,
                               params_.grow_velocity_ratio * static_cast<float>(cv::norm(v)));
    const int cx = c % gw, cy = c / gw;
    const float z = cells_[c].position_m[2];
    const float gap = std::max(params_.depth_gap_m, params_.depth_gap_ratio * z);
    for (int dy = -1; dy <= 1; ++dy) {
      for (int dx = -1; dx <= 1; ++dx) {
        const int nx = cx + dx, ny = cy + dy;
        if ((dx == 0 && dy == 0) || nx < 0 || ny < 0 || nx >= gw || ny >= gh) continue;
        const int n = ny * gw + nx;
        FlowCell& cell = cells_[n];
        if (owner_[n] >= 0 || !cell.candidate) continue;
        if (std::fabs(cell.position_m[2] - z) > gap) continue;
        if (cv::norm(cell.velocity_mps - v) > tol) continue;
        owner_[n] = owner_[c];
        cell.grown = !cell.moving;
        stack_.push_back(n);
      }
    }
  }
}

void MovingObjects::process_flow_only(const cv::Mat& flow, const cv::Mat& valid,
                                      std::vector<ImageRegion>& regions) {
  if (flow.empty() || flow.type() != CV_32FC2)
    throw InputError("MovingObjects::process_flow_only", "flow must be CV_32FC2");
  if (!valid.empty() && (valid.size() != flow.size() || valid.type() != CV_8UC1))
    throw InputError("MovingObjects::process_flow_only",
                     "validity must be CV_8UC1 of the flow size");
  ensure_grid(flow.size());
  regions.clear();
  const int cp = params_.cell_px;
  const int min_count =
      std::max(1, static_cast<int>(params_.min_cell_fill * static_cast<float>(cp * cp)));
  for (int gy = 0; gy < grid_.height; ++gy) {
    for (int gx = 0; gx < grid_.width; ++gx) {
      FlowCell& cell = cells_[static_cast<size_t>(gy * grid_.width + gx)];
      cell = FlowCell{};
      std::vector<float>& mags = scratch_[0][0];
      mags.clear();
      const int u0 = gx * cp, v0 = gy * cp;
      const int u1 = std::min(u0 + cp, image_.width), v1 = std::min(v0 + cp, image_.height);
      for (int v = v0; v < v1; ++v) {
        const cv::Vec2f* f = flow.ptr<cv::Vec2f>(v);
        const uint8_t* ok = valid.empty() ? nullptr : valid.ptr<uint8_t>(v);
        for (int u = u0; u < u1; ++u)
          if (!ok || ok[u]) mags.push_back(std::hypot(f[u][0], f[u][1]));
      }
      cell.count = static_cast<int>(mags.size());
      if (cell.count < min_count) continue;
      cell.score = median_of(mags);
      cell.moving = cell.score > params_.min_flow_px;
    }
  }
  const int n_labels = label_components(false);
  for (int label = 0; label < n_labels; ++label) {
    ImageRegion r;
    int gx0 = grid_.width, gy0 = grid_.height, gx1 = -1, gy1 = -1;
    float sum = 0.f;
    for (int c = 0; c < grid_.area(); ++c) {
      if (labels_[c] != label) continue;
      const int gx = c % grid_.width, gy = c / grid_.width;
      gx0 = std::min(gx0, gx), gy0 = std::min(gy0, gy), gx1 = std::max(gx1, gx),
      gy1 = std::max(gy1, gy);
      ++r.cells;
      sum += cells_[c].score;
    }
    if (r.cells < params_.min_cells) continue;
    r.bbox_px = cv::Rect(gx0 * cp, gy0 * cp, (gx1 - gx0 + 1) * cp, (gy1 - gy0 + 1) * cp) &
                cv::Rect(0, 0, image_.width, image_.height);
    r.mean_flow_px = sum / static_cast<float>(r.cells);
    regions.push_back(r);
  }
}

}  // namespace stereoflow
