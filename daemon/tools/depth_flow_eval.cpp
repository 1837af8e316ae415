#include "daemon/tools/depth_flow_eval.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <ostream>
#include <set>

#include <Eigen/Geometry>

#include "daemon/core/input_error.hpp"
#include "daemon/io/csv.hpp"
#include "daemon/io/sequence.hpp"
#include "daemon/sim/walking_scene.hpp"

namespace stereoflow {
namespace fs = std::filesystem;
namespace {

struct RigRow {
  int64_t t_ns;
  cv::Matx44d T;
};

std::map<int64_t, RigRow> read_rig(const fs::path& path) {
  CsvReader csv(path, {"index", "t_ns", "x", "y", "z", "qw", "qx", "qy", "qz"});
  std::map<int64_t, RigRow> rows;
  std::vector<std::string> f;
  while (csv.next(f)) {
    if (f.size() < 9) throw InputError(csv.where(), "expected 9 columns");
    const Eigen::Quaterniond q(csv.to_double(f[5], "qw"), csv.to_double(f[6], "qx"),
                               csv.to_double(f[7], "qy"), csv.to_double(f[8], "qz"));
    const Eigen::Matrix3d R = q.normalized().toRotationMatrix();
    cv::Matx44d T = cv::Matx44d::eye();
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) T(r, c) = R(r, c);
    T(0, 3) = csv.to_double(f[2], "x");
    T(1, 3) = csv.to_double(f[3], "y");
    T(2, 3) = csv.to_double(f[4], "z");
    rows[csv.to_int(f[0], "index")] = {csv.to_int(f[1], "t_ns"), T};
  }
  return rows;
}

struct PersonRow {
  int id;
  cv::Vec3d pos_cam, vel_cam, vel_world;
  int visible_px;
};

std::map<int64_t, std::vector<PersonRow>> read_objects(const fs::path& path) {
  CsvReader csv(path, {"index", "t_ns", "id", "x", "y", "z", "vx", "vy", "vz", "cam_x", "cam_y",
                       "cam_z", "cam_vx", "cam_vy", "cam_vz", "visible_px"});
  std::map<int64_t, std::vector<PersonRow>> rows;
  std::vector<std::string> f;
  while (csv.next(f)) {
    if (f.size() < 16) throw InputError(csv.where(), "expected 16 columns");
    PersonRow p;
    p.id = static_cast<int>(csv.to_int(f[2], "id"));
    p.vel_world = {csv.to_double(f[6], "vx"), csv.to_double(f[7], "vy"), csv.to_double(f[8], "vz")};
    p.pos_cam = {csv.to_double(f[9], "cam_x"), csv.to_double(f[10], "cam_y"),
                 csv.to_double(f[11], "cam_z")};
    p.vel_cam = {csv.to_double(f[12], "cam_vx"), csv.to_double(f[13], "cam_vy"),
                 csv.to_double(f[14], "cam_vz")};
    p.visible_px = static_cast<int>(csv.to_int(f[15], "visible_px"));
    rows[csv.to_int(f[0], "index")].push_back(p);
  }
  return rows;
}

std::string frame_name(int64_t index) {
  char name[32];
  std::snprintf(name, sizeof(name), "%06lld.png", static_cast<long long>(index));
  return name;
}

}  // namespace

