// The named pouring scenarios (paper 000 §IV–VI): which material, where the container goes,
// when it pours.
#include <algorithm>
#include <cmath>

#include "daemon/core/input_error.hpp"
#include "daemon/sim/pouring_scene.hpp"

namespace stereoflow {

const char* to_string(PourMaterial m) {
  switch (m) {
    case PourMaterial::kWater:
      return "water";
    case PourMaterial::kCoke:
      return "coke";
    case PourMaterial::kDish:
      return "dish";
    case PourMaterial::kJelly:
      return "jelly";
    case PourMaterial::kPowder:
      return "powder";
    case PourMaterial::kNone:
      return "none";
  }
  return "none";
}

const char* to_string(ReceiverLook l) {
  switch (l) {
    case ReceiverLook::kWhite:
      return "white";
    case ReceiverLook::kDark:
      return "dark";
    case ReceiverLook::kPrinted:
      return "printed";
  }
  return "white";
}

const char* to_string(SourceContainer::Shape s) {
  switch (s) {
    case SourceContainer::Shape::kCylinder:
      return "cylinder";
    case SourceContainer::Shape::kBox:
      return "box";
    case SourceContainer::Shape::kBottle:
      return "bottle";
  }
  return "cylinder";
}

const char* to_string(SourceContainer::Texture t) {
  switch (t) {
    case SourceContainer::Texture::kPlain:
      return "plain";
    case SourceContainer::Texture::kLabel:
      return "label";
    case SourceContainer::Texture::kPattern:
      return "pattern";
  }
  return "plain";
}

const char* to_string(PlannerProtocol p) {
  switch (p) {
    case PlannerProtocol::kPaper:
      return "paper";
    case PlannerProtocol::kChord:
      return "chord";
    case PlannerProtocol::kContainer:
      return "container";
  }
  return "paper";
}

std::vector<std::string> planner_protocol_names() { return {"paper", "chord", "container"}; }

PlannerProtocol planner_protocol(const std::string& name) {
  for (PlannerProtocol p :
       {PlannerProtocol::kPaper, PlannerProtocol::kChord, PlannerProtocol::kContainer})
    if (name == to_string(p)) return p;
  throw InputError("protocol",
                   "unknown planner protocol '" + name + "' (valid: paper, chord, container)");
}

namespace {

// Builds a path of eased moves between targets with holds in between (the paper's Fig. 4
// protocol: the operator moves, then keeps the stream still for a moment).
class PathBuilder {
 public:
  explicit PathBuilder(double t0_s, cv::Vec2d start) : t_(t0_s), at_(start) {}
  PathBuilder& hold(double dt) {
    add_move(at_, dt);
    return *this;
  }
  PathBuilder& move(cv::Vec2d to, double dt) {
    add_move(to, dt);
    return *this;
  }
  PathBuilder& circle(double radius_m, double turns, double dt) {
    PathSegment s;
    s.kind = PathSegment::Kind::kCircle;
    s.t0_s = t_;
    s.t1_s = t_ + dt;
    s.centre_m = at_ - cv::Vec2d(radius_m, 0);  // starts at phase 0, i.e. at (centre + r, 0)
    s.radius_m = radius_m;
    s.phase0_rad = 0;
    s.turns = turns;
    segs_.push_back(s);
    t_ += dt;
    return *this;
  }
  double time() const { return t_; }
  std::vector<PathSegment> done() const { return segs_; }

