// Flow speed along the fitted stream from the image motion of its texture between two left
// frames, checked against the ballistic fit; a volumetric rate estimate from the stream's
// width and that speed. See docs/algorithms/stream_model.md ("Flow speed", "Rate").
#pragma once

#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/rectification.hpp"
#include "daemon/core/stream_model.hpp"

namespace stereoflow {

/// Where the reported flow speed comes from.
enum class StreamSpeedSource : uint8_t {
  kNone = 0,       ///< no fitted stream
  kBallistic = 1,  ///< the fit's speed (the texture was unmeasurable, or the stream vertical)
  kTexture = 2,    ///< the texture's motion along the fitted curve
};
const char* to_string(StreamSpeedSource s);

/// The stream model of one update: the fit, the speed and the rate estimate.
struct FlowDynamics {
  StreamFit fit;
  StreamSpeedSource speed_source = StreamSpeedSource::kNone;
  /// Speed of the stream where it crosses the landing plane (at the lowest inlier when there
  /// is no landing), m/s.
  double flow_speed_mps = 0;
  bool texture_measured = false;
  /// Texture-measured over ballistic speed (1 = the fit's time scale is confirmed).
  double texture_speed_ratio = 0;
  double texture_score = 0;  ///< normalised correlation of the texture profiles at the best ratio
  /// Stream diameter used for the rate (m) and the rate estimate pi/4 d^2 v (m^3/s); an
  /// estimate that assumes a circular, filled section (opaque liquid, no spreading).
  double stream_diameter_m = 0;
  double rate_m3ps = 0;
  bool rate_valid = false;
};

/// Measures the stream's speed from the texture it carries. Parcels keep their place on the
/// fitted curve's time axis: the material at flight time tau now was at tau - dt one frame
/// earlier. The gray level is sampled along the curve (projected into the rectified left
/// image) at even flight times in this frame and, at the previous frame's pose, in the
/// previous frame; the time shift that best aligns the two profiles, over dt, is the ratio
/// of the true speed to the fit's. One instance per stereo stage; allocates nothing per
/// update after the first (the previous frame is copied into a reused buffer).
class StreamSpeed {
 public:
  struct Params {
    double sample_dt_s = 0.001;  ///< flight-time step of the profile samples
    int max_samples = 400;
    double min_ratio = 0.5, max_ratio = 2.0, ratio_step = 0.01;
    /// The search scores every coarse_steps-th ratio, then climbs to the peak in ratio_step.
    int coarse_steps = 4;
    double min_score = 0.6;  ///< normalised correlation below this: unmeasured
    double min_contrast =
        4.0;               ///< gray-level standard deviation of a profile below this: no texture
    int min_overlap = 30;  ///< samples the two profiles must share
    double max_frame_gap_s = 0.05;  ///< an older previous frame is not used
    int across_px = 1;              ///< samples +-this many pixels across the stream are averaged
    /// Report the texture-measured speed as the flow speed (source kTexture). Off: the
    /// measurement is reported as a check (texture_speed_ratio) and the speed is the fit's;
    /// see docs/algorithms/stream_model.md for why.
    bool speed_from_texture = false;
  };

  StreamSpeed(const Rectifier& rect, const Params& p);
  explicit StreamSpeed(const Rectifier& rect);

  /// fit: this update's fit; gray_left: this update's rectified left frame (may be empty: no
  /// texture measurement); width_m: the stream's measured width (the summary's), for the rate.
  /// Fills everything in `out` but `out.fit`.
  void process(const StreamFit& fit, const cv::Mat& gray_left, int64_t t_ns,
               const cv::Matx44d& T_world_camera, double width_m, FlowDynamics& out);
  void reset() { has_prev_ = false; }
  const Params& params() const { return params_; }

 private:
  int sample_profile(const StreamFit& fit, double tau0, int n, const cv::Mat& gray,
                     const cv::Matx44d& T_world_camera, std::vector<float>& out) const;

  const Rectifier& rect_;
  Params params_;
  cv::Mat prev_;
  int64_t prev_t_ = 0;
  cv::Matx44d prev_T_ = cv::Matx44d::eye();
  bool has_prev_ = false;
  std::vector<float> a_, b_;
};

}  // namespace stereoflow