void accumulate_scene_flow(const cv::Mat& disparity, const cv::Mat& flow, const cv::Mat& flow_valid,
                           const DepthFlowField* field, const cv::Mat& truth_disp,
                           const cv::Mat& truth_disp_prev, const cv::Mat& truth_flow,
                           const cv::Mat& truth_flow_valid, const DisparityGeometry& g,
                           const OutlierRule& rule, SceneFlowStats& s) {
  if (disparity.size() != truth_disp.size())
    throw InputError("accumulate_scene_flow", "estimate and truth sizes differ");
  const bool with_flow = !flow.empty() && !truth_flow.empty();
  for (int v = 0; v < truth_disp.rows; ++v) {
    for (int u = 0; u < truth_disp.cols; ++u) {
      const float td = truth_disp.at<float>(v, u);
      if (td <= 0.f) continue;
      ++s.d1_truth;
      const float d = disparity.at<float>(v, u);
      bool d1_out = false;
      if (d > 0.f) {
        ++s.d1_n;
        d1_out = rule.is_outlier(std::fabs(d - td), td);
        s.d1_out += d1_out;
      }
      if (!with_flow || !truth_flow_valid.at<uint8_t>(v, u)) continue;
      const float tdp = truth_disp_prev.at<float>(v, u);
      const cv::Vec2f tf = truth_flow.at<cv::Vec2f>(v, u);
      ++s.fl_truth;
      ++s.sf_truth;
      bool fl_out = false;
      if (flow_valid.at<uint8_t>(v, u)) {
        const cv::Vec2f f = flow.at<cv::Vec2f>(v, u);
        ++s.fl_n;
        fl_out = rule.is_outlier(cv::norm(f - tf), cv::norm(tf));
        s.fl_out += fl_out;
      }
      if (!field || !field->valid.at<uint8_t>(v, u) || tdp <= 0.f) continue;
      const cv::Vec3f mv = field->motion_px.at<cv::Vec3f>(v, u);
      const float dp = d - mv[2];
      ++s.d2_n;
      const bool d2_out = rule.is_outlier(std::fabs(dp - tdp), tdp);
      s.d2_out += d2_out;
      ++s.sf_n;
      s.sf_out += (d1_out || d2_out || fl_out);
      const cv::Vec3f t1 = g.triangulate(static_cast<float>(u), static_cast<float>(v), td);
      const cv::Vec3f t0 =
          g.triangulate(static_cast<float>(u) + tf[0], static_cast<float>(v) + tf[1], tdp);
      const cv::Vec3f est =
          field->position_m.at<cv::Vec3f>(v, u) - field->prev_position_m.at<cv::Vec3f>(v, u);
      s.epe3d_sum_m += cv::norm(est - (t1 - t0));
      ++s.epe3d_n;
    }
  }
}

double bad_pixel_rate(const cv::Mat& disparity, const cv::Mat& truth, double threshold_px,
                      bool invalid_is_bad, double* density) {
  if (disparity.size() != truth.size() || disparity.type() != CV_32F || truth.type() != CV_32F)
    throw InputError("bad_pixel_rate", "need CV_32F maps of the same size");
  int64_t n = 0, bad = 0, with = 0;
  for (int v = 0; v < truth.rows; ++v)
    for (int u = 0; u < truth.cols; ++u) {
      const float t = truth.at<float>(v, u);
      if (t <= 0.f) continue;
      const float d = disparity.at<float>(v, u);
      if (d > 0.f) {
        ++with;
        ++n;
        bad += std::fabs(d - t) > threshold_px;
      } else if (invalid_is_bad) {
        ++n;
        ++bad;
      }
    }
  int64_t total = 0;
  for (int v = 0; v < truth.rows; ++v)
    for (int u = 0; u < truth.cols; ++u) total += truth.at<float>(v, u) > 0.f;
  if (density) *density = total ? static_cast<double>(with) / static_cast<double>(total) : 0.0;
  return n ? static_cast<double>(bad) / static_cast<double>(n) : 0.0;
}

