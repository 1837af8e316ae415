// Walking-people scene with ground truth for the depth-flow pipeline: a stereo rig on a mobile
// base driving through a textured room while people (textured cylinders with a head) walk their
// own straight paths, one of them crossing in front of the robot.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/rectification.hpp"
#include "daemon/core/stereo_calibration.hpp"
#include "daemon/sim/walking_texture.hpp"

namespace stereoflow {

/// World frame: x forward along the robot's start heading, y left, z up, metres; the floor is
/// z = 0. The base frame has the same axes, attached to the robot.
struct WalkingSceneParams {
  cv::Size image_size{640, 480};
  double focal_px = 480.0;
  double baseline_m = 0.12;
  double fps = 30.0;
  int frames = 90;
  uint32_t seed = 1;
  /// Number of walking people (0..3); 0 is the static-scene variant.
  int people = 2;
  /// Base motion: forward speed at scene time 0 (m/s) and yaw rate (rad/s, constant while the
  /// base moves).
  double robot_speed_mps = 0.5;
  double robot_yaw_rate_radps = 0.06;
  /// Forward acceleration (m/s^2; < 0 brakes): the speed robot_speed_mps + a t is held within
  /// [0, robot_max_speed_mps]; a base braked to a stop stands (and stops turning). 0 = constant
  /// speed (robot_max_speed_mps unused).
  double robot_accel_mps2 = 0.0;
  double robot_max_speed_mps = 1.5;
  /// Camera mount on the base: height (m) and forward offset (m), looking along base x.
  double camera_height_m = 1.1;
  double camera_forward_m = 0.2;
  /// Sub-samples per pixel side (anti-aliasing); 1 = one ray per pixel.
  int supersample = 2;
  /// Additive Gaussian image noise, gray levels; right-camera gain (exposure mismatch).
  double noise_sigma = 1.0;
  double right_gain = 0.97;
  /// Camera shake on its mount that odometry (the base pose) does not see: RMS image shift
  /// (px, per axis) of a pan and tilt of the rig about the left camera's centre, with a roll of
  /// the same RMS shift at half the image width; each angle a sum of three seeded sinusoids of
  /// 4-14 Hz. Both cameras move together. 0 = a rigid mount.
  double vibration_px = 0.0;
  /// Surfaces that stereo and flow cannot trust: a flat, untextured poster (x 3-9 m, 0.3-2.6 m
  /// high) on the left wall, and vertical stripes of period 0.25 m (a repetitive print, whose
  /// matches repeat) on the same stretch of the right wall.
  bool untextured_poster = false;
  bool repetitive_wall = false;
  /// Scene light changing over time: relative amplitude of a 0.4 Hz sine on the illumination of
  /// both cameras (0 = constant light).
  double lighting_change = 0.0;
  /// The base's odometry as it reports it (odometry.csv): white noise on each sample's ground
  /// position (m per axis) and heading (deg), and a latency: the sample stamped t holds the
  /// base's pose at t - latency (s).
  double odometry_noise_m = 0.0;
  double odometry_noise_deg = 0.0;
  double odometry_latency_s = 0.0;
  /// First capture time, ns (CLOCK_MONOTONIC-like), and the frame-time jitter amplitude, ns.
  int64_t t0_ns = 1'000'000'000;
  int64_t jitter_ns = 300'000;
};

/// One person: a vertical cylinder (body) with a sphere (head), walking at constant velocity.
struct WalkingPerson {
  int id = 1;                   ///< 1.. (0 is the static scene in id images)
  cv::Vec2d start_xy{0, 0};     ///< ground position at t = 0 (scene time), m
  cv::Vec2d velocity_xy{0, 0};  ///< m/s
  double radius_m = 0.22;
  double height_m = 1.45;  ///< body top; the head sits above
  double head_radius_m = 0.12;
  uint32_t texture_seed = 0;
  cv::Vec2d position_at(double t_s) const { return start_xy + velocity_xy * t_s; }
};

/// Ground truth of one frame, on the left (rectified == raw, the rig is ideal) image.
struct WalkingTruth {
  cv::Mat disparity_px;       ///< CV_32F at t, 0 where nothing was hit
  cv::Mat prev_disparity_px;  ///< CV_32F: disparity at t-1 of the surface point seen at t (D2)
  cv::Mat flow_px;            ///< CV_32FC2 backward flow t -> t-1
  cv::Mat flow_valid;         ///< CV_8UC1 255 where flow and prev disparity are defined
  cv::Mat ids;                ///< CV_8UC1 0 static, k = person k
};

/// A person's truth at one frame.
struct WalkingPersonTruth {
  int id = 0;
  cv::Vec3d position_world{0, 0, 0};   ///< body centre (half height), m
  cv::Vec3d velocity_world{0, 0, 0};   ///< m/s
  cv::Vec3d position_camera{0, 0, 0};  ///< same, rectified-left camera frame at t
  cv::Vec3d velocity_camera{0, 0, 0};  ///< world velocity expressed in the camera frame at t
  int visible_px = 0;
};

/// The scene: deterministic for a given seed. Rendering is a ray caster.
class WalkingScene {
 public:
  explicit WalkingScene(const WalkingSceneParams& params);

