#include "daemon/io/sequence.hpp"

#include <cerrno>
#include <cstdio>
#include <cstring>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "daemon/core/input_error.hpp"
#include "daemon/io/calibration_io.hpp"
#include "daemon/io/csv.hpp"
#include "daemon/io/path_check.hpp"

namespace stereoflow {
namespace fs = std::filesystem;

Sequence open_sequence(const fs::path& dir) {
  if (const std::string why = directory_problem(dir); !why.empty())
    throw InputError(dir.string(), why);
  Sequence seq;
  seq.dir = dir;
  seq.calib = load_calibration(dir / "calib.yaml");
  // A recorder killed while it appended a row leaves that row cut short: the sequence reads up
  // to the last whole row (whose images were written before it).
  CsvReader csv(dir / "frames.csv", {"index", "left", "right", "t_left_ns", "t_right_ns"},
                CsvReader::Tail::kTorn);
  std::vector<std::string> f;
  while (csv.next(f)) {
    SequenceFrame fr;
    fr.index = csv.to_int(f[0], "index");
    fr.left = f[1];
    fr.right = f[2];
    fr.t_left_ns = csv.to_int(f[3], "t_left_ns");
    fr.t_right_ns = csv.to_int(f[4], "t_right_ns");
    if (fr.left.empty() || fr.right.empty()) throw InputError(csv.where(), "empty image path");
    if (!seq.frames.empty()) {
      const SequenceFrame& p = seq.frames.back();
      if (fr.index <= p.index) throw InputError(csv.where(), "index does not increase");
      if (fr.t_left_ns <= p.t_left_ns)
        throw InputError(csv.where(), "t_left_ns is not strictly increasing");
      if (fr.t_right_ns <= p.t_right_ns)
        throw InputError(csv.where(), "t_right_ns is not strictly increasing");
    }
    seq.frames.push_back(std::move(fr));
  }
  if (seq.frames.empty()) throw InputError((dir / "frames.csv").string(), "no frames");
  return seq;
}

void read_gray(const fs::path& path, cv::Mat& out, cv::Size expected) {
  if (const std::string why = file_problem(path); !why.empty())
    throw InputError(path.string(), why);
  cv::Mat img = cv::imread(path.string(), cv::IMREAD_UNCHANGED);
  if (img.empty()) throw InputError(path.string(), "cannot decode image");
  if (img.depth() != CV_8U) throw InputError(path.string(), "expected an 8-bit image");
  if (expected.area() > 0 && img.size() != expected)
    throw InputError(path.string(), "image is " + std::to_string(img.cols) + "x" +
                                        std::to_string(img.rows) + ", calibration says " +
                                        std::to_string(expected.width) + "x" +
                                        std::to_string(expected.height));
  if (img.channels() == 1) {
    img.copyTo(out);
  } else if (img.channels() == 3) {
    cv::cvtColor(img, out, cv::COLOR_BGR2GRAY);
  } else if (img.channels() == 4) {
    cv::cvtColor(img, out, cv::COLOR_BGRA2GRAY);
  } else {
    throw InputError(path.string(), "unsupported channel count");
  }
}

std::vector<TruthRow> read_truth(const fs::path& path) {
  CsvReader csv(path, {"index", "t_ns", "flow", "avg_x", "avg_y", "avg_z", "n_visible"});
  std::vector<TruthRow> rows;
  std::vector<std::string> f;
  while (csv.next(f)) {
    TruthRow r;
    r.index = csv.to_int(f[0], "index");
    r.t_ns = csv.to_int(f[1], "t_ns");
    r.flow = csv.to_int(f[2], "flow") != 0;
    if (r.flow)
      r.avg = {csv.to_double(f[3], "avg_x"), csv.to_double(f[4], "avg_y"),
               csv.to_double(f[5], "avg_z")};
    r.n_visible = static_cast<int>(csv.to_int(f[6], "n_visible"));
    rows.push_back(r);
  }
  return rows;
}

std::vector<cv::Point3f> read_points_csv(const fs::path& path) {
  CsvReader csv(path, {"x", "y", "z"});
  std::vector<cv::Point3f> pts;
  std::vector<std::string> f;
  while (csv.next(f))
    pts.emplace_back(static_cast<float>(csv.to_double(f[0], "x")),
                     static_cast<float>(csv.to_double(f[1], "y")),
                     static_cast<float>(csv.to_double(f[2], "z")));
  return pts;
}

void write_points_csv(const fs::path& path, const std::vector<cv::Point3f>& points) {
  FILE* f = std::fopen(path.string().c_str(), "w");
  if (!f) throw InputError(path.string(), "cannot open for writing");
  std::fputs("x,y,z\n", f);
  for (const auto& p : points) std::fprintf(f, "%.5f,%.5f,%.5f\n", p.x, p.y, p.z);
  std::fclose(f);
}

SequenceWriter::SequenceWriter(const fs::path& dir, const StereoCalibration& calib, std::string ext)
    : dir_(dir), ext_(std::move(ext)) {
  if (ext_ != "png" && ext_ != "jpg") throw InputError("image format", "expected png or jpg");
  std::error_code ec;
  fs::create_directories(dir / "left", ec);
  fs::create_directories(dir / "right", ec);
  if (ec) throw InputError(dir.string(), "cannot create directory: " + ec.message());
  save_calibration(dir / "calib.yaml", calib);
  frames_.open(dir / "frames.csv");
  if (!frames_) throw InputError((dir / "frames.csv").string(), "cannot open for writing");
  frames_ << "index,left,right,t_left_ns,t_right_ns\n";
  frames_.flush();
  if (!frames_) throw InputError((dir / "frames.csv").string(), "cannot write");
  csv_bytes_ = static_cast<uint64_t>(frames_.tellp());
}

int64_t SequenceWriter::add(const cv::Mat& left, const cv::Mat& right, int64_t t_left_ns,
                            int64_t t_right_ns) {
  char name[32];
  std::snprintf(name, sizeof(name), "%06lld.%s", static_cast<long long>(next_), ext_.c_str());
  const std::string l = std::string("left/") + name, r = std::string("right/") + name;
  write_image(l, left);
  write_image(r, right);
  char row[160];
  const int n = std::snprintf(
      row, sizeof row, "%lld,%s,%s,%lld,%lld\n", static_cast<long long>(next_), l.c_str(),
      r.c_str(), static_cast<long long>(t_left_ns), static_cast<long long>(t_right_ns));
  frames_.write(row, n);
  frames_.flush();
  if (!frames_) {
    // Cut a partly written row off, so that the file still reads back up to the last whole row.
    frames_.close();
    std::error_code ec;
    fs::resize_file(dir_ / "frames.csv", csv_bytes_, ec);
    throw InputError((dir_ / "frames.csv").string(), "cannot write (disk full?)");
  }
  bytes_ += static_cast<uint64_t>(n);
  csv_bytes_ += static_cast<uint64_t>(n);
  return next_++;
}

void SequenceWriter::write_image(const std::string& rel, const cv::Mat& image) {
  const std::string path = (dir_ / rel).string();
  if (!cv::imencode("." + ext_, image, encoded_)) throw InputError(path, "cannot encode");
  FILE* f = std::fopen(path.c_str(), "wb");
  if (!f) throw InputError(path, std::string("cannot open for writing: ") + std::strerror(errno));
  const size_t n = std::fwrite(encoded_.data(), 1, encoded_.size(), f);
  const int err = n == encoded_.size() ? 0 : errno;
  if (std::fclose(f) != 0 || n != encoded_.size()) {
    const std::string why = std::strerror(err ? err : errno);
    std::error_code ec;
    fs::remove(path, ec);  // no frames.csv row names it
    throw InputError(path, "cannot write: " + why);
  }
  bytes_ += encoded_.size();
}

fs::path flow_state_path(const fs::path& seq, int side) {
  return seq / "state" / (side == 0 ? "left.bin" : "right.bin");
}

void write_bytes(const fs::path& path, const std::vector<uint8_t>& bytes) {
  std::error_code ec;
  if (path.has_parent_path()) fs::create_directories(path.parent_path(), ec);
  if (ec) throw InputError(path.parent_path().string(), "cannot create directory: " + ec.message());
  // Written beside it and renamed over it: a writer killed half-way leaves no torn file.
  fs::path part = path;
  part += ".part";
  FILE* f = std::fopen(part.string().c_str(), "wb");
  if (!f)
    throw InputError(path.string(),
                     std::string("cannot open for writing: ") + std::strerror(errno));
  const size_t n = bytes.empty() ? 0 : std::fwrite(bytes.data(), 1, bytes.size(), f);
  const int err = n == bytes.size() ? 0 : errno;
  const bool ok = std::fclose(f) == 0 && n == bytes.size();
  if (!ok || std::rename(part.c_str(), path.c_str()) != 0) {
    const std::string why = std::strerror(err ? err : errno);
    fs::remove(part, ec);
    throw InputError(path.string(), "cannot write: " + why);
  }
}

std::vector<uint8_t> read_bytes(const fs::path& path) {
  std::error_code ec;
  const auto size = fs::file_size(path, ec);
  if (ec) throw InputError(path.string(), "cannot read: " + ec.message());
  std::vector<uint8_t> bytes(static_cast<size_t>(size));
  FILE* f = std::fopen(path.string().c_str(), "rb");
  if (!f) throw InputError(path.string(), "cannot open");
  const size_t n = bytes.empty() ? 0 : std::fread(bytes.data(), 1, bytes.size(), f);
  std::fclose(f);
  if (n != bytes.size()) throw InputError(path.string(), "short read");
  return bytes;
}

void write_truth(const fs::path& path, const std::vector<TruthRow>& rows) {
  FILE* f = std::fopen(path.string().c_str(), "w");
  if (!f) throw InputError(path.string(), "cannot open for writing");
  std::fputs("index,t_ns,flow,avg_x,avg_y,avg_z,n_visible\n", f);
  for (const auto& r : rows) {
    if (r.flow)
      std::fprintf(f, "%lld,%lld,1,%.5f,%.5f,%.5f,%d\n", static_cast<long long>(r.index),
                   static_cast<long long>(r.t_ns), r.avg[0], r.avg[1], r.avg[2], r.n_visible);
    else
      std::fprintf(f, "%lld,%lld,0,,,,%d\n", static_cast<long long>(r.index),
                   static_cast<long long>(r.t_ns), r.n_visible);
  }
  std::fclose(f);
}

}  // namespace stereoflow