DepthFlowEvalReport evaluate_depth_flow(const fs::path& dir, const DepthFlowEvalOptions& opt,
                                        std::ostream* log) {
  const Sequence seq = open_sequence(dir);
  const Rectifier rect(seq.calib);
  const auto rig = read_rig(dir / "truth_rig.csv");
  // The odometry fed to the pipeline: what the base reported (noise, latency) when the sequence
  // has it, else the true base pose.
  const fs::path odometry_file =
      fs::exists(dir / "odometry.csv") ? dir / "odometry.csv" : dir / "truth_rig.csv";
  const auto reported = read_rig(odometry_file);
  const auto people = read_objects(dir / "truth_objects.csv");
  DepthFlowPipeline::Params pp = opt.pipeline;
  pp.ego_motion.T_base_rect = base_from_rectified(rect);
  if (!opt.use_odometry) pp.ego_motion.source = EgoMotion::Source::kEstimated;
  const DisparityGeometry geometry = geometry_of(rect);
  DepthFlowPipeline pipeline(geometry, pp);
  EgoMotion truth_ego(geometry, pp.ego_motion);
  Odometry odometry(1024);

  DepthFlowEvalReport rep;
  cv::Mat raw_l, raw_r, left, right, tdisp, tdisp_prev, tflow, tflow_valid;
  DepthFlowFrame frame;
  std::vector<double> vel_errors;
  std::map<int, std::set<int>> matched_ids;
  std::map<int, int> confirmed_since;  // track id -> frames seen confirmed
  double ms_sum = 0.0;
  const double image_area = static_cast<double>(seq.calib.image_size.area());
  if (log)
    *log << "index,t_ns,valid_px,detections,objects,ego_source,ego_inliers,avoid_x,avoid_z,avoid_"
            "mag\n";
  cv::Matx44d prev_T = cv::Matx44d::eye();
  for (size_t fi = 0; fi < seq.frames.size(); ++fi) {
    if (opt.max_frames >= 0 && static_cast<int>(fi) >= opt.max_frames) break;
    const SequenceFrame& sf = seq.frames[fi];
    read_gray(dir / sf.left, raw_l, seq.calib.image_size);
    read_gray(dir / sf.right, raw_r, seq.calib.image_size);
    rect.rectify(Side::kLeft, raw_l, left);
    rect.rectify(Side::kRight, raw_r, right);
    const auto rig_it = rig.find(sf.index);
    if (rig_it == rig.end())
      throw InputError((dir / "truth_rig.csv").string(),
                       "no row for frame " + std::to_string(sf.index));
    if (opt.use_odometry) {
      const auto odo_it = reported.find(sf.index);
      if (odo_it == reported.end())
        throw InputError(odometry_file.string(), "no row for frame " + std::to_string(sf.index));
      odometry.add_pose(sf.t_left_ns, odo_it->second.T);
    }
    const auto t0 = std::chrono::steady_clock::now();
    pipeline.process(left, right, sf.t_left_ns, opt.use_odometry ? &odometry : nullptr, frame);
    ms_sum +=
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    ++rep.frames;

    const std::string name = frame_name(sf.index);
    read_disparity_png(dir / "truth_disp" / name, tdisp);
    if (frame.has_flow) {
      read_disparity_png(dir / "truth_disp_prev" / name, tdisp_prev);
      read_flow_png(dir / "truth_flow" / name, tflow, tflow_valid);
      accumulate_scene_flow(frame.disparity_px, frame.flow_px, frame.flow_valid, &frame.field,
                            tdisp, tdisp_prev, tflow, tflow_valid, geometry, opt.rule,
                            rep.scene_flow);
      // Ego-motion accuracy against the true rig motion.
      if (frame.relative.has_motion) {
        const RigidMotion truth = truth_ego.from_poses(prev_T, rig_it->second.T);
        rep.ego_translation_error_m += cv::norm(frame.relative.motion.t - truth.t);
        rep.ego_rotation_error_deg += rotation_angle_deg(frame.relative.motion.R.t() * truth.R);
        ++rep.ego_frames;
        rep.ego_estimated_frames += frame.relative.estimated;
        rep.ego_refined_frames += frame.relative.refined;
        if (frame.relative.has_odometry) {
          const RigidMotion& odo = frame.relative.odometry_motion;
          rep.odometry_translation_error_m += cv::norm(odo.t - truth.t);
          rep.odometry_rotation_error_deg += rotation_angle_deg(odo.R.t() * truth.R);
          ++rep.odometry_frames;
        }
      }
    } else {
      accumulate_scene_flow(frame.disparity_px, cv::Mat(), cv::Mat(), nullptr, tdisp, cv::Mat(),
                            cv::Mat(), cv::Mat(), geometry, opt.rule, rep.scene_flow);
    }
    prev_T = rig_it->second.T;

    // Detection, velocity and false positives.
    std::vector<uint8_t> object_matched(frame.objects.size(), 0);
    for (TrackedObject& o : frame.objects) confirmed_since[o.id] += o.confirmed;
    const auto pit = people.find(sf.index);
    bool duplicate = false;
    if (pit != people.end()) {
      for (const PersonRow& p : pit->second) {
        const bool visible = p.visible_px >= opt.min_visible_fraction * image_area;
        const bool moving = cv::norm(p.vel_world) > opt.min_moving_speed_mps;
        // Every object within the gate of a person is that person's, not a false track; the
        // nearest one is scored for detection and velocity.
        int best = -1, within = 0;
        double best_d = opt.match_gate_m;
        for (size_t k = 0; k < frame.objects.size(); ++k) {
          const double dist = cv::norm(cv::Vec3d(frame.objects[k].position_m) - p.pos_cam);
          if (dist >= opt.match_gate_m) continue;
          object_matched[k] = 1;
          ++within;
          if (dist < best_d) {
            best_d = dist;
            best = static_cast<int>(k);
          }
        }
        duplicate = duplicate || within > 1;
        if (!visible || !moving || !frame.has_flow) continue;
        ++rep.person_frames;
        for (const MovingObject& d : frame.detections)
          if (cv::norm(cv::Vec3d(d.centroid_m) - p.pos_cam) < opt.match_gate_m) {
            ++rep.raw_detected_frames;
            break;
          }
        if (best < 0) continue;
        ++rep.detected_frames;
        const TrackedObject& o = frame.objects[static_cast<size_t>(best)];
        matched_ids[p.id].insert(o.id);
        if (confirmed_since[o.id] > opt.velocity_warmup_frames)
          vel_errors.push_back(cv::norm(cv::Vec3d(o.velocity_mps) - p.vel_cam));
      }
    }
    if (!frame.objects.empty()) ++rep.frames_with_objects;
    if (std::find(object_matched.begin(), object_matched.end(), 0) != object_matched.end())
      ++rep.frames_with_unmatched;
    rep.frames_with_duplicates += duplicate;
    if (log)
      *log << sf.index << ',' << sf.t_left_ns << ',' << frame.field.n_valid << ','
           << frame.detections.size() << ',' << frame.objects.size() << ','
           << (frame.relative.estimated ? "estimated" : "odometry") << ',' << frame.relative.inliers
           << ',' << frame.avoidance.direction[0] << ',' << frame.avoidance.direction[2] << ','
           << frame.avoidance.magnitude << '\n';
  }
  rep.mean_ms_per_frame = rep.frames ? ms_sum / rep.frames : 0.0;
  if (rep.ego_frames) {
    rep.ego_translation_error_m /= rep.ego_frames;
    rep.ego_rotation_error_deg /= rep.ego_frames;
  }
  if (rep.odometry_frames) {
    rep.odometry_translation_error_m /= rep.odometry_frames;
    rep.odometry_rotation_error_deg /= rep.odometry_frames;
  }
  rep.velocity_samples = static_cast<int>(vel_errors.size());
  if (!vel_errors.empty()) {
    double sum = 0;
    int within = 0;
    for (double e : vel_errors) {
      sum += e;
      within += e <= 0.2;
    }
    rep.velocity_error_mean_mps = sum / static_cast<double>(vel_errors.size());
    rep.velocity_within_0_2 = static_cast<double>(within) / static_cast<double>(vel_errors.size());
    std::nth_element(vel_errors.begin(),
                     vel_errors.begin() + static_cast<std::ptrdiff_t>(vel_errors.size() / 2),
                     vel_errors.end());
    rep.velocity_error_median_mps = vel_errors[vel_errors.size() / 2];
  }
  for (const auto& [id, ids] : matched_ids) rep.id_switches[id] = static_cast<int>(ids.size());
  return rep;
}

