#include "daemon/capture/mjpeg_decoder.hpp"

#include <algorithm>
#include <array>
#include <csetjmp>
#include <cstdio>  // jpeglib.h needs FILE
#include <cstring>

#include <jerror.h>
#include <jpeglib.h>

namespace stereoflow {
namespace {

// The DHT segment Motion-JPEG streams leave out (ISO/IEC 10918-1 Annex K.3, tables K.3-K.6):
// luminance DC, chrominance DC, luminance AC, chrominance AC.
// clang-format off
constexpr std::array<uint8_t, 420> kDefaultDht = {
    0xFF, 0xC4, 0x01, 0xA2,
    // Class 0 (DC), table 0 (luminance): code counts for lengths 1..16, then 12 values.
    0x00, 0x00, 0x01, 0x05, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x07, 0x08, 0x09, 0x0A, 0x0B,
    // Class 0 (DC), table 1 (chrominance).
    0x01, 0x00, 0x03, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x07, 0x08, 0x09, 0x0A, 0x0B,
    // Class 1 (AC), table 0 (luminance): counts, then 162 values.
    0x10, 0x00, 0x02, 0x01, 0x03, 0x03, 0x02, 0x04, 0x03, 0x05, 0x05, 0x04, 0x04, 0x00, 0x00,
    0x01, 0x7D,
    0x01, 0x02, 0x03, 0x00, 0x04, 0x11, 0x05, 0x12, 0x21, 0x31, 0x41, 0x06, 0x13, 0x51, 0x61,
    0x07, 0x22, 0x71, 0x14, 0x32, 0x81, 0x91, 0xA1, 0x08, 0x23, 0x42, 0xB1, 0xC1, 0x15, 0x52,
    0xD1, 0xF0, 0x24, 0x33, 0x62, 0x72, 0x82, 0x09, 0x0A, 0x16, 0x17, 0x18, 0x19, 0x1A, 0x25,
    0x26, 0x27, 0x28, 0x29, 0x2A, 0x34, 0x35, 0x36, 0x37, 0x38, 0x39, 0x3A, 0x43, 0x44, 0x45,
    0x46, 0x47, 0x48, 0x49, 0x4A, 0x53, 0x54, 0x55, 0x56, 0x57, 0x58, 0x59, 0x5A, 0x63, 0x64,
    0x65, 0x66, 0x67, 0x68, 0x69, 0x6A, 0x73, 0x74, 0x75, 0x76, 0x77, 0x78, 0x79, 0x7A, 0x83,
    0x84, 0x85, 0x86, 0x87, 0x88, 0x89, 0x8A, 0x92, 0x93, 0x94, 0x95, 0x96, 0x97, 0x98, 0x99,
    0x9A, 0xA2, 0xA3, 0xA4, 0xA5, 0xA6, 0xA7, 0xA8, 0xA9, 0xAA, 0xB2, 0xB3, 0xB4, 0xB5, 0xB6,
    0xB7, 0xB8, 0xB9, 0xBA, 0xC2, 0xC3, 0xC4, 0xC5, 0xC6, 0xC7, 0xC8, 0xC9, 0xCA, 0xD2, 0xD3,
    0xD4, 0xD5, 0xD6, 0xD7, 0xD8, 0xD9, 0xDA, 0xE1, 0xE2, 0xE3, 0xE4, 0xE5, 0xE6, 0xE7, 0xE8,
    0xE9, 0xEA, 0xF1, 0xF2, 0xF3, 0xF4, 0xF5, 0xF6, 0xF7, 0xF8, 0xF9, 0xFA,
    // Class 1 (AC), table 1 (chrominance).
    0x11, 0x00, 0x02, 0x01, 0x02, 0x04, 0x04, 0x03, 0x04, 0x07, 0x05, 0x04, 0x04, 0x00, 0x01,
    0x02, 0x77,
    0x00, 0x01, 0x02, 0x03, 0x11, 0x04, 0x05, 0x21, 0x31, 0x06, 0x12, 0x41, 0x51, 0x07, 0x61,
    0x71, 0x13, 0x22, 0x32, 0x81, 0x08, 0x14, 0x42, 0x91, 0xA1, 0xB1, 0xC1, 0x09, 0x23, 0x33,
    0x52, 0xF0, 0x15, 0x62, 0x72, 0xD1, 0x0A, 0x16, 0x24, 0x34, 0xE1, 0x25, 0xF1, 0x17, 0x18,
    0x19, 0x1A, 0x26, 0x27, 0x28, 0x29, 0x2A, 0x35, 0x36, 0x37, 0x38, 0x39, 0x3A, 0x43, 0x44,
    0x45, 0x46, 0x47, 0x48, 0x49, 0x4A, 0x53, 0x54, 0x55, 0x56, 0x57, 0x58, 0x59, 0x5A, 0x63,
    0x64, 0x65, 0x66, 0x67, 0x68, 0x69, 0x6A, 0x73, 0x74, 0x75, 0x76, 0x77, 0x78, 0x79, 0x7A,
    0x82, 0x83, 0x84, 0x85, 0x86, 0x87, 0x88, 0x89, 0x8A, 0x92, 0x93, 0x94, 0x95, 0x96, 0x97,
    0x98, 0x99, 0x9A, 0xA2, 0xA3, 0xA4, 0xA5, 0xA6, 0xA7, 0xA8, 0xA9, 0xAA, 0xB2, 0xB3, 0xB4,
    0xB5, 0xB6, 0xB7, 0xB8, 0xB9, 0xBA, 0xC2, 0xC3, 0xC4, 0xC5, 0xC6, 0xC7, 0xC8, 0xC9, 0xCA,
    0xD2, 0xD3, 0xD4, 0xD5, 0xD6, 0xD7, 0xD8, 0xD9, 0xDA, 0xE2, 0xE3, 0xE4, 0xE5, 0xE6, 0xE7,
    0xE8, 0xE9, 0xEA, 0xF2, 0xF3, 0xF4, 0xF5, 0xF6, 0xF7, 0xF8, 0xF9, 0xFA,
};
// clang-format on

}  // namespace

bool jpeg_has_huffman_tables(std::span<const uint8_t> jpeg) {
  // Walk the marker segments of the header; entropy-coded data only follows SOS.
  size_t i = 2;
  while (i + 4 <= jpeg.size()) {
    if (jpeg[i] != 0xFF) return false;  // not a marker where one must be: corrupt header
    const uint8_t marker = jpeg[i + 1];
    if (marker == 0xFF) {  // fill byte
      ++i;
      continue;
    }
    if (marker == 0xC4) return true;
    if (marker == 0xDA || marker == 0xD9) return false;
    if (marker == 0x01 || (marker >= 0xD0 && marker <= 0xD7)) {  // segments without length
      i += 2;
      continue;
    }
    const size_t length = (size_t{jpeg[i + 2]} << 8) | jpeg[i + 3];
    i += 2 + length;
  }
  return false;
}

bool insert_default_huffman_tables(std::span<const uint8_t> jpeg, std::vector<uint8_t>& out) {
  if (jpeg.size() < 2 || jpeg[0] != 0xFF || jpeg[1] != 0xD8) return false;
  out.clear();
  if (jpeg_has_huffman_tables(jpeg)) {
    out.assign(jpeg.begin(), jpeg.end());
    return true;
  }
  out.reserve(jpeg.size() + kDefaultDht.size());
  out.insert(out.end(), jpeg.begin(), jpeg.begin() + 2);
  out.insert(out.end(), kDefaultDht.begin(), kDefaultDht.end());
  out.insert(out.end(), jpeg.begin() + 2, jpeg.end());
  return true;
}

// libjpeg reports errors through a callback that must not return (longjmp back into decode())
// and warnings through another; decode() sorts the warnings by their code.
struct MjpegDecoder::Jpeg {
  jpeg_decompress_struct cinfo{};
  struct Errors {
    jpeg_error_mgr pub;  // first: libjpeg passes &pub, the callbacks cast it back
    std::jmp_buf jump;
    bool damaged = false;                // a warning that image data is missing or wrong
    char message[JMSG_LENGTH_MAX] = {};  // the error, or the first damaging warning
  } errors{};
  bool created = false;
  char reason[JMSG_LENGTH_MAX + 64] = {};  // what last_error() points to after a failure