 private:
  void add_move(cv::Vec2d to, double dt) {
    PathSegment s;
    s.kind = PathSegment::Kind::kMove;
    s.t0_s = t_;
    s.t1_s = t_ + dt;
    s.from_m = at_;
    s.to_m = to;
    segs_.push_back(s);
    t_ += dt;
    at_ = to;
  }
  double t_;
  cv::Vec2d at_;
  std::vector<PathSegment> segs_;
};

// The paper's water protocol: (0,0),(0,-r),(0,+r),(0,0),(+r,0),(-r,0),(0,0), then a circle.
std::vector<PathSegment> paper_path(double r, double move_s, double hold_s, bool with_circle,
                                    double* end_s) {
  PathBuilder b(0.0, {0, 0});
  b.hold(0.5)
      .move({0, -r}, move_s)
      .hold(hold_s)
      .move({0, r}, move_s * 1.5)
      .hold(hold_s)
      .move({0, 0}, move_s)
      .hold(hold_s)
      .move({r, 0}, move_s)
      .hold(hold_s)
      .move({-r, 0}, move_s * 1.5)
      .hold(hold_s)
      .move({0, 0}, move_s)
      .hold(hold_s);
  if (with_circle) {
    b.move({r, 0}, move_s).circle(r, 1.0, 1.6).move({0, 0}, move_s);
  }
  b.hold(0.3);
  *end_s = b.time();
  return b.done();
}

PouringScenario make(const std::string& name) {
  PouringScenario s;
  s.name = name;
  const double r = 0.02;
  double end = 0;
  if (name == "water_path") {
    s.material = PourMaterial::kWater;
    s.path = paper_path(r, 0.4, 0.3, true, &end);
    s.duration_s = end;
    s.pour_intervals_s = {{0.25, end - 0.2}};
    s.stream_diameter_m = 0.005;
  } else if (name == "coke") {
    s.material = PourMaterial::kCoke;
    s.path = paper_path(r, 0.35, 0.25, true, &end);
    s.duration_s = end;
    s.pour_intervals_s = {{0.25, end - 0.2}};
    s.stream_diameter_m = 0.0055;
    s.wave_speed_mps = 0.03;  // paper §IV.B: uncontrolled waving in y
  } else if (name == "jelly") {
    s.material = PourMaterial::kJelly;
    PathBuilder b(0.0, {0, 0});
    b.hold(0.6).move({0.008, -0.01}, 0.8).move({-0.006, 0.008}, 1.2).move({0, 0}, 0.8).hold(0.6);
    s.path = b.done();
    s.duration_s = b.time();
    s.pour_intervals_s = {{0.3, s.duration_s - 0.2}};
    s.stream_diameter_m = 0.010;
    s.exit_speed_mps = 0.12;
  } else if (name == "dish") {
    s.material = PourMaterial::kDish;
    PathBuilder b(0.0, {0, 0});
    b.hold(0.5).move({0, -0.012}, 0.7).move({0.01, 0.01}, 1.0).move({0, 0}, 0.7).hold(1.1);
    s.path = b.done();
    s.duration_s = b.time();
    s.pour_intervals_s = {{0.25, s.duration_s - 0.2}};
    s.stream_diameter_m = 0.0032;
    s.exit_speed_mps = 0.18;
  } else if (name == "powder_shake") {
    s.material = PourMaterial::kPowder;
    PathBuilder b(0.0, {0, 0});
    b.hold(0.5).move({0.005, -0.008}, 1.0).move({-0.005, 0.006}, 1.2).move({0, 0}, 0.8).hold(0.5);
    s.path = b.done();
    s.duration_s = b.time();
    s.pour_intervals_s = {{0.3, s.duration_s - 0.2}};
    s.stream_diameter_m = 0.006;
    s.exit_speed_mps = 0.15;
    s.shake_amplitude_m = 0.012;  // paper §IV.C: the operator waves the container
    s.shake_hz = 3.5;
  } else if (name == "outside_cup") {
    // Into the tray's front corner (toward the camera, beside the cup): paper Fig. 5/6.
    s.material = PourMaterial::kWater;
    PathBuilder b(0.0, {-0.047, 0.040});
    b.hold(0.6)
        .move({-0.040, 0.046}, 0.8)
        .hold(0.4)
        .move({-0.050, 0.043}, 0.8)
        .hold(0.4)
        .move({-0.047, 0.040}, 0.6)
        .hold(0.4);
    s.path = b.done();
    s.duration_s = b.time();
    s.pour_intervals_s = {{0.25, s.duration_s - 0.2}};
  } else if (name == "no_flow_moving") {
    // The container moves exactly as in water_path but never pours: every flow point is a
    // false positive.
    s.material = PourMaterial::kNone;
    s.path = paper_path(r, 0.35, 0.2, false, &end);
    s.duration_s = end;
    s.pour_intervals_s = {};
    s.tilt_deg = 70.0;
  } else if (name == "pauses") {
    s.material = PourMaterial::kWater;
    PathBuilder b(0.0, {0, 0});
    b.hold(1.2)
        .move({0, -0.01}, 0.6)
        .hold(0.9)
        .move({0.01, 0.005}, 0.8)
        .hold(0.9)
        .move({0, 0}, 0.6);
    s.path = b.done();
    s.duration_s = b.time();
    s.pour_intervals_s = {{0.3, 1.3}, {1.9, 2.8}, {3.3, 4.6}};
  } else {
    std::string valid;
    for (const auto& n : pouring_scenario_names()) valid += (valid.empty() ? "" : ", ") + n;
    throw InputError("scenario", "unknown scenario '" + name + "' (valid: " + valid + ")");
  }
  return s;
}

}  // namespace

std::vector<std::string> pouring_scenario_names() {
  return {"water_path",   "coke",        "jelly",          "dish",
          "powder_shake", "outside_cup", "no_flow_moving", "pauses"};
}

PouringScenario pouring_scenario(const std::string& name) { return make(name); }

PouringScenario pouring_scenario(const std::string& name, double duration_s) {
  PouringScenario s = make(name);
  if (!(duration_s > 0.1) || !std::isfinite(duration_s)) {
    throw InputError("seconds", "duration must be > 0.1 s");
  }
  const double k = duration_s / s.duration_s;
  for (auto& seg : s.path) {
    seg.t0_s *= k;
    seg.t1_s *= k;
  }
  for (auto& iv : s.pour_intervals_s) {
    iv[0] *= k;
    iv[1] *= k;
  }
  s.duration_s = duration_s;
  return s;
}

}  // namespace stereoflow
