// The parameters a running daemon can change: by SetParams requests and by a SIGHUP reload.
// Each has a name (its configuration key path), a range, a unit and whether it is live (takes
// effect on the next frame) or needs a restart.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include "daemon/core/pouring_pipeline.hpp"

namespace stereoflow {

/// What the loop reads on every frame and may change while running.
struct LiveParams {
  PouringParams pipeline;
  double status_period_s = 1.0;
};

/// One tunable: a double view of a field of LiveParams.
struct Tunable {
  const char* name;  ///< e.g. "pipeline.stereo.match_threshold"
  double min, max;   ///< inclusive range
  const char* unit;  ///< "px", "m", "frames", "" ...
  bool integer;      ///< whole numbers only (booleans are integers in [0, 1])
  bool live;         ///< false: readable, but a change needs a restart
  const char* description;
  double (*get)(const LiveParams&);
  void (*set)(LiveParams&, double);
};

/// Every tunable, in a stable order.
const std::vector<Tunable>& tunables();
/// The tunable of that name, or nullptr; `suggestion` gets the closest name for a "did you mean".
const Tunable* find_tunable(const std::string& name, std::string* suggestion = nullptr);

/// Every live tunable's (name, value) in `p`, in tunables() order: a recording's set_params
/// entry, which a replay applies to reproduce `p` exactly. Values no SetParams could set are
/// left out (the summary's unbounded z range by default): they can only have come from the
/// configuration, which the replay reads too.
std::vector<std::pair<std::string, double>> live_tunable_values(const LiveParams& p);

/// What is wrong with setting `v` on `t`, checked in this order. The kind lets a caller map it to
/// its own error (the control handler's codes and field names); every caller that sets a tunable
/// from outside (SetParams, control.yaml) uses this one check, so their rules cannot drift apart.
enum class TunableProblem { kNone, kNotFinite, kOutOfRange, kNotInteger, kNotLive };
struct TunableCheck {
  TunableProblem kind = TunableProblem::kNone;
  std::string message;  ///< "" when kind is kNone, otherwise a sentence naming the tunable
  bool ok() const { return kind == TunableProblem::kNone; }
};
TunableCheck check_tunable_value(const Tunable& t, double v);

/// check_tunable_value(t, v).message: "" when `v` can be set on `t`.
std::string tunable_value_problem(const Tunable& t, double v);

/// Checks the combination (e.g. min_depth_m < max_depth_m, z_min_m <= z_max_m) against the
/// rig. Returns "" when usable, otherwise "name: message".
std::string validate_live_params(const LiveParams& p, const Rectifier& rect);

}  // namespace stereoflow
