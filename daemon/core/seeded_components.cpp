#include "daemon/core/seeded_components.hpp"

#include <algorithm>
#include <cstring>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include "daemon/core/input_error.hpp"

namespace stereoflow {

namespace {

// Row of (a | b) != 0 as bits, pixel x at bit x % 64 of word x / 64; words past the row are 0.
void pack_row(const uint8_t* a, const uint8_t* b, int w, uint64_t* out, int words) {
  std::fill(out, out + words + 1, uint64_t{0});
  int x = 0;
#if defined(__SSE2__)
  const __m128i zero = _mm_setzero_si128();
  for (; x + 16 <= w; x += 16) {
    const __m128i v = _mm_or_si128(_mm_loadu_si128(reinterpret_cast<const __m128i*>(a + x)),
                                   _mm_loadu_si128(reinterpret_cast<const __m128i*>(b + x)));
    const auto m = static_cast<uint64_t>(~_mm_movemask_epi8(_mm_cmpeq_epi8(v, zero)) & 0xffff);
    out[x >> 6] |= m << (x & 63);
  }
#endif
  for (; x < w; ++x) {
    if (a[x] | b[x]) out[x >> 6] |= uint64_t{1} << (x & 63);
  }
}

// First set bit at or after pos, or `end` if none before the row's end.
inline int next_one(const uint64_t* bits, int words, int pos, int end) {
  int i = pos >> 6;
  if (i >= words) return end;
  uint64_t m = bits[i] & (~uint64_t{0} << (pos & 63));
  while (m == 0) {
    if (++i >= words) return end;
    m = bits[i];
  }
  return std::min(i * 64 + __builtin_ctzll(m), end);
}

// First clear bit at or after pos (the zero bits past the row and the sentinel word stop it).
inline int next_zero(const uint64_t* bits, int pos) {
  int i = pos >> 6;
  uint64_t m = ~bits[i] & (~uint64_t{0} << (pos & 63));
  while (m == 0) m = ~bits[++i];
  return i * 64 + __builtin_ctzll(m);
}

// Whether any bit in [s, e) is set (s < e).
inline bool any_bit(const uint64_t* bits, int s, int e) {
  const int i0 = s >> 6, i1 = (e - 1) >> 6;
  const uint64_t lo = ~uint64_t{0} << (s & 63);
  const uint64_t hi = ~uint64_t{0} >> (63 - ((e - 1) & 63));
  if (i0 == i1) return (bits[i0] & lo & hi) != 0;
  if (bits[i0] & lo) return true;
  for (int i = i0 + 1; i < i1; ++i)
    if (bits[i]) return true;
  return (bits[i1] & hi) != 0;
}

}  // namespace

void SeededComponents::reserve(cv::Size size) {
  words_ = (size.width + 63) / 64;
  const size_t wz = static_cast<size_t>(words_) + 1;
  if (set_bits_.size() < wz) {
    set_bits_.resize(wz);
    seed_bits_.resize(wz);
  }
  // At most one run per two pixels of a row.
  const size_t runs = static_cast<size_t>(size.height) * static_cast<size_t>((size.width + 1) / 2);
  if (x0_.size() < runs) {
    x0_.resize(runs);
    x1_.resize(runs);
    parent_.resize(runs);
    size_.resize(runs);
    seeded_.resize(runs);
    lo_.resize(runs);
    hi_.resize(runs);
  }
  if (row_start_.size() < static_cast<size_t>(size.height) + 1) row_start_.resize(static_cast<size_t>(size.height) + 1);
}

int SeededComponents::find(int r) {
  int* p = parent_.data();
  while (p[r] != r) {
    p[r] = p[p[r]];  // path halving
    r = p[r];
  }
  return r;
}

void SeededComponents::filter(const cv::Mat& seed, const cv::Mat& grow, int min_px, cv::Mat& dst,
                              MinExtent min_extent) {
  if (seed.type() != CV_8UC1 || grow.type() != CV_8UC1 || seed.size() != grow.size()) {
    throw InputError("SeededComponents", "seed and grow must be CV_8UC1 of one size");
  }
  const int w = seed.cols, h = seed.rows;
  if (w > 65535) throw InputError("SeededComponents", "width must be at most 65535");
  reserve(seed.size());
  const bool all_seeded = seed.data == grow.data && seed.step == grow.step;
  const bool extent = min_extent.length > 0;
  uint64_t* sb = set_bits_.data();
  uint64_t* kb = seed_bits_.data();
  int n = 0;
  for (int y = 0; y < h; ++y) {
    const uint8_t* s = seed.ptr<uint8_t>(y);
    pack_row(s, grow.ptr<uint8_t>(y), w, sb, words_);
    if (!all_seeded) pack_row(s, s, w, kb, words_);
    row_start_[static_cast<size_t>(y)] = n;
    const int prev0 = y > 0 ? row_start_[static_cast<size_t>(y - 1)] : 0;
    int j = prev0;
    const int prev1 = n;
    for (int x = next_one(sb, words_, 0, w); x < w; x = next_one(sb, words_, x, w)) {
      const int e = next_zero(sb, x);
      x0_[static_cast<size_t>(n)] = static_cast<uint16_t>(x);
      x1_[static_cast<size_t>(n)] = static_cast<uint16_t>(e);
      parent_[static_cast<size_t>(n)] = n;
      size_[static_cast<size_t>(n)] = e - x;
      seeded_[static_cast<size_t>(n)] = all_seeded || any_bit(kb, x, e);
      if (extent) {
        const float ta = static_cast<float>(x) * min_extent.dx + static_cast<float>(y) * min_extent.dy;
        const float tb = ta + static_cast<float>(e - 1 - x) * min_extent.dx;
        lo_[static_cast<size_t>(n)] = std::min(ta, tb);
        hi_[static_cast<size_t>(n)] = std::max(ta, tb);
      }
      // 8-connected to the previous row's runs [c, d) with c <= e and d >= x.
      while (j < prev1 && x1_[static_cast<size_t>(j)] < x) ++j;
      for (int k = j; k < prev1 && x0_[static_cast<size_t>(k)] <= e; ++k) {
        int a = find(n), b = find(k);
        if (a == b) continue;
        if (a > b) std::swap(a, b);
        parent_[static_cast<size_t>(b)] = a;
        size_[static_cast<size_t>(a)] += size_[static_cast<size_t>(b)];
        seeded_[static_cast<size_t>(a)] |= seeded_[static_cast<size_t>(b)];
        if (extent) {
          lo_[static_cast<size_t>(a)] = std::min(lo_[static_cast<size_t>(a)], lo_[static_cast<size_t>(b)]);
          hi_[static_cast<size_t>(a)] = std::max(hi_[static_cast<size_t>(a)], hi_[static_cast<size_t>(b)]);
        }
      }
      ++n;
      x = e;
    }
  }
  row_start_[static_cast<size_t>(h)] = n;
  dst.create(seed.size(), CV_8UC1);
  for (int y = 0; y < h; ++y) {
    uint8_t* d = dst.ptr<uint8_t>(y);
    std::memset(d, 0, static_cast<size_t>(w));
    for (int r = row_start_[static_cast<size_t>(y)]; r < row_start_[static_cast<size_t>(y) + 1]; ++r) {
      const int root = find(r);
      if (!seeded_[static_cast<size_t>(root)] || size_[static_cast<size_t>(root)] < min_px) continue;
      if (extent && hi_[static_cast<size_t>(root)] - lo_[static_cast<size_t>(root)] + 1 < min_extent.length) continue;
      const int x0 = x0_[static_cast<size_t>(r)];
      std::memset(d + x0, 255, static_cast<size_t>(x1_[static_cast<size_t>(r)] - x0));
    }
  }
}

}  // namespace stereoflow