WalkingFamilyReport evaluate_walking_family(uint32_t first_seed, int count, int frames,
                                            const fs::path& work_dir,
                                            const DepthFlowEvalOptions& options,
                                            std::ostream* progress) {
  if (count < 1 || frames < 2)
    throw InputError("walking family", "need at least one member of two frames");
  WalkingFamilyReport rep;
  for (int k = 0; k < count; ++k) {
    const uint32_t seed = first_seed + static_cast<uint32_t>(k);
    WalkingFamilyReport::Member m;
    m.scene = walking_family_member(seed, frames);
    const fs::path dir = work_dir / ("member_" + std::to_string(seed));
    fs::remove_all(dir);
    write_walking_sequence(WalkingScene(m.scene), dir);
    const WalkingFamilyKind kind = walking_family_kind(seed);
    for (int mode = 0; mode < 2; ++mode) {
      DepthFlowEvalOptions o = options;
      o.use_odometry = mode == 0;
      const DepthFlowEvalReport& r = m.mode[mode] = evaluate_depth_flow(dir, o, nullptr);
      WalkingFamilyReport::Totals& t = rep.totals[mode];
      if (kind == WalkingFamilyKind::kStatic) {
        t.static_frames += r.frames;
        t.static_false += r.frames_with_unmatched;
      } else if (kind == WalkingFamilyKind::kSlow) {
        t.slow_frames += r.frames;
        t.slow_false += r.frames_with_unmatched;
      } else {
        t.person_frames += r.person_frames;
        t.detected += r.detected_frames;
        t.velocity_samples += r.velocity_samples;
        t.velocity_error_sum_mps += r.velocity_error_mean_mps * r.velocity_samples;
      }
    }
    fs::remove_all(dir);
    if (progress) {
      const WalkingSceneParams& s = m.scene;
      *progress << "member " << seed << " " << walking_family_kind_name(kind) << " people "
                << s.people << " accel " << s.robot_accel_mps2 << " m/s^2 vibration_px "
                << s.vibration_px << " poster " << s.untextured_poster << " stripes "
                << s.repetitive_wall << " lighting " << s.lighting_change << " odometry_noise "
                << s.odometry_noise_m * 1e3 << " mm " << s.odometry_noise_deg << " deg latency "
                << s.odometry_latency_s * 1e3 << " ms";
      for (int mode = 0; mode < 2; ++mode) {
        const DepthFlowEvalReport& r = m.mode[mode];
        *progress << (mode == 0 ? " | odometry" : " | estimated") << ": false "
                  << r.frames_with_unmatched << "/" << r.frames << " detected " << r.detected_frames
                  << "/" << r.person_frames << " duplicates " << r.frames_with_duplicates
                  << " velocity " << r.velocity_error_mean_mps << " ego error "
                  << r.ego_translation_error_m * 1e3 << " mm " << r.ego_rotation_error_deg
                  << " deg";
        if (mode == 0)
          *progress << " (odometry as it is " << r.odometry_translation_error_m * 1e3 << " mm "
                    << r.odometry_rotation_error_deg << " deg)";
      }
      *progress << std::endl;
    }
    rep.members.push_back(std::move(m));
  }
  return rep;
}