  const char* fail(const char* what) {
    if (errors.message[0])
      std::snprintf(reason, sizeof reason, "%s (%s)", what, errors.message);
    else
      std::snprintf(reason, sizeof reason, "%s", what);
    return reason;
  }

  static Errors& of(j_common_ptr c) { return *reinterpret_cast<Errors*>(c->err); }
  static void error_exit(j_common_ptr c) {
    (*c->err->format_message)(c, of(c).message);
    std::longjmp(of(c).jump, 1);
  }
  static void emit_message(j_common_ptr c, int level) {
    if (level >= 0) return;  // trace output
    // Junk before a marker (some cameras pad before EOI) and the end of the data where EOI
    // should be (jpeg_mem_src supplies one) leave every pixel decoded. Every other warning
    // means pixels are missing or wrong: a scan cut short ("premature end of data segment",
    // filled with gray), a bad Huffman code, a bad restart marker.
    const int code = c->err->msg_code;
    if (code == JWRN_EXTRANEOUS_DATA || code == JWRN_JPEG_EOF) return;
    if (!of(c).damaged) (*c->err->format_message)(c, of(c).message);
    of(c).damaged = true;
  }
  static void output_message(j_common_ptr) {}
};

MjpegDecoder::MjpegDecoder() : jpeg_(std::make_unique<Jpeg>()) {
  jpeg_->cinfo.err = jpeg_std_error(&jpeg_->errors.pub);
  jpeg_->errors.pub.error_exit = &Jpeg::error_exit;
  jpeg_->errors.pub.emit_message = &Jpeg::emit_message;
  jpeg_->errors.pub.output_message = &Jpeg::output_message;
  if (setjmp(jpeg_->errors.jump) == 0) {
    jpeg_create_decompress(&jpeg_->cinfo);
    jpeg_->created = true;
  }
}

MjpegDecoder::~MjpegDecoder() {
  if (jpeg_->created) jpeg_destroy_decompress(&jpeg_->cinfo);
}

bool MjpegDecoder::decode(std::span<const uint8_t> jpeg, cv::Mat& gray) {
  if (!jpeg_->created) {
    error_ = "libjpeg could not be initialised";
    return false;
  }
  if (jpeg.size() < 4 || jpeg[0] != 0xFF || jpeg[1] != 0xD8) {
    error_ = "not a JPEG frame (no SOI marker)";
    return false;
  }
  const bool patch = !jpeg_has_huffman_tables(jpeg);
  if (patch) insert_default_huffman_tables(jpeg, patched_);
  // Not changed after setjmp below (a longjmp may restore registers).
  const uint8_t* const data = patch ? patched_.data() : jpeg.data();
  const size_t size = patch ? patched_.size() : jpeg.size();
  jpeg_decompress_struct& ci = jpeg_->cinfo;
  Jpeg::Errors& err = jpeg_->errors;
  err.damaged = false;
  err.message[0] = '\0';
  // Set before setjmp and read after a longjmp: volatile.
  volatile bool header_read = false;
  if (setjmp(err.jump) != 0) {
    jpeg_abort_decompress(&ci);
    error_ = jpeg_->fail(header_read ? "corrupt JPEG data" : "corrupt JPEG header");
    return false;
  }
  jpeg_mem_src(&ci, data, static_cast<unsigned long>(size));
  if (jpeg_read_header(&ci, TRUE) != JPEG_HEADER_OK) {
    jpeg_abort_decompress(&ci);
    error_ = "corrupt JPEG header";
    return false;
  }
  header_read = true;
  if (ci.image_width == 0 || ci.image_height == 0 || ci.image_width > 16384 ||
      ci.image_height > 16384) {
    jpeg_abort_decompress(&ci);
    error_ = "JPEG size out of range";
    return false;
  }
  ci.out_color_space = JCS_GRAYSCALE;  // the luma only: the chroma components are not decoded
  ci.dct_method = fast_ ? JDCT_IFAST : JDCT_ISLOW;
  gray.create(static_cast<int>(ci.image_height), static_cast<int>(ci.image_width), CV_8UC1);
  jpeg_start_decompress(&ci);
  std::array<JSAMPROW, 16> rows{};
  while (ci.output_scanline < ci.output_height) {
    const JDIMENSION n = std::min<JDIMENSION>(static_cast<JDIMENSION>(rows.size()),
                                              ci.output_height - ci.output_scanline);
    for (JDIMENSION i = 0; i < n; ++i)
      rows[i] = gray.ptr<uint8_t>(static_cast<int>(ci.output_scanline + i));
    jpeg_read_scanlines(&ci, rows.data(), n);
  }
  jpeg_finish_decompress(&ci);
  if (err.damaged) {
    error_ = jpeg_->fail("truncated or damaged JPEG data");
    return false;
  }
  error_ = "";
  return true;
}

void yuyv_to_gray(const uint8_t* data, int width, int height, size_t bytes_per_line,
                  cv::Mat& gray) {
  const cv::Mat packed(height, width, CV_8UC2, const_cast<uint8_t*>(data), bytes_per_line);
  gray.create(height, width, CV_8UC1);
  cv::extractChannel(packed, gray, 0);
}

void grey_to_gray(const uint8_t* data, int width, int height, size_t bytes_per_line,
                  cv::Mat& gray) {
  const cv::Mat view(height, width, CV_8UC1, const_cast<uint8_t*>(data), bytes_per_line);
  view.copyTo(gray);
}

}  // namespace stereoflow
