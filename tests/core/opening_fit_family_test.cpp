// The opening fit on a seeded family of ray-traced cups (tests/core/cup_scene.hpp): radii,
// walls, heights, fills, looks, tables, mats with a printed ring, camera placements. Each
// member is fitted from starts 2 cm / 5° off; a result counts as right within 2 mm and 1°.
// The quick test runs a few tuning members (seeds < 1000); the held-out evaluation (seeds
// 1000+, 20 starts each) runs with STEREOFLOW_EXTENDED=1 and prints the share within the bar
// and the worst error of a fit reported as fitted. STEREOFLOW_FAMILY_FIRST / _COUNT / _STARTS
// choose other members (e.g. FIRST=0 to tune); STEREOFLOW_FAMILY_DUMP=<dir> writes each wrong or
// refused fit's rim over both images there; STEREOFLOW_FAMILY_KNOWN_WALL=1 gives the fitter the
// cup's wall instead of letting it estimate it.
#include <cstdio>
#include <cstdlib>
#include <string>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "cup_scene.hpp"
#include "daemon/core/opening_fit.hpp"
#include "daemon/core/rectification.hpp"

namespace stereoflow {
namespace {

using testing::angle_deg;
using testing::CupScene;
using testing::perturbed_start;
using testing::random_cup_scene;

int env_int(const char* name, int fallback) {
  const char* v = std::getenv(name);
  return v && *v ? std::atoi(v) : fallback;
}

struct FamilyResult {
  int fits = 0, right = 0, fitted = 0, fitted_right = 0;
  double worst_fitted_mm = 0;
};

/// Draws the true rim (green) and a fit's rim (red: fitted, blue: refused) over both images,
/// side by side, into <dir>/fit_<seed>_<start>.png.
void dump_fit(const char* dir, int seed, int k, OpeningFitter& fitter, const cv::Mat& left,
              const cv::Mat& right, const OpeningShape& shape, const testing::Cup& cup,
              const OpeningFit& fit) {
  cv::Mat pair, out;
  cv::hconcat(left, right, pair);
  cv::cvtColor(pair, out, cv::COLOR_GRAY2BGR);
  auto draw = [&](const cv::Matx44d& T, double scale, const cv::Scalar& colour) {
    std::vector<cv::Point2d> l, r;
    fitter.project(shape, T, l, r, scale);
    for (size_t i = 0; i < l.size(); ++i) {
      const size_t j = (i + 1) % l.size();
      cv::line(out, l[i], l[j], colour, 1, cv::LINE_AA);
      cv::line(out, r[i] + cv::Point2d(left.cols, 0), r[j] + cv::Point2d(left.cols, 0), colour, 1,
               cv::LINE_AA);
    }
  };
  draw(cup.T_world_container(), 1.0, cv::Scalar(0, 200, 0));
  draw(fit.T_world_container, fit.scale,
       fit.fitted ? cv::Scalar(0, 0, 255) : cv::Scalar(255, 0, 0));
  cv::imwrite(std::string(dir) + "/fit_" + std::to_string(seed) + "_" + std::to_string(k) + ".png",
              out);
}

FamilyResult run_family(int first, int count, int starts, bool verbose) {
  FamilyResult r;
  for (int seed = first; seed < first + count; ++seed) {
    const CupScene scene = random_cup_scene(static_cast<uint32_t>(seed));
    const Rectifier rect(scene.calib);
    const cv::Mat left = scene.render(rect, Side::kLeft, seed),
                  right = scene.render(rect, Side::kRight, seed);
    const char* dump_dir = std::getenv("STEREOFLOW_FAMILY_DUMP");
    OpeningFitter fitter(rect, scene.T_world_camera);
    fitter.set_images(left, right);
    const testing::Cup& cup = scene.cups[0];
    OpeningShape shape = OpeningShape::circle(cup.radius_m);
    if (env_int("STEREOFLOW_FAMILY_KNOWN_WALL", 0))
      shape.wall_m = cup.wall_m;  // the wall given, not estimated
    int right_here = 0, fitted_here = 0;
    double worst_here = 0, worst_any = 0;
    for (int k = 0; k < starts; ++k) {
      const OpeningFit fit = fitter.fit(shape, perturbed_start(cup.T_world_container(), k));
      const double e_mm = cv::norm(fit.centre_m - cup.rim_centre()) * 1000;
      const double e_deg = angle_deg(fit.axis, cup.axis());
      const bool ok = e_mm < 2.0 && e_deg < 1.0;
      ++r.fits;
      r.right += ok;
      right_here += ok;
      worst_any = std::max(worst_any, e_mm);
      if (fit.fitted) {
        ++r.fitted;
        ++fitted_here;
        r.fitted_right += ok;
        worst_here = std::max(worst_here, e_mm);
      }
      if (dump_dir && (!ok || !fit.fitted))
        dump_fit(dump_dir, seed, k, fitter, left, right, shape, cup, fit);
      if (verbose && (!ok || !fit.fitted)) {
        const cv::Vec3d cam(scene.T_world_camera(0, 3), scene.T_world_camera(1, 3),
                            scene.T_world_camera(2, 3));
        const cv::Vec3d ray = cv::normalize(cup.rim_centre() - cam);
        const double along = (fit.centre_m - cup.rim_centre()).dot(ray) * 1000;
        std::printf(
            "  seed %d start %d: %.2f mm (%.2f along the ray) %.2f deg scale %.3f quality %.2f "
            "support %.2f "
            "margin %.3f modes %d wall %.1f/%.1f fitted %d %s\n",
            seed, k, e_mm, along, e_deg, fit.scale, fit.quality, fit.stereo_support, fit.margin,
            fit.modes, fit.wall_m * 1000, cup.wall_m * 1000, fit.fitted, fit.reason.c_str());
      }
    }
    r.worst_fitted_mm = std::max(r.worst_fitted_mm, worst_here);
    std::printf(
        "seed %d: R %.1f mm wall %.1f fill %.0f%% look %s table %d mat %d ring %.0f: %d/%d right, "
        "%d fitted, worst fitted %.2f mm, worst %.2f mm\n",
        seed, cup.radius_m * 1000, cup.wall_m * 1000, 100 * cup.fill_m / cup.height_m,
        cup.printed
            ? "printed"
            : (cup.outer_albedo > 0.8 ? "white" : (cup.outer_albedo > 0.4 ? "grey" : "dark")),
        static_cast<int>(scene.table), scene.mat, scene.ring_radius_m * 1000, right_here, starts,
        fitted_here, worst_here, worst_any);
  }
  std::printf(
      "family %d..%d, %d starts: %d/%d within 2 mm and 1deg (%.1f%%); %d fitted, %d of them right; "
      "worst fitted error %.2f mm\n",
      first, first + count - 1, starts, r.right, r.fits, 100.0 * r.right / std::max(1, r.fits),
      r.fitted, r.fitted_right, r.worst_fitted_mm);
  return r;
}

// The trust bar on a few tuning members: no fit reported as fitted is more than 5 mm off.
// The share within 2 mm and 1° is asserted at its current level (2/3; the 95 % bar is the
// held-out test's and is not reached yet: the misses are axis errors of 1–3°).
TEST(OpeningFitFamily, TuningMembersFittedWithinTheTrustBar) {
  const FamilyResult r =
      run_family(env_int("STEREOFLOW_FAMILY_FIRST", 0), env_int("STEREOFLOW_FAMILY_COUNT", 4),
                 env_int("STEREOFLOW_FAMILY_STARTS", 3), true);
  EXPECT_LT(r.worst_fitted_mm, 5.0);
  EXPECT_GE(r.right, 0.6 * r.fits);
}

TEST(OpeningFitFamily, HeldOutMembers) {
  if (env_int("STEREOFLOW_EXTENDED", 0) == 0)
    GTEST_SKIP() << "set STEREOFLOW_EXTENDED=1 (about a minute per 10 members)";
  const FamilyResult r = run_family(1000, env_int("STEREOFLOW_FAMILY_COUNT", 30), 20, true);
  EXPECT_GE(r.right, 0.95 * r.fits);
  EXPECT_LT(r.worst_fitted_mm, 5.0);
}

}  // namespace
}  // namespace stereoflow
