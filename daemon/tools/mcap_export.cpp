#include "daemon/tools/mcap_export.hpp"

#include <cctype>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <limits>
#include <sstream>

#include <yaml-cpp/yaml.h>

#include "daemon/core/input_error.hpp"
#include "daemon/io/foxglove_fields.hpp"
#include "daemon/io/mcap_writer.hpp"
#include "daemon/io/sequence.hpp"
#include "daemon/tools/results_io.hpp"
#include "descriptor_set.hpp"
#include "foxglove/CameraCalibration.pb.h"
#include "foxglove/CompressedImage.pb.h"
#include "foxglove/FrameTransform.pb.h"
#include "foxglove/PointCloud.pb.h"
#include "foxglove/RawImage.pb.h"
#include "stereoflow/v1/flow.pb.h"

namespace stereoflow {
namespace fs = std::filesystem;
namespace {

void json_node(const YAML::Node& n, std::string& out) {
  switch (n.Type()) {
    case YAML::NodeType::Map: {
      out += '{';
      bool first = true;
      for (const auto& kv : n) {
        if (!first) out += ',';
        first = false;
        json_node(YAML::Node(kv.first.as<std::string>()), out);
        out += ':';
        json_node(kv.second, out);
      }
      out += '}';
      break;
    }
    case YAML::NodeType::Sequence: {
      out += '[';
      for (size_t i = 0; i < n.size(); ++i) {
        if (i) out += ',';
        json_node(n[i], out);
      }
      out += ']';
      break;
    }
    case YAML::NodeType::Scalar: {
      const std::string& s = n.Scalar();
      if (n.Tag() != "!") {  // plain scalars: numbers and booleans stay unquoted
        if (s == "true" || s == "false") {
          out += s;
          return;
        }
        char* end = nullptr;
        std::strtod(s.c_str(), &end);
        if (!s.empty() && end == s.c_str() + s.size() &&
            s.find_first_not_of("0123456789+-.eE") == std::string::npos) {
          out += s;
          return;
        }
      }
      out += '"';
      for (unsigned char c : s) {
        if (c == '"' || c == '\\') {
          out += '\\';
          out += static_cast<char>(c);
        } else if (c < 0x20) {
          char buf[8];
          std::snprintf(buf, sizeof(buf), "\\u%04x", c);
          out += buf;
        } else {
          out += static_cast<char>(c);
        }
      }
      out += '"';
      break;
    }
    default:
      out += "null";
  }
}

void set_time(google::protobuf::Timestamp* ts, int64_t t_ns) { foxglove_set_time(ts, t_ns); }

foxglove::CameraCalibration calibration(const StereoCalibration& c, int side) {
  foxglove::CameraCalibration m;
  m.set_frame_id(side == 0 ? "camera_left" : "camera_right");
  m.set_width(static_cast<uint32_t>(c.image_size.width));
  m.set_height(static_cast<uint32_t>(c.image_size.height));
  m.set_distortion_model(c.model == LensModel::kFisheye ? "kannala_brandt" : "plumb_bob");
  const cv::Mat& D = side == 0 ? c.D1 : c.D2;
  for (int i = 0; i < static_cast<int>(D.total()); ++i) m.add_d(D.at<double>(i));
  const cv::Matx33d& K = side == 0 ? c.K1 : c.K2;
  for (int i = 0; i < 9; ++i) m.add_k(K.val[i]);
  // The images are the cameras' own (unrectified): R is the identity and P = [K | 0].
  for (int i = 0; i < 9; ++i) m.add_r(i % 4 == 0 ? 1.0 : 0.0);
  for (int r = 0; r < 3; ++r) {
    for (int k = 0; k < 3; ++k) m.add_p(K(r, k));
    m.add_p(0.0);
  }
  return m;
}

std::string read_file(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  if (!in) throw InputError(p.string(), "cannot read");
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

std::string image_format(const fs::path& p) {
  std::string ext = p.extension().string();
  for (auto& ch : ext) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
  if (ext == ".png") return "png";
  if (ext == ".jpg" || ext == ".jpeg") return "jpeg";
  throw InputError(p.string(),
                   "frames must be .png or .jpg to be exported as compressed images "
                   "(use --raw-images)");
}

}  // namespace

std::string yaml_to_json(const std::string& yaml_text) {
  std::string out;
  json_node(YAML::Load(yaml_text), out);
  return out;
}

McapExportStats export_mcap(const fs::path& seq_dir, const fs::path& out,
                            const McapExportOptions& options,
                            const std::function<void(int64_t, int64_t)>& progress) {
  const Sequence seq = open_sequence(seq_dir);
  std::vector<ResultRow> results;
  if (!options.results_dir.empty()) results = read_results(options.results_dir / "results.csv");

  McapWriter::Options wo;
  wo.chunk_bytes = options.chunk_bytes;
  McapWriter w(out, wo);
  McapExportStats stats;
  auto schema = [&](const std::string& name) {
    return w.add_schema(name, "protobuf", file_descriptor_set(name));
  };
  auto put = [&](uint16_t channel, const std::string& topic, uint32_t sequence, int64_t t_ns,
                 const std::string& data) {
    const uint64_t t = static_cast<uint64_t>(std::max<int64_t>(0, t_ns));
    w.write(channel, sequence, t, t, data);
    ++stats.per_topic[topic];
  };

  const char* image_type = options.raw_images ? "foxglove.RawImage" : "foxglove.CompressedImage";
  const uint16_t s_image = schema(image_type);
  const uint16_t s_calib = schema("foxglove.CameraCalibration");
  const uint16_t s_tf = schema("foxglove.FrameTransform");
  const std::string topics[2][2] = {{"/camera/left/image", "/camera/left/calibration"},
                                    {"/camera/right/image", "/camera/right/calibration"}};
  uint16_t c_image[2], c_calib[2];
  for (int side = 0; side < 2; ++side) {
    c_image[side] = w.add_channel(s_image, topics[side][0], "protobuf");
    c_calib[side] = w.add_channel(s_calib, topics[side][1], "protobuf");
  }
  const uint16_t c_tf = w.add_channel(s_tf, "/tf", "protobuf");

  // The control requests (control.yaml) as JSON, one message per entry at its time.
  std::vector<std::pair<int64_t, std::string>> control;
  if (fs::exists(seq_dir / "control.yaml")) {
    const YAML::Node doc = YAML::LoadFile((seq_dir / "control.yaml").string());
    if (doc.IsSequence()) {
      for (const auto& entry : doc) {
        std::string json;
        json_node(entry, json);
        control.emplace_back(entry["t_ns"] ? entry["t_ns"].as<int64_t>() : 0, std::move(json));
      }
    }
  }
  uint16_t c_control = 0;
  if (!control.empty()) {
    const uint16_t s =
        w.add_schema("stereoflow.ControlEntry", "jsonschema",
                     R"({"type":"object","properties":{"t_ns":{"type":"integer"}}})");
    c_control = w.add_channel(s, "/control", "json");
  }
  uint16_t c_summary = 0, c_points = 0;
  if (!results.empty()) {
    c_summary = w.add_channel(schema("stereoflow.v1.FlowSummaryMsg"), "/flow/summary", "protobuf");
    c_points = w.add_channel(schema("foxglove.PointCloud"), "/flow/points", "protobuf");
  }

  const StereoCalibration& calib = seq.calib;
  foxglove::CameraCalibration cal[2] = {calibration(calib, 0), calibration(calib, 1)};
  foxglove::FrameTransform world_left, left_right;
  foxglove_set_transform(&world_left, "world", "camera_left", calib.T_world_camera);
  foxglove_set_transform(&left_right, "camera_left", "camera_right",
                         T_left_right(calib.R, calib.T));

  size_t next_control = 0, next_result = 0;
  std::string buf;
  cv::Mat gray;
  foxglove::CompressedImage compressed;
  foxglove::RawImage raw;
  stereoflow::v1::FlowSummaryMsg summary;
  foxglove::PointCloud cloud;
  const int64_t total = static_cast<int64_t>(seq.frames.size());
  for (int64_t k = 0; k < total; ++k) {
    const SequenceFrame& f = seq.frames[static_cast<size_t>(k)];
    // Everything due by this left frame's time, in time order.
    while (next_control < control.size() && control[next_control].first <= f.t_left_ns) {
      put(c_control, "/control", static_cast<uint32_t>(next_control), control[next_control].first,
          control[next_control].second);
      ++next_control;
    }
    for (auto* tf : {&world_left, &left_right}) {
      set_time(tf->mutable_timestamp(), f.t_left_ns);
      tf->SerializeToString(&buf);
      put(c_tf, "/tf", static_cast<uint32_t>(k), f.t_left_ns, buf);
    }
    for (int side = 0; side < 2; ++side) {
      const fs::path p = seq_dir / (side == 0 ? f.left : f.right);
      const int64_t t = side == 0 ? f.t_left_ns : f.t_right_ns;
      const std::string frame_id = side == 0 ? "camera_left" : "camera_right";
      if (options.raw_images) {
        read_gray(p, gray, calib.image_size);
        set_time(raw.mutable_timestamp(), t);
        raw.set_frame_id(frame_id);
        raw.set_width(static_cast<uint32_t>(gray.cols));
        raw.set_height(static_cast<uint32_t>(gray.rows));
        raw.set_encoding("mono8");
        raw.set_step(static_cast<uint32_t>(gray.cols));
        raw.mutable_data()->assign(reinterpret_cast<const char*>(gray.data), gray.total());
        raw.SerializeToString(&buf);
      } else {
        set_time(compressed.mutable_timestamp(), t);
        compressed.set_frame_id(frame_id);
        compressed.set_format(image_format(p));
        *compressed.mutable_data() = read_file(p);
        compressed.SerializeToString(&buf);
      }
      put(c_image[side], topics[side][0], static_cast<uint32_t>(f.index), t, buf);
      set_time(cal[side].mutable_timestamp(), t);
      cal[side].SerializeToString(&buf);
      put(c_calib[side], topics[side][1], static_cast<uint32_t>(f.index), t, buf);
    }
    // The results of left frames up to this one.
    const int64_t next_t = k + 1 < total ? seq.frames[static_cast<size_t>(k + 1)].t_left_ns
                                         : std::numeric_limits<int64_t>::max();
    while (next_result < results.size() && results[next_result].t_ns < next_t) {
      const ResultRow& r = results[next_result++];
      summary.Clear();
      summary.mutable_header()->set_sequence(static_cast<uint64_t>(r.index));
      summary.mutable_header()->set_t_left_ns(r.t_ns);
      summary.mutable_header()->set_frame_id("world");
      auto* s = summary.mutable_summary();
      s->set_flow(r.flow);
      s->set_n_points(static_cast<uint32_t>(r.n_points));
      if (r.flow) {
        s->mutable_avg()->set_x(r.avg[0]);
        s->mutable_avg()->set_y(r.avg[1]);
        s->mutable_avg()->set_z(r.avg[2]);
      }
      summary.SerializeToString(&buf);
      put(c_summary, "/flow/summary", static_cast<uint32_t>(r.index), r.t_ns, buf);
      char name[32];
      std::snprintf(name, sizeof(name), "%06lld.csv", static_cast<long long>(r.index));
      const fs::path pts = options.results_dir / "points" / name;
      if (!fs::exists(pts)) continue;
      const auto points = read_points_csv(pts);
      cloud.Clear();
      set_time(cloud.mutable_timestamp(), r.t_ns);
      cloud.set_frame_id("world");
      cloud.mutable_pose()->mutable_orientation()->set_w(1.0);
      cloud.set_point_stride(12);
      const char* axes[3] = {"x", "y", "z"};
      for (int a = 0; a < 3; ++a) {
        auto* fld = cloud.add_fields();
        fld->set_name(axes[a]);
        fld->set_offset(static_cast<uint32_t>(4 * a));
        fld->set_type(foxglove::PackedElementField::FLOAT32);
      }
      cloud.mutable_data()->assign(reinterpret_cast<const char*>(points.data()),
                                   points.size() * sizeof(cv::Point3f));
      cloud.SerializeToString(&buf);
      put(c_points, "/flow/points", static_cast<uint32_t>(r.index), r.t_ns, buf);
    }
    if (progress) progress(k + 1, total);
  }
  for (; next_control < control.size(); ++next_control)
    put(c_control, "/control", static_cast<uint32_t>(next_control), control[next_control].first,
        control[next_control].second);
  w.close();
  stats.messages = w.message_count();
  stats.chunks = w.chunk_count();
  return stats;
}

}  // namespace stereoflow
