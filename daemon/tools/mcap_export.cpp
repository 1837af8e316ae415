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

namespace {

// The control requests (control.yaml) as JSON, one entry per request with its time.
std::vector<std::pair<int64_t, std::string>> read_control(const fs::path& seq_dir) {
  std::vector<std::pair<int64_t, std::string>> control;
  if (!fs::exists(seq_dir / "control.yaml")) return control;
  const YAML::Node doc = YAML::LoadFile((seq_dir / "control.yaml").string());
  if (!doc.IsSequence()) return control;
  for (const auto& entry : doc) {
    std::string json;
    json_node(entry, json);
    control.emplace_back(entry["t_ns"] ? entry["t_ns"].as<int64_t>() : 0, std::move(json));
  }
  return control;
}

// One export: the writer, its channels, and the messages reused from frame to frame.
class Exporter {
 public:
  Exporter(const fs::path& seq_dir, const Sequence& seq, const fs::path& out,
           const McapExportOptions& options)
      : seq_dir_(seq_dir),
        seq_(seq),
        options_(options),
        results_(options.results_dir.empty() ? std::vector<ResultRow>{}
                                             : read_results(options.results_dir / "results.csv")),
        control_(read_control(seq_dir)),
        w_(out, writer_options(options)) {
    add_channels();
    const StereoCalibration& calib = seq.calib;
    cal_[0] = calibration(calib, 0);
    cal_[1] = calibration(calib, 1);
    foxglove_set_transform(&world_left_, "world", "camera_left", calib.T_world_camera);
    foxglove_set_transform(&left_right_, "camera_left", "camera_right",
                           T_left_right(calib.R, calib.T));
  }

  McapExportStats run(const std::function<void(int64_t, int64_t)>& progress) {
    const int64_t total = static_cast<int64_t>(seq_.frames.size());
    for (int64_t k = 0; k < total; ++k) {
      const SequenceFrame& f = seq_.frames[static_cast<size_t>(k)];
      // Everything due by this left frame's time, in time order.
      control_until(f.t_left_ns);
      frame(k, f);
      // The results of left frames up to this one.
      const int64_t next_t = k + 1 < total ? seq_.frames[static_cast<size_t>(k + 1)].t_left_ns
                                           : std::numeric_limits<int64_t>::max();
      while (next_result_ < results_.size() && results_[next_result_].t_ns < next_t)
        result(results_[next_result_++]);
      if (progress) progress(k + 1, total);
    }
    control_until(std::numeric_limits<int64_t>::max());
    w_.close();
    stats_.messages = w_.message_count();
    stats_.chunks = w_.chunk_count();
    return stats_;
  }

 private:
  static McapWriter::Options writer_options(const McapExportOptions& o) {
    McapWriter::Options wo;
    wo.chunk_bytes = o.chunk_bytes;
    return wo;
  }

  uint16_t schema(const std::string& name) {
    return w_.add_schema(name, "protobuf", file_descriptor_set(name));
  }

  void add_channels() {
    const char* image_type = options_.raw_images ? "foxglove.RawImage" : "foxglove.CompressedImage";
    const uint16_t s_image = schema(image_type);
    const uint16_t s_calib = schema("foxglove.CameraCalibration");
    const uint16_t s_tf = schema("foxglove.FrameTransform");
    for (int side = 0; side < 2; ++side) {
      c_image_[side] = w_.add_channel(s_image, kTopics[side][0], "protobuf");
      c_calib_[side] = w_.add_channel(s_calib, kTopics[side][1], "protobuf");
    }
    c_tf_ = w_.add_channel(s_tf, "/tf", "protobuf");
    if (!control_.empty()) {
      const uint16_t s =
          w_.add_schema("stereoflow.ControlEntry", "jsonschema",
                        R"({"type":"object","properties":{"t_ns":{"type":"integer"}}})");
      c_control_ = w_.add_channel(s, "/control", "json");
    }
    if (!results_.empty()) {
      c_summary_ =
          w_.add_channel(schema("stereoflow.v1.FlowSummaryMsg"), "/flow/summary", "protobuf");
      c_points_ = w_.add_channel(schema("foxglove.PointCloud"), "/flow/points", "protobuf");
    }
  }

  void put(uint16_t channel, const std::string& topic, uint32_t sequence, int64_t t_ns,
           const std::string& data) {
    const uint64_t t = static_cast<uint64_t>(std::max<int64_t>(0, t_ns));
    w_.write(channel, sequence, t, t, data);
    ++stats_.per_topic[topic];
  }

  void control_until(int64_t t_ns) {
    for (; next_control_ < control_.size() && control_[next_control_].first <= t_ns;
         ++next_control_)
      put(c_control_, "/control", static_cast<uint32_t>(next_control_),
          control_[next_control_].first, control_[next_control_].second);
  }

