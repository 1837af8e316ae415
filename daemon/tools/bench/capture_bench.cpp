// Capture decode cost per 640x480 frame: MJPEG straight to gray (what a UVC camera at 60 FPS
// costs each camera thread), with and without libturbojpeg's fast DCT, against OpenCV's
// imdecode, and YUYV luma extraction.
#include <vector>

#include <benchmark/benchmark.h>
#include <turbojpeg.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "daemon/capture/mjpeg_decoder.hpp"

namespace stereoflow {
namespace {

// Debian's opencv-doc sample; the bench has no data-dir definition of its own.
constexpr const char* kSample = "/usr/share/doc/opencv-doc/examples/data/baboon.jpg";

cv::Mat bench_image_bgr() {
  cv::Mat img = cv::imread(kSample, cv::IMREAD_COLOR);
  if (img.empty()) {  // textured noise when opencv-doc is not installed
    img.create(480, 640, CV_8UC3);
    cv::randu(img, 0, 256);
    cv::GaussianBlur(img, img, cv::Size(7, 7), 2.0);
  }
  cv::resize(img, img, cv::Size(640, 480), 0, 0, cv::INTER_AREA);
  return img;
}

// Encoded as a UVC camera does: 4:2:2, quality 80, standard Huffman tables.
const std::vector<uint8_t>& camera_jpeg() {
  static const std::vector<uint8_t> bytes = [] {
    const cv::Mat bgr = bench_image_bgr();
    tjhandle h = tjInitCompress();
    unsigned char* out = nullptr;
    unsigned long size = 0;
    tjCompress2(h, bgr.data, bgr.cols, static_cast<int>(bgr.step), bgr.rows, TJPF_BGR, &out, &size,
                TJSAMP_422, 80, 0);
    std::vector<uint8_t> v(out, out + size);
    tjFree(out);
    tjDestroy(h);
    return v;
  }();
  return bytes;
}

void MjpegDecodeGray(benchmark::State& state) {
  const auto& jpeg = camera_jpeg();
  MjpegDecoder dec;
  dec.set_fast(state.range(0) != 0);
  cv::Mat gray;
  for (auto _ : state) {
    if (!dec.decode(jpeg, gray)) state.SkipWithError(dec.last_error());
    benchmark::DoNotOptimize(gray.data);
  }
  state.SetLabel(state.range(0) ? "fast DCT" : "accurate DCT");
  state.counters["jpeg_bytes"] = static_cast<double>(jpeg.size());
}
BENCHMARK(MjpegDecodeGray)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond);

// Frames without a DHT segment: the standard tables are inserted (one copy of the frame).
void MjpegDecodeGrayNoDht(benchmark::State& state) {
  const auto& jpeg = camera_jpeg();
  std::vector<uint8_t> stripped(jpeg.begin(), jpeg.begin() + 2);
  for (size_t i = 2; i + 4 <= jpeg.size();) {
    const size_t length = (size_t{jpeg[i + 2]} << 8) | jpeg[i + 3];
    if (jpeg[i + 1] == 0xDA) {
      stripped.insert(stripped.end(), jpeg.begin() + i, jpeg.end());
      break;
    }
    if (jpeg[i + 1] != 0xC4)
      stripped.insert(stripped.end(), jpeg.begin() + i, jpeg.begin() + i + 2 + length);
    i += 2 + length;
  }
  MjpegDecoder dec;
  cv::Mat gray;
  for (auto _ : state) {
    if (!dec.decode(stripped, gray)) state.SkipWithError(dec.last_error());
    benchmark::DoNotOptimize(gray.data);
  }
}
BENCHMARK(MjpegDecodeGrayNoDht)->Unit(benchmark::kMillisecond);

// Reference: libturbojpeg's tjDecompress2 to gray into a reused buffer (what MjpegDecoder used
// before it read libjpeg's warnings itself).
void MjpegDecodeGrayTurboJpeg(benchmark::State& state) {
  const auto& jpeg = camera_jpeg();
  tjhandle h = tjInitDecompress();
  int w = 0, ht = 0, sub = 0, cs = 0;
  auto* src = const_cast<unsigned char*>(jpeg.data());
  tjDecompressHeader3(h, src, static_cast<unsigned long>(jpeg.size()), &w, &ht, &sub, &cs);
  cv::Mat gray(ht, w, CV_8UC1);
  for (auto _ : state) {
    if (tjDecompress2(h, src, static_cast<unsigned long>(jpeg.size()), gray.data, w,
                      static_cast<int>(gray.step), ht, TJPF_GRAY, 0) != 0)
      state.SkipWithError(tjGetErrorStr2(h));
    benchmark::DoNotOptimize(gray.data);
  }
  tjDestroy(h);
}
BENCHMARK(MjpegDecodeGrayTurboJpeg)->Unit(benchmark::kMillisecond);

// Reference: OpenCV's decoder to gray (allocates its output every call).
void MjpegDecodeGrayOpenCV(benchmark::State& state) {
  const auto& jpeg = camera_jpeg();
  for (auto _ : state) {
    cv::Mat gray = cv::imdecode(jpeg, cv::IMREAD_GRAYSCALE);
    benchmark::DoNotOptimize(gray.data);
  }
}
BENCHMARK(MjpegDecodeGrayOpenCV)->Unit(benchmark::kMillisecond);

void YuyvToGray(benchmark::State& state) {
  std::vector<uint8_t> yuyv(640 * 480 * 2);
  cv::Mat noise(1, static_cast<int>(yuyv.size()), CV_8UC1, yuyv.data());
  cv::randu(noise, 0, 256);
  cv::Mat gray;
  for (auto _ : state) {
    yuyv_to_gray(yuyv.data(), 640, 480, 640 * 2, gray);
    benchmark::DoNotOptimize(gray.data);
  }
}
BENCHMARK(YuyvToGray)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace stereoflow
