// Synthetic pouring scenes with ground truth (paper 000 §IV–VI): a wide-angle,
// unsynchronized stereo rig looking at a receiving cup in a tray while a textured source
// container moves along a scripted path and pours a ballistic stream of water, coke, dish
// liquid, jelly or powder. The scene renders the RAW (distorted, unrectified) images of each
// camera at that camera's own capture time, and knows the exact stream geometry for truth.
// See docs/algorithms/synthetic_scenes.md.
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/rectification.hpp"  // Side
#include "daemon/core/roi.hpp"
#include "daemon/core/stereo_calibration.hpp"
#include "daemon/io/control_script.hpp"  // ControlEntry
#include "daemon/io/dynamics_csv.hpp"    // TruthDynamicsRow
#include "daemon/io/sequence.hpp"        // TruthRow

namespace stereoflow {

/// What is poured. Each material has its own look and stream model.
enum class PourMaterial {
  kWater,   ///< transparent: refracts the background, specular highlights, low contrast
  kCoke,    ///< dark, opaque, a little foam texture
  kDish,    ///< thin, smooth, slightly tinted, semi-transparent
  kJelly,   ///< discontinuous blobs
  kPowder,  ///< spreading particles, a wider plume
  kNone,    ///< nothing is poured (the container only moves)
};

/// "water", "coke", "dish", "jelly", "powder", "none".
const char* to_string(PourMaterial m);

/// One piece of the path of the stream's target point. The target is where a steady stream
/// crosses the receiver's rim plane, as an (x, y) offset in metres from the receiver centre
/// (the paper's Fig. 4 coordinates); the spout is placed so that the stream lands there.
struct PathSegment {
  enum class Kind { kMove, kCircle };
  Kind kind = Kind::kMove;
  double t0_s = 0, t1_s = 0;           ///< scenario time span [t0, t1)
  cv::Vec2d from_m{0, 0}, to_m{0, 0};  ///< kMove: eased (smoothstep) from -> to; hold if equal
  cv::Vec2d centre_m{0, 0};            ///< kCircle: centre, radius, start angle, turns
  double radius_m = 0, phase0_rad = 0, turns = 1;
};

/// An extra untextured body, e.g. a plain robot arm (a second manipulator's link) near the
/// pour: a world-axis-aligned box of one uniform albedo, so that only its faces' shading tells
/// it from the scene (no texture moves with it), swaying sinusoidally. Not in the paper; it is
/// what the change cue's rigid test does not reject when it moves sideways (its change is at
/// its vertical sides, edges along the fall: docs/algorithms/flow_detection.md step 6), for
/// the tests of what keeps it out of the result instead (the image ROI, exclusion volumes).
struct PlainArm {
  bool enabled = false;
  cv::Vec3d centre_m{0, 0, 0.2};           ///< box centre at sway phase 0 (world, metres)
  cv::Vec3d half_size_m{0.02, 0.02, 0.1};  ///< half extents along world x, y, z
  /// Sway: centre(t) = centre_m + sway_m * sin(2 pi sway_hz t) (world displacement amplitude).
  cv::Vec3d sway_m{0, 0.02, 0};
  double sway_hz = 1.0;
  double albedo = 0.45;  ///< uniform; Lambertian with the scene's light
  /// World box swept by the arm over the whole sway (for exclusion volumes, masks), grown by
  /// margin_m on every side.
  void swept_box(double margin_m, cv::Vec3d& lo, cv::Vec3d& hi) const;
  /// Box at scenario time t.
  void box_at(double t_s, cv::Vec3d& lo, cv::Vec3d& hi) const;
};

/// How the receiving cup looks: today's ribbed white plastic, a dark one, or a printed one.
enum class ReceiverLook { kWhite, kDark, kPrinted };
const char* to_string(ReceiverLook l);

/// Static scene layout (world frame: z up, metres, table top at z = 0, receiver axis at the
/// origin's x, y).
struct PouringLayout {
  cv::Vec3d receiver_centre_m{0.0, 0.0, 0.0};  ///< centre of the cup's base on the table
  double receiver_radius_m = 0.05;             ///< rim radius (10 cm cup, paper §IV)
  double rim_height_m = 0.09;                  ///< rim z above the table
  double liquid_level_m = 0.03;                ///< liquid surface inside the cup (z)
  double wall_m = 0.003;   ///< cup wall thickness: the rim's inner edge is radius - wall
  bool has_liquid = true;  ///< false: an empty cup (its floor at liquid_level_m, cup-coloured)
  ReceiverLook look = ReceiverLook::kWhite;
  double tray_half_size_m = 0.075;  ///< 15 cm x 15 cm tray (paper §IV)
  double tray_wall_height_m = 0.015;
  double avg_z_min_m = 0.10;  ///< truth average: centreline between these heights
  double avg_z_max_m = 0.19;
  double spout_height_m = 0.22;  ///< spout z while pouring
  /// Distractors printed on the tray floor around the cup (for the opening fit): rings
  /// concentric with the rim, `distractor_ring_gap_m` apart outward from it, and dark stripes
  /// across the tray in front of the cup; none by default.
  int distractor_rings = 0;
  double distractor_ring_gap_m = 0.008;
  bool distractor_stripes = false;
  /// Rim polyline (world), `n` points on the rim circle in order.
  std::vector<cv::Point3d> rim_polyline(int n = 36) const;
};

/// The source container's body (its own frame: z along the opening normal, z = 0 at the
/// opening, the body in z in [-height, 0]).
struct SourceContainer {
  enum class Shape { kCylinder, kBox, kBottle };
  enum class Texture { kPlain, kLabel, kPattern };  ///< plain, printed label, high-contrast
  Shape shape = Shape::kCylinder;
  double radius_m = 0.035;       ///< body radius (cylinder, bottle) or half width (box)
  double height_m = 0.13;        ///< opening to bottom
  double neck_radius_m = 0.012;  ///< bottle: the neck's (and opening's) radius
  double neck_height_m = 0.04;   ///< bottle: neck length (the shoulder is flat)
  Texture texture = Texture::kLabel;
  /// Body gray level (0..1); < 0: the material's own (today's look).
  double albedo = -1;
  double pattern_period_m = 0.012;  ///< kPattern: checker period on the surface
  /// Radius of the opening (its lip): the neck for a bottle, the body otherwise.
  double opening_radius_m() const { return shape == Shape::kBottle ? neck_radius_m : radius_m; }
};
const char* to_string(SourceContainer::Shape s);
const char* to_string(SourceContainer::Texture t);

/// The rig's placement and build (world: z up): the left camera at `camera_m` looks at
/// `look_at_m`, rolled by `roll_deg` about its optical axis; the right camera is `baseline_m`
/// to its right; both focal lengths are scaled by `focal_scale`. The defaults are today's rig
/// (pouring_rig_calibration()).
struct PouringRig {
  cv::Vec3d camera_m{-0.34, -0.03, 0.25};
  cv::Vec3d look_at_m{0.0, 0.005, 0.13};
  double roll_deg = 0.0;
  double baseline_m = 0.0958;
  double focal_scale = 1.0;
  /// The left camera `distance_m` from `look_at`, at azimuth `azimuth_deg` (around it, from +x
  /// toward +y) and `elevation_deg` above it.
  void place(double distance_m, double azimuth_deg, double elevation_deg);
  double distance_m() const;
  double azimuth_deg() const;
  double elevation_deg() const;
};

/// Lighting: a directional light toward `direction` (need not be unit; default today's) and a
/// global level (exposure gain).
struct PouringLight {
  cv::Vec3d direction{-0.35, 0.3, 1.0};
  double level = 1.0;
  /// The light from azimuth `azimuth_deg` (from +x toward +y), `elevation_deg` above the table.
  void aim(double azimuth_deg, double elevation_deg);
  double azimuth_deg() const;
  double elevation_deg() const;
};

/// Static high-contrast structure beside and behind the stream (none by default): horizontal
/// bands and vertical stripes on the wall, a dark table edge line across the view, a printed
/// checker mat on the table beside the tray. Contrast 0 disables each.
struct StaticStructure {
  double wall_band_contrast = 0, wall_band_period_m = 0.05;
  double wall_stripe_contrast = 0, wall_stripe_period_m = 0.03;
  double table_edge_contrast = 0, table_edge_x_m = 0.25;
  double mat_contrast = 0, mat_period_m = 0.02;
  cv::Vec2d mat_centre_m{0.0, -0.15};  ///< centre of the 16 cm x 12 cm mat on the table
};

/// A scenario: material, the container's path, when it pours, nuisance levels, and the
/// scene and rig it happens in (a family member: pouring_family_member()).
struct PouringScenario {
  std::string name;
  PourMaterial material = PourMaterial::kWater;
  double duration_s = 6.0;
  /// Scenario-time intervals [on, off) in seconds during which material leaves the spout.
  std::vector<std::array<double, 2>> pour_intervals_s;
  /// Path of the target point (see PathSegment); before the first / after the last segment
  /// the end points hold.
  std::vector<PathSegment> path;
  /// Container shaking (powder): sinusoidal displacement along the pouring direction.
  double shake_amplitude_m = 0.0;
  double shake_hz = 0.0;
  /// The container comes in from `approach_m` back (against the pouring direction) and up
  /// before the first pour, and goes as far away after the last (eased, over approach_s).
  double approach_m = 0.0, retreat_m = 0.0, approach_s = 0.5;
  /// Tilt wobble of the hand: amplitude (deg) and frequency.
  double wobble_deg = 0.0, wobble_hz = 1.5;
  /// Container tilt from upright (deg); > 90 points the opening down-sideways.
  double tilt_deg = 105.0;
  /// Horizontal direction the container pours to, world azimuth (deg from +x toward +y).
  double pour_azimuth_deg = 90.0;
  /// Stream diameter at the spout (m); it thins as it accelerates (continuity).
  double stream_diameter_m = 0.005;
  /// Speed at which material leaves the spout, along the pouring direction (m/s).
  double exit_speed_mps = 0.25;
  /// Lateral waving of the stream (coke's "uncontrolled waving in y"), m/s amplitude.
  double wave_speed_mps = 0.0;
  /// Camera rig vibration, RMS image shift in pixels (0 disables), and its rotation part: the
  /// RMS shift it gives at the image's corners (px).
  double vibration_px = 0.3;
  double vibration_rotation_px = 0.0;
  /// Sensor noise sigma (gray levels) and exposure flicker amplitude (fraction).
  double noise_sigma = 2.0;
  double flicker = 0.02;
  /// Exposure time (s): the stream's texture and powder particles blur over it (a lit lab at
  /// 60 FPS; the container moves too slowly for it to matter).
  double exposure_s = 0.004;
  /// An untextured body moving near the pour (off by default; no named scenario has one).
  PlainArm plain_arm;
  /// Materials: jelly's emission slot (s) and the least share of it that is on (the most is
  /// that + 0.35); powder's particles per 1 ms parcel and core density; dish liquid's opacity
  /// (the share of its own tint over the refracted background).
  double jelly_slot_s = 0.11, jelly_on_min = 0.35;
  int powder_particles = 5;
  double powder_density = 0.45;
  double dish_opacity = 0.35;
  SourceContainer container;
  PouringLayout layout;
  PouringRig rig;
  PouringLight light;
  StaticStructure structure;
};

/// The ROI a planner sends (control.yaml); how each chooses its cones is in
/// docs/algorithms/synthetic_scenes.md ("control.yaml").
enum class PlannerProtocol {
  /// Paper §VI: an upright cone from the opening centre on the image planes, widened to hold
  /// the arc the exit speed gives, and a cone along the pouring direction on the points.
  kPaper,
  /// One cone from the spout along the stream's predicted chord (spout -> landing point on the
  /// receiver's rim plane), wide enough to hold the arc, on both stages.
  kChord,
  /// kChord's cone, plus SetSourceContainer with the scene's true container (its convex hull:
  /// a bottle as the cylinder around it) and its pose every 10 ms.
  kContainer,
};
/// "paper", "chord".
const char* to_string(PlannerProtocol p);
/// The protocol names, in a stable order.
std::vector<std::string> planner_protocol_names();
/// The protocol of that name. Throws InputError listing the valid names.
PlannerProtocol planner_protocol(const std::string& name);

/// Names accepted by pouring_scenario(), in a stable order.
std::vector<std::string> pouring_scenario_names();
/// The named scenario with its default duration. Throws InputError listing the valid names.
PouringScenario pouring_scenario(const std::string& name);
/// The same scenario compressed or stretched to `duration_s` (paths and pours scale in time).
PouringScenario pouring_scenario(const std::string& name, double duration_s);
/// Member `seed` of the scenario's family: the container, its motion, the stream, the rig,
/// lighting, static structure, materials and the receiving cup drawn from the ranges of
/// docs/algorithms/synthetic_scenes.md ("The family"), deterministically. Seed 1 is the
/// reference member pouring_scenario(name) (which lies inside every range). duration_s <= 0:
/// the scenario's own duration.
PouringScenario pouring_family_member(const std::string& name, uint64_t seed,
                                      double duration_s = 0);

/// The true calibration of the scenes' stereo rig (ELP-like wide-angle pair, 640x480, with
/// distortion, ~0.75° relative rotation, 9.6 cm baseline, and its pose beside the cup), for
/// code that needs the rig without building a scene.
StereoCalibration pouring_rig_calibration(const PouringRig& rig = {});

/// A pouring scene: geometry, rendering and truth. Construction precomputes per camera the
/// static background, its depth, the pixel rays and noise tables (~0.2 s); render() then draws
/// only the moving parts. render() for the two sides may run concurrently (one thread per
/// camera); calls for the same side must not overlap. truth*() are const and thread-safe.
class PouringScene {
 public:
  /// `right_offset_ns` >= 0 (below one frame) sets the right camera's delay; otherwise it is
  /// drawn from the seed.
  PouringScene(const PouringScenario& s, uint64_t seed, int64_t right_offset_ns = -1);
  ~PouringScene();
  PouringScene(const PouringScene&) = delete;
  PouringScene& operator=(const PouringScene&) = delete;

