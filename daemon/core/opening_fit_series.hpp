// Combining opening fits of several image pairs (the camera and the container holding still):
// one estimate, and how much the pairs disagree. See docs/algorithms/opening_fit.md.
#pragma once

#include <vector>

#include "daemon/core/opening_fit.hpp"

namespace stereoflow {

/// Largest disagreement between the pairs' fits that still counts as one stable opening.
struct OpeningSeriesLimits {
  double max_spread_m = 0.002;  ///< a fitted pair's centre from the combined centre
  double max_spread_deg = 1.0;  ///< a fitted pair's axis from the combined axis
};

/// Combines fits of the same opening on successive pairs. Needs at least half of them fitted;
/// the result is the fit of the pair whose centre is the medoid of the fitted ones, moved to
/// their mean centre and turned onto their mean axis, with `pairs` (fitted pairs used),
/// `spread_centre_m` / `spread_axis_deg` (largest distance of a fitted pair's centre / axis from
/// the result), the smallest margin and quality of the fitted pairs, and fitted = false ("unstable
/// over pairs: …") when the spread exceeds the limits. Throws InputError on an empty list.
OpeningFit combine_opening_fits(const std::vector<OpeningFit>& fits,
                                const OpeningSeriesLimits& limits = {});

}  // namespace stereoflow
