#include "daemon/service/foxglove_scene.hpp"

#include <cmath>

#include "daemon/core/opening_rim.hpp"
#include "daemon/io/foxglove_fields.hpp"

namespace stereoflow {
namespace {

struct Rgba {
  double r, g, b, a;
};
constexpr Rgba kVolume{0.2, 0.8, 0.3, 0.25};
constexpr Rgba kExclusion{0.9, 0.2, 0.2, 0.25};
constexpr Rgba kContainer{0.4, 0.5, 0.9, 0.35};
constexpr Rgba kRim{1.0, 0.85, 0.1, 1.0};
constexpr Rgba kAverage{0.1, 0.9, 0.9, 1.0};
constexpr Rgba kLanding{0.9, 0.2, 0.9, 1.0};
constexpr double kMarkerM = 0.01;  // diameter of the average and landing spheres

void set_color(foxglove::Color* c, const Rgba& v) {
  c->set_r(v.r);
  c->set_g(v.g);
  c->set_b(v.b);
  c->set_a(v.a);
}

void set_pose(foxglove::Pose* p, const cv::Vec3d& position, const cv::Quatd& q) {
  foxglove_set_vec(p->mutable_position(), position);
  foxglove_set_rotation(p->mutable_orientation(), q);
}

cv::Quatd rotation_of(const cv::Matx44d& T) {
  return cv::Quatd::createFromRotMat(rotation_part(T));
}

cv::Vec3d transform(const cv::Matx44d& T, const cv::Vec3d& p) {
  const cv::Vec4d w = T * cv::Vec4d(p[0], p[1], p[2], 1.0);
  return {w[0], w[1], w[2]};
}

// The rotation that takes +z onto the unit vector u.
cv::Quatd z_to(const cv::Vec3d& u) {
  const double d = u[2];
  if (d < -1.0 + 1e-12) return cv::Quatd(0, 1, 0, 0);  // half a turn about x
  const cv::Vec3d c = cv::Vec3d(0, 0, 1).cross(u);
  return cv::Quatd(1.0 + d, c[0], c[1], c[2]).normalize();
}

foxglove::SceneEntity* entity(foxglove::SceneUpdate& u, const char* id, int64_t t_ns) {
  foxglove::SceneEntity* e = u.add_entities();
  foxglove_set_time(e->mutable_timestamp(), t_ns);
  e->set_frame_id(FoxgloveScene::kFrame);
  e->set_id(id);
  return e;
}

void delete_entity(foxglove::SceneUpdate& u, const char* id, int64_t t_ns) {
  foxglove::SceneEntityDeletion* d = u.add_deletions();
  foxglove_set_time(d->mutable_timestamp(), t_ns);
  d->set_type(foxglove::SceneEntityDeletion::MATCHING_ID);
  d->set_id(id);
}

// A cone as a truncated cylinder: +z of the primitive points from the cone's base to its
// apex (top_scale 0), the bounding box spans the cone's length.
void add_cone(foxglove::SceneEntity& e, const RoiCone& world) {
  const double n = cv::norm(world.axis);
  const cv::Vec3d axis = n > 0 ? world.axis * (1.0 / n) : cv::Vec3d(0, 0, -1);
  const double diameter = 2.0 * world.length_m * std::tan(world.half_angle_deg * CV_PI / 180.0);
  foxglove::CylinderPrimitive* c = e.add_cylinders();
  set_pose(c->mutable_pose(), world.apex + axis * (0.5 * world.length_m), z_to(-axis));
  foxglove_set_vec(c->mutable_size(), {diameter, diameter, world.length_m});
  c->set_bottom_scale(1.0);
  c->set_top_scale(0.0);
  set_color(c->mutable_color(), kVolume);
}

void add_box(foxglove::SceneEntity& e, const cv::Vec3d& min, const cv::Vec3d& max,
             const cv::Matx44d& T, const Rgba& color) {
  foxglove::CubePrimitive* c = e.add_cubes();
  set_pose(c->mutable_pose(), transform(T, (min + max) * 0.5), rotation_of(T));
  foxglove_set_vec(c->mutable_size(), max - min);
  set_color(c->mutable_color(), color);
}

void add_container(foxglove::SceneEntity& e, const SourceContainerModel& m, const cv::Matx44d& T) {
  using Shape = SourceContainerModel::Shape;
  if (m.shape == Shape::kBox) {
    add_box(e, m.box_min, m.box_max, T, kContainer);
  } else if (m.shape == Shape::kCylinder) {
    foxglove::CylinderPrimitive* c = e.add_cylinders();
    set_pose(c->mutable_pose(), transform(T, {0, 0, 0.5 * (m.z_min_m + m.z_max_m)}),
             rotation_of(T));
    foxglove_set_vec(c->mutable_size(), {2 * m.radius_m, 2 * m.radius_m, m.z_max_m - m.z_min_m});
    c->set_bottom_scale(1.0);
    c->set_top_scale(1.0);
    set_color(c->mutable_color(), kContainer);
  } else {
    // The prism's edges: both outlines and the vertical edges, as one line list.
    foxglove::LinePrimitive* l = e.add_lines();
    l->set_type(foxglove::LinePrimitive::LINE_LIST);
    set_pose(l->mutable_pose(), {0, 0, 0}, cv::Quatd(1, 0, 0, 0));
    l->set_thickness(2);
    l->set_scale_invariant(true);
    set_color(l->mutable_color(), {kContainer.r, kContainer.g, kContainer.b, 1.0});
    const auto point = [&](const cv::Vec2d& v, double z) {
      const cv::Vec3d w = transform(T, {v[0], v[1], z});
      foxglove::Point3* p = l->add_points();
      p->set_x(w[0]);
      p->set_y(w[1]);
      p->set_z(w[2]);
    };
    const size_t n = m.polygon.size();
    for (size_t i = 0; i < n; ++i) {
      const cv::Vec2d& a = m.polygon[i];
      const cv::Vec2d& b = m.polygon[(i + 1) % n];
      for (double z : {m.z_min_m, m.z_max_m}) {
        point(a, z);
        point(b, z);
      }
      point(a, m.z_min_m);
      point(a, m.z_max_m);
    }
  }
  // The spout, where the stream leaves it.
  foxglove::SpherePrimitive* s = e.add_spheres();
  set_pose(s->mutable_pose(), transform(T, m.spout), cv::Quatd(1, 0, 0, 0));
  foxglove_set_vec(s->mutable_size(), {kMarkerM, kMarkerM, kMarkerM});
  set_color(s->mutable_color(), kAverage);
}

void add_marker(foxglove::SceneEntity& e, const v1::Vec3& p, const Rgba& color) {
  foxglove::SpherePrimitive* s = e.add_spheres();
  set_pose(s->mutable_pose(), {p.x(), p.y(), p.z()}, cv::Quatd(1, 0, 0, 0));
  foxglove_set_vec(s->mutable_size(), {kMarkerM, kMarkerM, kMarkerM});
  set_color(s->mutable_color(), color);
}

}  // namespace

bool FoxgloveScene::changed() const {
  return !built_ || state_.roi_version() != roi_v_ || state_.container_version() != container_v_ ||
         state_.opening() != opening_;
}

void FoxgloveScene::rebuild_volumes(int64_t t_ns) {
  roi_v_ = state_.roi_version();
  const Roi roi = state_.roi();
  std::shared_ptr<const SourceContainerModel> container;
  state_.source_container_if_changed(~uint64_t{0}, container, container_v_);
  opening_ = state_.opening();
  built_ = true;
  // The container's pose at t (the world until a pose arrives): the container and the
  // volumes given in its frame.
  const cv::Matx44d T_container = state_.container_pose_at(t_ns);

  volumes_.Clear();
  foxglove::SceneEntity* e = entity(volumes_, "roi", t_ns);
  for (const RoiCone& c : roi.cones)
    add_cone(*e, c.frame == RoiFrame::kContainer ? roi_cone_to_world(c, T_container) : c);
  const auto frame_T = [&](RoiFrame f) {
    return f == RoiFrame::kContainer ? T_container : cv::Matx44d::eye();
  };
  for (const RoiBox& b : roi.boxes) add_box(*e, b.min, b.max, frame_T(b.frame), kVolume);
  e = entity(volumes_, "exclusions", t_ns);
  for (const RoiBox& b : roi.exclusions) add_box(*e, b.min, b.max, frame_T(b.frame), kExclusion);
  if (container) {
    add_container(*entity(volumes_, "source_container", t_ns), *container, T_container);
  } else {
    delete_entity(volumes_, "source_container", t_ns);
  }
  if (opening_) {
    e = entity(volumes_, "opening", t_ns);
    foxglove::LinePrimitive* l = e->add_lines();
    l->set_type(foxglove::LinePrimitive::LINE_LOOP);
    set_pose(l->mutable_pose(), {0, 0, 0}, cv::Quatd(1, 0, 0, 0));
    l->set_thickness(3);
    l->set_scale_invariant(true);
    set_color(l->mutable_color(), kRim);
    for (const cv::Point3d& w : opening_rim_world(opening_->shape, opening_->fit)) {
      foxglove::Point3* p = l->add_points();
      p->set_x(w.x);
      p->set_y(w.y);
      p->set_z(w.z);
    }
  } else {
    delete_entity(volumes_, "opening", t_ns);
  }
  volumes_.SerializeToString(&volumes_bytes_);
}

void FoxgloveScene::update(int64_t t_ns, const v1::FlowSummary* summary, std::string& out) {
  // A container that moves (its pose stream) moves what is given in its frame: rebuilt per update.
  if (changed() || state_.container_pose_streamed()) rebuild_volumes(t_ns);
  flow_.Clear();
  foxglove::SceneEntity* e = entity(flow_, "flow", t_ns);
  if (summary && summary->n_points_avg() > 0) add_marker(*e, summary->avg(), kAverage);
  if (summary && summary->flow_dynamics().landing_valid())
    add_marker(*e, summary->flow_dynamics().landing_point(), kLanding);
  flow_.SerializeToString(&flow_bytes_);
  // Two serialized messages one after the other parse as one, their repeated fields joined.
  out.assign(volumes_bytes_);
  out.append(flow_bytes_);
}

}  // namespace stereoflow