  const PouringScenario& scenario() const { return scenario_; }
  const PouringLayout& layout() const { return scenario_.layout; }
  uint64_t seed() const { return seed_; }
  /// The true calibration of the rig (intrinsics, distortion, extrinsics, T_world_camera).
  const StereoCalibration& calibration() const { return calib_; }
  double fps() const { return 60.0; }
  /// Frames of each camera within the scenario duration.
  int64_t frame_count() const;
  /// Constant right-camera delay (ns), in [0, one frame).
  int64_t right_offset_ns() const { return right_offset_ns_; }
  /// Capture time (ns since the sequence start) of `frame` of `side`: left = i/fps + jitter,
  /// right = left grid + constant offset + its own jitter. Strictly increasing per side.
  int64_t capture_time_ns(Side side, int64_t frame) const;
  /// Renders the raw image of `side` at its capture time into `gray_out` (CV_8UC1, reused).
  /// Frames beyond frame_count() loop the scenario (the path returns to its start).
  void render(Side side, int64_t frame, cv::Mat& gray_out);
  /// Same, optionally without the stream (for tests: where does the stream change pixels).
  void render(Side side, int64_t frame, cv::Mat& gray_out, bool draw_stream);

  /// Truth at the LEFT frame's capture time (docs/formats.md truth.csv row).
  TruthRow truth(int64_t frame) const;
  /// Stream-model truth at the LEFT frame's capture time: the parcel leaving the spout then,
  /// its exit velocity (the hand's motion and waving included), where and how fast it crosses
  /// the receiver's rim plane, and the volumetric rate there (pi r^2 v with the stream's
  /// radius at that speed).
  TruthDynamicsRow truth_dynamics(int64_t frame) const;
  /// World points on the visible stream (centreline samples every ~2 mm, powder/jelly
  /// particle and blob centres) at the left frame's time.
  void truth_points(int64_t frame, std::vector<cv::Point3f>& out) const;
  /// What the planner sends during the scenario, in time order (control.yaml): the camera
  /// pose at the start, then every 100 ms planner_roi() of `protocol` at that time.
  std::vector<ControlEntry> planner_requests(
      PlannerProtocol protocol = PlannerProtocol::kPaper) const;
  /// The planner's ROI at scenario time t. kPaper: an upright cone from the opening centre
  /// (half angle max(15°, the predicted arc's + 3°), apply image) and a cone along the pouring
  /// direction (30°, apply points). kChord: one cone from the spout along the predicted chord
  /// (half angle max(20°, the predicted arc's + 5°), apply both).
  Roi planner_roi(double t_s, PlannerProtocol protocol) const;
  /// The source container as a planner that holds it knows it: its shape's convex hull in the
  /// container frame (z = 0 at the opening, the body below), the spout, default margins.
  SourceContainerModel container_model() const;
  /// T_world_container at scenario time t (the frame of container_model()).
  cv::Matx44d container_pose(double t_s) const;
  /// The velocity with which the planner expects material to leave the spout (world, m/s): the
  /// exit speed along the pouring direction, 5 cm/s down; neither the hand's motion nor waving.
  cv::Vec3d planned_exit_velocity() const;
  /// Where a stream leaving the spout at t with planned_exit_velocity() crosses the receiver's
  /// rim plane (world).
  cv::Vec3d predicted_landing(double t_s) const;