  // The transforms, then each camera's image and calibration.
  void frame(int64_t k, const SequenceFrame& f) {
    for (auto* tf : {&world_left_, &left_right_}) {
      set_time(tf->mutable_timestamp(), f.t_left_ns);
      tf->SerializeToString(&buf_);
      put(c_tf_, "/tf", static_cast<uint32_t>(k), f.t_left_ns, buf_);
    }
    for (int side = 0; side < 2; ++side) {
      const fs::path p = seq_dir_ / (side == 0 ? f.left : f.right);
      const int64_t t = side == 0 ? f.t_left_ns : f.t_right_ns;
      image(p, t, side == 0 ? "camera_left" : "camera_right");
      put(c_image_[side], kTopics[side][0], static_cast<uint32_t>(f.index), t, buf_);
      set_time(cal_[side].mutable_timestamp(), t);
      cal_[side].SerializeToString(&buf_);
      put(c_calib_[side], kTopics[side][1], static_cast<uint32_t>(f.index), t, buf_);
    }
  }

  // One camera image, serialized into buf_.
  void image(const fs::path& p, int64_t t, const std::string& frame_id) {
    if (options_.raw_images) {
      read_gray(p, gray_, seq_.calib.image_size);
      set_time(raw_.mutable_timestamp(), t);
      raw_.set_frame_id(frame_id);
      raw_.set_width(static_cast<uint32_t>(gray_.cols));
      raw_.set_height(static_cast<uint32_t>(gray_.rows));
      raw_.set_encoding("mono8");
      raw_.set_step(static_cast<uint32_t>(gray_.cols));
      raw_.mutable_data()->assign(reinterpret_cast<const char*>(gray_.data), gray_.total());
      raw_.SerializeToString(&buf_);
    } else {
      set_time(compressed_.mutable_timestamp(), t);
      compressed_.set_frame_id(frame_id);
      compressed_.set_format(image_format(p));
      *compressed_.mutable_data() = read_file(p);
      compressed_.SerializeToString(&buf_);
    }
  }

  // A result row's summary and, when its points file exists, its points.
  void result(const ResultRow& r) {
    summary_.Clear();
    summary_.mutable_header()->set_sequence(static_cast<uint64_t>(r.index));
    summary_.mutable_header()->set_t_left_ns(r.t_ns);
    summary_.mutable_header()->set_frame_id("world");
    auto* s = summary_.mutable_summary();
    s->set_flow(r.flow);
    s->set_n_points(static_cast<uint32_t>(r.n_points));
    if (r.flow) {
      s->mutable_avg()->set_x(r.avg[0]);
      s->mutable_avg()->set_y(r.avg[1]);
      s->mutable_avg()->set_z(r.avg[2]);
    }
    summary_.SerializeToString(&buf_);
    put(c_summary_, "/flow/summary", static_cast<uint32_t>(r.index), r.t_ns, buf_);
    char name[32];
    std::snprintf(name, sizeof(name), "%06lld.csv", static_cast<long long>(r.index));
    const fs::path pts = options_.results_dir / "points" / name;
    if (!fs::exists(pts)) return;
    const auto points = read_points_csv(pts);
    cloud_.Clear();
    set_time(cloud_.mutable_timestamp(), r.t_ns);
    cloud_.set_frame_id("world");
    cloud_.mutable_pose()->mutable_orientation()->set_w(1.0);
    cloud_.set_point_stride(12);
    const char* axes[3] = {"x", "y", "z"};
    for (int a = 0; a < 3; ++a) {
      auto* fld = cloud_.add_fields();
      fld->set_name(axes[a]);
      fld->set_offset(static_cast<uint32_t>(4 * a));
      fld->set_type(foxglove::PackedElementField::FLOAT32);
    }
    cloud_.mutable_data()->assign(reinterpret_cast<const char*>(points.data()),
                                  points.size() * sizeof(cv::Point3f));
    cloud_.SerializeToString(&buf_);
    put(c_points_, "/flow/points", static_cast<uint32_t>(r.index), r.t_ns, buf_);
  }

  static constexpr const char* kTopics[2][2] = {
      {"/camera/left/image", "/camera/left/calibration"},
      {"/camera/right/image", "/camera/right/calibration"}};

  const fs::path& seq_dir_;
  const Sequence& seq_;
  const McapExportOptions& options_;
  // Read before the writer opens the output: a bad input leaves no file behind.
  std::vector<ResultRow> results_;
  std::vector<std::pair<int64_t, std::string>> control_;
  McapWriter w_;
  McapExportStats stats_;
  size_t next_control_ = 0, next_result_ = 0;
  uint16_t c_image_[2] = {0, 0}, c_calib_[2] = {0, 0}, c_tf_ = 0;
  uint16_t c_control_ = 0, c_summary_ = 0, c_points_ = 0;
  foxglove::CameraCalibration cal_[2];
  foxglove::FrameTransform world_left_, left_right_;
  std::string buf_;
  cv::Mat gray_;
  foxglove::CompressedImage compressed_;
  foxglove::RawImage raw_;
  stereoflow::v1::FlowSummaryMsg summary_;
  foxglove::PointCloud cloud_;
};

}  // namespace

McapExportStats export_mcap(const fs::path& seq_dir, const fs::path& out,
                            const McapExportOptions& options,
                            const std::function<void(int64_t, int64_t)>& progress) {
  const Sequence seq = open_sequence(seq_dir);
  return Exporter(seq_dir, seq, out, options).run(progress);
}

}  // namespace stereoflow
