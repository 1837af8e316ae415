// MJPEG/YUYV/GREY conversion on real JPEG bytes: an opencv-doc photo encoded the way UVC
// cameras encode (4:2:2, libturbojpeg) and the way OpenCV does, decoded to gray and compared
// with cv::imdecode; and the same frames with their DHT segment removed, as many UVC cameras
// send them.
#include "daemon/capture/mjpeg_decoder.hpp"

#include <filesystem>

#include <gtest/gtest.h>
#include <turbojpeg.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace stereoflow {
namespace {

cv::Mat test_image_bgr() {
  const std::filesystem::path path =
      std::filesystem::path(STEREOFLOW_OPENCV_DATA_DIR) / "baboon.jpg";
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

#define REQUIRE_IMAGE(img) \
  if ((img).empty())       \
  GTEST_SKIP() << "opencv-doc sample baboon.jpg not found in " << STEREOFLOW_OPENCV_DATA_DIR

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

// A frame cut anywhere in its scan (a USB transfer that ended early) is refused: libjpeg
// would fill the missing rows with gray and call it a warning.
TEST(MjpegDecoder, AFrameCutShortInItsScanIsRefused) {
  const cv::Mat bgr = test_image_bgr();
  REQUIRE_IMAGE(bgr);
  const auto jpeg = encode_422(bgr, 80);
  MjpegDecoder dec;
  cv::Mat gray;
  for (const double kept : {0.3, 0.5, 0.9}) {
    const std::vector<uint8_t> cut(jpeg.begin(),
                                   jpeg.begin() + static_cast<long>(jpeg.size() * kept));
    EXPECT_FALSE(dec.decode(cut, gray)) << "kept " << kept;
    EXPECT_NE(std::string(dec.last_error()).find("truncated"), std::string::npos)
        << dec.last_error();
    // The same cut with an EOI marker after it (a camera that closes every frame).
    std::vector<uint8_t> closed = cut;
    closed.push_back(0xFF);
    closed.push_back(0xD9);
    EXPECT_FALSE(dec.decode(closed, gray)) << "kept " << kept << " + EOI";
  }
}

// Bytes overwritten in the scan that make libjpeg warn and then fail (a marker where data
// should be) are refused; the first warning does not make the frame usable.
TEST(MjpegDecoder, DamageInTheScanIsRefused) {
  const cv::Mat bgr = test_image_bgr();
  REQUIRE_IMAGE(bgr);
  const auto jpeg = encode_422(bgr, 80);
  MjpegDecoder dec;
  cv::Mat gray;
  std::vector<uint8_t> marked = jpeg;
  std::fill(marked.begin() + static_cast<long>(jpeg.size() / 3),
            marked.begin() + static_cast<long>(jpeg.size() / 3) + 8, uint8_t{0xFF});
  EXPECT_FALSE(dec.decode(marked, gray));
  EXPECT_STRNE(dec.last_error(), "");
  EXPECT_TRUE(dec.decode(jpeg, gray)) << dec.last_error();
}

// What leaves every pixel decoded is accepted: no EOI at the end, zero padding after it.
TEST(MjpegDecoder, AMissingEoiOrPaddingAfterItIsAccepted) {
  const cv::Mat bgr = test_image_bgr();
  REQUIRE_IMAGE(bgr);
  const auto jpeg = encode_422(bgr, 80);
  MjpegDecoder dec;
  cv::Mat whole, gray;
  ASSERT_TRUE(dec.decode(jpeg, whole)) << dec.last_error();
  const std::vector<uint8_t> no_eoi(jpeg.begin(), jpeg.end() - 2);
  ASSERT_TRUE(dec.decode(no_eoi, gray)) << dec.last_error();
  EXPECT_EQ(cv::norm(gray, whole, cv::NORM_INF), 0.0);
  std::vector<uint8_t> padded = jpeg;
  padded.resize(jpeg.size() + 512, 0);
  ASSERT_TRUE(dec.decode(padded, gray)) << dec.last_error();
  EXPECT_EQ(cv::norm(gray, whole, cv::NORM_INF), 0.0);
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