  /// Source container opening centre and spout (lowest lip point) at scenario time t (world).
  cv::Vec3d opening_centre(double t_s) const;
  cv::Vec3d spout(double t_s) const;
  /// Unit vector out of the container opening at time t (world).
  cv::Vec3d opening_normal(double t_s) const;
  /// Mean direction of a steady stream over its first 10 cm of fall (the planner's ROI-2 axis).
  cv::Vec3d pour_direction(double t_s) const;

  struct Impl;  // rendering workspace and stream model (pouring_scene.cpp)

 private:
  PouringScenario scenario_;
  const PouringLayout& layout_ = scenario_.layout;
  uint64_t seed_;
  StereoCalibration calib_;
  int64_t right_offset_ns_ = 0;
  std::unique_ptr<Impl> impl_;
};

/// Options of write_pouring_sequence.
struct PouringWriteOptions {
  std::string image_ext = "png";                       ///< "png" or "jpg"
  PlannerProtocol protocol = PlannerProtocol::kPaper;  ///< what control.yaml holds
  /// The right camera's delay behind the left one (ns, below one frame); < 0: the member's own.
  int64_t right_offset_ns = -1;
  /// Called after each written frame with (frames done, frames total); may be empty.
  std::function<void(int64_t, int64_t)> progress;
};

/// Writes the whole sequence directory of docs/formats.md for the scenario: calib.yaml,
/// frames.csv, left/, right/, truth.csv, truth_points/, scene.yaml, control.yaml.
void write_pouring_sequence(const std::filesystem::path& dir, const PouringScenario& s,
                            uint64_t seed, const PouringWriteOptions& options = {});

/// Writes SEQ/scene.yaml for the scene (scenario, seed, planner protocol, receiver, rim
/// polyline, avg_z limits, material, fps, camera offsets).
void write_scene_yaml(const std::filesystem::path& path, const PouringScene& scene,
                      PlannerProtocol protocol = PlannerProtocol::kPaper);

}  // namespace stereoflow