  const WalkingSceneParams& params() const { return params_; }
  const std::vector<WalkingPerson>& people() const { return people_; }
  /// Ideal pinhole pair (no distortion, R = I, T = (-B, 0, 0)); T_world_camera = mount on base.
  StereoCalibration calibration() const;
  /// Capture time of frame i (30 FPS with small jitter), ns.
  int64_t t_ns(int i) const;
  /// Scene time of frame i, s (0 at the first frame).
  double time_s(int i) const;
  /// Base pose in the world at scene time t (X_world = T * X_base).
  cv::Matx44d T_world_base(double t_s) const;
  /// Left camera (optical frame) pose in the world at scene time t (with the shake).
  cv::Matx44d T_world_camera(double t_s) const;
  /// The base pose the odometry reports for frame i (noise and latency of the params; the true
  /// T_world_base without them). Deterministic by seed and i.
  cv::Matx44d reported_odometry(int i) const;
  /// The shake at scene time t: X_mount = T * X_camera (identity without vibration).
  cv::Matx44d T_mount_camera(double t_s) const;
  /// Camera mount: X_base = T_base_camera * X_camera.
  const cv::Matx44d& T_base_camera() const { return T_base_camera_; }

  /// Renders the left and right 8-bit gray images of frame i.
  void render(int i, cv::Mat& left, cv::Mat& right) const;
  /// Renders one camera at scene time t_s with the given noise seed (a live source, whose two
  /// sides render on their own threads: const, so both may share one scene).
  void render_side(double t_s, Side side, uint32_t noise_seed, cv::Mat& out) const;
  /// Ground truth of frame i (flow fields invalid for i = 0).
  void truth(int i, WalkingTruth& out) const;
  /// Each person's truth at frame i; visible_px needs the frame's id image (may be empty).
  std::vector<WalkingPersonTruth> people_truth(int i, const cv::Mat& ids) const;

  /// Result of casting one ray.
  struct Hit {
    double t = 0;              ///< ray parameter (metres along a unit direction)
    int id = -1;               ///< -1 nothing, 0 static, k person
    float shade = 0.f;         ///< rendered intensity 0..1
    cv::Vec3d point{0, 0, 0};  ///< world point
  };
  /// Casts a world ray at scene time t (direction unit length).
  Hit cast(const cv::Vec3d& origin, const cv::Vec3d& dir, double t_s, bool shade) const;

 private:
  struct Box {
    cv::Vec3d lo, hi;
    uint32_t seed;
  };
  void render_camera(const cv::Matx44d& T_world_cam, double t_s, double gain, uint32_t noise_seed,
                     cv::Mat& out) const;
  float surface_shade(const cv::Vec3d& p, const cv::Vec3d& n, uint32_t seed, double s,
                      double t) const;

  WalkingSceneParams params_;
  cv::Matx44d T_base_camera_;
  cv::Vec3d room_lo_, room_hi_;
  std::vector<Box> boxes_;
  std::vector<WalkingPerson> people_;
  std::vector<WalkingTexture> textures_;  // 0: room, 1..: boxes then people by texture_seed
  struct Wave {
    double amplitude_rad, freq_hz, phase;
  };
  Wave shake_[3][3] = {};  // [tilt (x), pan (y), roll (z)][component]
};

/// Scenario names a synthetic camera accepts for this scene: "walking" (three people, one
/// crossing in front of the robot) and "walking_static" (nobody walks: the false-positive case).
std::vector<std::string> walking_scenario_names();
bool is_walking_scenario(const std::string& name);
/// The parameters of a named scenario at `size` (focal length scaled with the width, as
/// `stereoflow-depthflow sim --size`) and `fps`. Throws InputError for an unknown name.
WalkingSceneParams walking_scenario(const std::string& name, uint32_t seed, cv::Size size,
                                    double fps);

/// The walking scene family (docs/algorithms/depth_flow.md): seed % 3 picks the kind, and the
/// rest is drawn from the seed: camera shake 0-0.5 px, the untextured poster and the striped
/// wall (each in half the members), lighting change up to 15 %, odometry noise up to 3 mm and
/// 0.1 deg per sample and latency up to 60 ms, and in half the moving members an accelerating
/// or braking base (0.2-0.8 m/s^2). Parameters are chosen on seeds < 1000; 1000 and up are held
/// out.
enum class WalkingFamilyKind {
  kStatic,  ///< the base stands still, nobody walks
  kSlow,    ///< the base creeps forward (0.15 m/s, 0.02 rad/s), nobody walks
  kPeople,  ///< the base drives (0.5 m/s, 0.06 rad/s), 1-3 people walk
};
WalkingFamilyKind walking_family_kind(uint32_t seed);
const char* walking_family_kind_name(WalkingFamilyKind kind);
WalkingSceneParams walking_family_member(uint32_t seed, int frames);

/// Writes the scene as a sequence directory (docs/formats.md) plus the depth-flow ground truth
/// (docs/algorithms/depth_flow.md): truth_disp/, truth_disp_prev/, truth_flow/, truth_ids/,
/// truth_rig.csv, odometry.csv, truth_objects.csv and scene.yaml.
void write_walking_sequence(const WalkingScene& scene, const std::filesystem::path& dir);

/// Ground-truth file codecs (KITTI conventions): disparity as uint16 d*256 (0 = none), flow as
/// 3-channel uint16 (u*64 + 2^15, v*64 + 2^15, valid) written in KITTI's R,G,B order.
void write_disparity_png(const std::filesystem::path& path, const cv::Mat& disparity_px);
void read_disparity_png(const std::filesystem::path& path, cv::Mat& disparity_px);
void write_flow_png(const std::filesystem::path& path, const cv::Mat& flow_px,
                    const cv::Mat& valid);
void read_flow_png(const std::filesystem::path& path, cv::Mat& flow_px, cv::Mat& valid);

}  // namespace stereoflow