void print_family_report(const WalkingFamilyReport& rep, std::ostream& out) {
  out << "members: " << rep.members.size() << "\n";
  for (int mode = 0; mode < 2; ++mode) {
    const WalkingFamilyReport::Totals& t = rep.totals[mode];
    const std::string m = mode == 0 ? "odometry" : "estimated";
    auto bar = [&](bool ok) { return ok ? " (bar met)" : " (BAR MISSED)"; };
    out << m << "_false_track_static: " << t.static_false_rate() << " of " << t.static_frames
        << " frames" << bar(t.static_false_rate() <= 0.01) << "\n"
        << m << "_false_track_slow: " << t.slow_false_rate() << " of " << t.slow_frames << " frames"
        << bar(t.slow_false_rate() <= 0.01) << "\n"
        << m << "_detection_rate: " << t.detection_rate() << " of " << t.person_frames
        << " person-frames" << bar(t.detection_rate() >= 0.95) << "\n"
        << m << "_velocity_error_mps: " << t.velocity_error_mps() << " over " << t.velocity_samples
        << " samples" << bar(t.velocity_error_mps() <= 0.2) << "\n";
  }
}

void print_report(const DepthFlowEvalReport& r, std::ostream& out) {
  const SceneFlowStats& s = r.scene_flow;
  out << "frames: " << r.frames << "\n"
      << "D1_outliers: " << s.d1() << "\nD1_density: " << s.d1_density() << "\n"
      << "D2_outliers: " << s.d2() << "\n"
      << "Fl_outliers: " << s.fl() << "\nFl_density: " << s.fl_density() << "\n"
      << "SF_outliers: " << s.sf() << "\nSF_density: " << s.sf_density() << "\n"
      << "EPE3D_m: " << s.epe3d_m() << "\n"
      << "person_frames: " << r.person_frames << "\n"
      << "detection_rate: " << r.detection_rate() << "\n"
      << "raw_detection_rate: "
      << (r.person_frames ? static_cast<double>(r.raw_detected_frames) / r.person_frames : 1.0)
      << "\n"
      << "velocity_samples: " << r.velocity_samples << "\n"
      << "velocity_error_mean_mps: " << r.velocity_error_mean_mps << "\n"
      << "velocity_error_median_mps: " << r.velocity_error_median_mps << "\n"
      << "velocity_within_0.2: " << r.velocity_within_0_2 << "\n"
      << "frames_with_objects: " << r.frames_with_objects << "\n"
      << "frames_without_objects_rate: " << r.static_rate() << "\n"
      << "frames_with_unmatched_objects: " << r.frames_with_unmatched << "\n"
      << "frames_with_duplicate_tracks: " << r.frames_with_duplicates << "\n"
      << "false_track_rate: " << r.false_track_rate() << "\n"
      << "ego_frames: " << r.ego_frames << " (estimated " << r.ego_estimated_frames
      << ", refined odometry " << r.ego_refined_frames << ")\n"
      << "ego_translation_error_m: " << r.ego_translation_error_m << "\n"
      << "ego_rotation_error_deg: " << r.ego_rotation_error_deg << "\n"
      << "odometry_translation_error_m: " << r.odometry_translation_error_m << "\n"
      << "odometry_rotation_error_deg: " << r.odometry_rotation_error_deg << "\n"
      << "mean_ms_per_frame: " << r.mean_ms_per_frame << "\n";
  for (const auto& [id, n] : r.id_switches) out << "person_" << id << "_track_ids: " << n << "\n";
}

}  // namespace stereoflow
