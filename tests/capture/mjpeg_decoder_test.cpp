// MJPEG/YUYV/GREY conversion on real JPEG bytes: an opencv-doc photo encoded the way UVC
// cameras encode (4:2:2, libturbojpeg) and the way OpenCV does, decoded to gray and compared
// with cv::imdecode; and the same frames with their DHT segment removed, as many UVC cameras
// send them.
#include "daemon/capture/mjpeg_decoder.hpp"

#include <filesystem>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <turbojpeg.h>

namespace stereoflow {
namespace {

cv::Mat test_image_bgr() {
  const std::filesystem::path path = std::filesystem::path(STEREOFLOW_OPENCV_DATA_DIR) / "baboon.jpg";
  cv::Mat img = cv::imread(path.string(), cv::IMREAD_COLOR);
  if (img.empty()) return img;
  cv::resize(img, img, cv::Size(640, 480), 0, 0, cv::INTER_AREA);
  return img;
}

// Encodes like a UVC camera: YCbCr 4:2:2, standard Huffman tables.
std::vector<uint8_t> encode_422(const cv::Mat& bgr, int quality) {
  tjhandle h = tjInitCompress();
  unsigned char* out = nullptr;
  unsigned long size = 0;
  const int r = tjCompress2(h, bgr.data, bgr.cols, static_cast<int>(bgr.step), bgr.rows, TJPF_BGR,
                            &out, &size, TJSAMP_422, quality, 0);
  std::vector<uint8_t> bytes;
  if (r == 0) bytes.assign(out, out + size);
  tjFree(out);
  tjDestroy(h);
  return bytes;
}

// Removes every DHT segment, leaving a stream that relies on the default tables.
std::vector<uint8_t> strip_dht(const std::vector<uint8_t>& jpeg) {
  std::vector<uint8_t> out(jpeg.begin(), jpeg.begin() + 2);
  size_t i = 2;
  while (i + 4 <= jpeg.size()) {
    const uint8_t marker = jpeg[i + 1];
    const size_t length = (size_t{jpeg[i + 2]} << 8) | jpeg[i + 3];
    if (marker == 0xDA) break;
    if (marker != 0xC4) out.insert(out.end(), jpeg.begin() + i, jpeg.begin() + i + 2 + length);
    i += 2 + length;
  }
  out.insert(out.end(), jpeg.begin() + i, jpeg.end());
  return out;
}

double max_abs_diff(const cv::Mat& a, const cv::Mat& b) {
  double m = 0;
  cv::minMaxLoc(cv::abs(cv::Mat_<int>(a) - cv::Mat_<int>(b)), nullptr, &m);
  return m;
}

#define REQUIRE_IMAGE(img)                                                         \
  if ((img).empty()) GTEST_SKIP() << "opencv-doc sample baboon.jpg not found in " \
                                  << STEREOFLOW_OPENCV_DATA_DIR

TEST(MjpegDecoder, DecodesUvcStyleJpegToTheSameGrayAsOpenCV) {
  const cv::Mat bgr = test_image_bgr();
  REQUIRE_IMAGE(bgr);
  const auto jpeg = encode_422(bgr, 85);
  ASSERT_FALSE(jpeg.empty());
  MjpegDecoder dec;
  cv::Mat gray;
  ASSERT_TRUE(dec.decode(jpeg, gray)) << dec.last_error();
  ASSERT_EQ(gray.type(), CV_8UC1);
  ASSERT_EQ(gray.size(), cv::Size(640, 480));
  const cv::Mat ref = cv::imdecode(jpeg, cv::IMREAD_GRAYSCALE);
  EXPECT_LE(max_abs_diff(gray, ref), 2.0);
  // And it is the picture: close to the gray of the original within JPEG loss.
  cv::Mat orig_gray;
  cv::cvtColor(bgr, orig_gray, cv::COLOR_BGR2GRAY);
  EXPECT_LT(cv::norm(gray, orig_gray, cv::NORM_L1) / gray.total(), 8.0);
}

TEST(MjpegDecoder, DecodesOpenCvEncodedJpeg) {
  const cv::Mat bgr = test_image_bgr();
  REQUIRE_IMAGE(bgr);
  std::vector<uint8_t> jpeg;
  ASSERT_TRUE(cv::imencode(".jpg", bgr, jpeg, {cv::IMWRITE_JPEG_QUALITY, 90}));
  MjpegDecoder dec;
  cv::Mat gray;
  ASSERT_TRUE(dec.decode(jpeg, gray)) << dec.last_error();
  EXPECT_LE(max_abs_diff(gray, cv::imdecode(jpeg, cv::IMREAD_GRAYSCALE)), 2.0);
}

TEST(MjpegDecoder, FramesWithoutHuffmanTablesDecodeWithTheStandardOnes) {
  const cv::Mat bgr = test_image_bgr();
  REQUIRE_IMAGE(bgr);
  const auto jpeg = encode_422(bgr, 80);
  const auto stripped = strip_dht(jpeg);
  ASSERT_TRUE(jpeg_has_huffman_tables(jpeg));
  ASSERT_FALSE(jpeg_has_huffman_tables(stripped));
  ASSERT_LT(stripped.size(), jpeg.size());

  // The inserted tables must be exactly the standard ones the encoder used: the repaired
  // stream decodes bit for bit like the original (wrong tables give garbage or an error).
  std::vector<uint8_t> repaired;
  ASSERT_TRUE(insert_default_huffman_tables(stripped, repaired));
  EXPECT_TRUE(jpeg_has_huffman_tables(repaired));
  const cv::Mat ref = cv::imdecode(jpeg, cv::IMREAD_GRAYSCALE);
  const cv::Mat from_repaired = cv::imdecode(repaired, cv::IMREAD_GRAYSCALE);
  ASSERT_FALSE(from_repaired.empty());
  EXPECT_EQ(max_abs_diff(from_repaired, ref), 0.0);

  MjpegDecoder dec;
  cv::Mat gray, gray_full;
  ASSERT_TRUE(dec.decode(stripped, gray)) << dec.last_error();
  ASSERT_TRUE(dec.decode(jpeg, gray_full));
  EXPECT_EQ(max_abs_diff(gray, gray_full), 0.0);
}

TEST(MjpegDecoder, InsertLeavesCompleteStreamsUnchangedAndRejectsNonJpeg) {
  const cv::Mat bgr = test_image_bgr();
  REQUIRE_IMAGE(bgr);
  const auto jpeg = encode_422(bgr, 80);
  std::vector<uint8_t> out;
  ASSERT_TRUE(insert_default_huffman_tables(jpeg, out));
  EXPECT_EQ(out, jpeg);
  const std::vector<uint8_t> not_jpeg = {0x89, 'P', 'N', 'G'};
  EXPECT_FALSE(insert_default_huffman_tables(not_jpeg, out));
}

TEST(MjpegDecoder, CorruptOrTruncatedFramesFailWithoutCrashing) {
  const cv::Mat bgr = test_image_bgr();
  REQUIRE_IMAGE(bgr);
  const auto jpeg = encode_422(bgr, 80);
  MjpegDecoder dec;
  cv::Mat gray;
  const std::vector<uint8_t> garbage(1000, 0x55);
  EXPECT_FALSE(dec.decode(garbage, gray));
  EXPECT_STRNE(dec.last_error(), "");
  const std::vector<uint8_t> header_only(jpeg.begin(), jpeg.begin() + 100);
  EXPECT_FALSE(dec.decode(header_only, gray));
  // A good frame after bad ones still decodes (the handle recovers).
  EXPECT_TRUE(dec.decode(jpeg, gray));
  EXPECT_STREQ(dec.last_error(), "");
}

TEST(MjpegDecoder, ReusesTheOutputBuffer) {
  const cv::Mat bgr = test_image_bgr();
  REQUIRE_IMAGE(bgr);
  const auto jpeg = encode_422(bgr, 80);
  MjpegDecoder dec;
  cv::Mat gray;
  ASSERT_TRUE(dec.decode(jpeg, gray));
  const uchar* data = gray.data;
  ASSERT_TRUE(dec.decode(jpeg, gray));
  EXPECT_EQ(gray.data, data);
}

TEST(PixelConversion, YuyvTakesTheLumaSamplesHonouringTheStride) {
  cv::Mat y(48, 64, CV_8UC1);
  cv::randu(y, 0, 256);
  const size_t stride = 64 * 2 + 32;  // drivers may pad lines
  std::vector<uint8_t> yuyv(stride * 48, 0xEE);
  for (int r = 0; r < 48; ++r) {
    for (int c = 0; c < 64; ++c) {
      yuyv[r * stride + 2 * c] = y.at<uint8_t>(r, c);
      yuyv[r * stride + 2 * c + 1] = static_cast<uint8_t>(c % 2 ? 200 : 40);  // V / U
    }
  }
  cv::Mat gray;
  yuyv_to_gray(yuyv.data(), 64, 48, stride, gray);
  ASSERT_EQ(gray.size(), y.size());
  EXPECT_EQ(cv::norm(gray, y, cv::NORM_INF), 0.0);
}

TEST(PixelConversion, GreyCopiesRowsHonouringTheStride) {
  cv::Mat y(10, 30, CV_8UC1);
  cv::randu(y, 0, 256);
  const size_t stride = 32;
  std::vector<uint8_t> buf(stride * 10, 0xEE);
  for (int r = 0; r < 10; ++r) std::memcpy(&buf[r * stride], y.ptr(r), 30);
  cv::Mat gray;
  grey_to_gray(buf.data(), 30, 10, stride, gray);
  EXPECT_EQ(cv::norm(gray, y, cv::NORM_INF), 0.0);
}

}  // namespace
}  // namespace stereoflow
