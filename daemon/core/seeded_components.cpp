#include "daemon/core/seeded_components.hpp"

#include <algorithm>
#include <cstring>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include "daemon/core/input_error.hpp"

namespace stereoflow {

namespace {

// Row of (a | b) != 0 as bits into `set`, pixel x at bit x % 64 of word x / 64, and, unless
// `aset` is null, of a != 0 into `aset`; words past the row are 0. b may be null (then `set` is
// a != 0, and aset should be null). Whole words are assembled in registers and stored once (no
// read-modify-write of the word per 16 pixels).
void pack_row(const uint8_t* a, const uint8_t* b, int w, uint64_t* set, uint64_t* aset, int words) {
  int x = 0;
#if defined(__SSE2__)
  const __m128i zero = _mm_setzero_si128();
  auto mask16 = [&](__m128i v) {
    return static_cast<uint64_t>(~_mm_movemask_epi8(_mm_cmpeq_epi8(v, zero)) & 0xffff);
  };
  for (; x + 64 <= w; x += 64) {
    uint64_t m = 0, ma = 0;
    for (int j = 0; j < 64; j += 16) {
      const __m128i va = _mm_loadu_si128(reinterpret_cast<const __m128i*>(a + x + j));
      const __m128i v =
          b ? _mm_or_si128(va, _mm_loadu_si128(reinterpret_cast<const __m128i*>(b + x + j))) : va;
      m |= mask16(v) << j;
      if (aset) ma |= mask16(va) << j;
    }
    set[x >> 6] = m;
    if (aset) aset[x >> 6] = ma;
  }
#endif
  const int w0 = x >> 6;  // the words written above; the rest (partial word, sentinel) from zero
  std::fill(set + w0, set + words + 1, uint64_t{0});
  if (aset) std::fill(aset + w0, aset + words + 1, uint64_t{0});
  for (; x < w; ++x) {
    if (a[x] | (b ? b[x] : 0)) set[x >> 6] |= uint64_t{1} << (x & 63);
    if (aset && a[x]) aset[x >> 6] |= uint64_t{1} << (x & 63);
  }
}

// The start of the run of set bits that holds bit x (bits below 0 count as clear).
inline int run_start(const uint64_t* bits, int x) {
  int i = x >> 6;
  uint64_t clear = ~bits[i] & ((uint64_t{1} << (x & 63)) - 1);
  while (clear == 0) {
    if (i == 0) return 0;
    clear = ~bits[--i];
  }
  return i * 64 + 64 - __builtin_clzll(clear);
}

// The end (first clear bit) of the run of set bits that holds bit x; a clear word must follow
// the row.
inline int run_end(const uint64_t* bits, int x) {
  int i = x >> 6;
  uint64_t clear = ~bits[i] & (~uint64_t{0} << (x & 63));
  while (clear == 0) clear = ~bits[++i];
  return i * 64 + __builtin_ctzll(clear);
}

inline void clear_bits(uint64_t* bits, int s, int e) {
  const int i0 = s >> 6, i1 = (e - 1) >> 6;
  const uint64_t lo = ~uint64_t{0} << (s & 63);
  const uint64_t hi = ~uint64_t{0} >> (63 - ((e - 1) & 63));
  if (i0 == i1) {
    bits[i0] &= ~(lo & hi);
    return;
  }
  bits[i0] &= ~lo;
  for (int i = i0 + 1; i < i1; ++i) bits[i] = 0;
  bits[i1] &= ~hi;
}

// The first set bit in [s, e] (inclusive), or -1.
inline int first_bit(const uint64_t* bits, int s, int e) {
  int i = s >> 6;
  const int i1 = e >> 6;
  uint64_t m = bits[i] & (~uint64_t{0} << (s & 63));
  while (i < i1) {
    if (m != 0) return i * 64 + __builtin_ctzll(m);
    m = bits[++i];
  }
  m &= ~uint64_t{0} >> (63 - (e & 63));
  return m != 0 ? i * 64 + __builtin_ctzll(m) : -1;
}

// A component's size and, when asked, its pixels' extent along and across min_extent's
// direction, added run by run (in any order: sums and extrema).
struct Shape {
  const ComponentMinExtent& e;
  bool extent, across;
  long size = 0;
  bool first = true;
  float lo = 0, hi = 0;    // projections along the direction
  float clo = 0, chi = 0;  // ...and across it
  void add(int a, int b, int y) {
    size += b - a;
    if (extent) {
      const float ta = static_cast<float>(a) * e.dx + static_cast<float>(y) * e.dy;
      const float tb = ta + static_cast<float>(b - 1 - a) * e.dx;
      const float rl = std::min(ta, tb), rh = std::max(ta, tb);
      lo = first ? rl : std::min(lo, rl);
      hi = first ? rh : std::max(hi, rh);
    }
    if (across) {
      const float ta = static_cast<float>(y) * e.dx - static_cast<float>(a) * e.dy;
      const float tb = ta - static_cast<float>(b - 1 - a) * e.dy;
      const float rl = std::min(ta, tb), rh = std::max(ta, tb);
      clo = first ? rl : std::min(clo, rl);
      chi = first ? rh : std::max(chi, rh);
    }
    first = false;
  }
  bool keep(int min_px) const {
    if (size < min_px) return false;
    if (extent && hi - lo + 1 < e.length) return false;
    if (across && chi - clo + 1 > e.max_across) return false;
    return true;
  }
};

}  // namespace

void SeededComponents::reserve(cv::Size size) {
  words_ = (size.width + 63) / 64;
  const size_t wz = static_cast<size_t>(words_) + 1;
  if (set_bits_.size() < wz) set_bits_.resize(wz);
  // At most one run per two pixels of a row.
  const size_t runs = static_cast<size_t>(size.height) * static_cast<size_t>((size.width + 1) / 2);
  if (x0_.size() < runs) {
    x0_.resize(runs);
    x1_.resize(runs);
    row_of_.resize(runs);
    up_.resize(runs);
    down_.resize(runs);
    queue_.resize(runs);
    mark_.resize(runs);
  }
  if (row_start_.size() < static_cast<size_t>(size.height) + 1)
    row_start_.resize(static_cast<size_t>(size.height) + 1);
  const size_t plane = static_cast<size_t>(size.height) * wz;
  if (rest_bits_.size() < plane) {
    rest_bits_.resize(plane);
    seed_plane_.resize(plane);
  }
}

void SeededComponents::filter_from_seeds(const cv::Mat& seed, const cv::Mat& grow, int min_px,
                                         cv::Mat& dst, const MinExtent& min_extent) {
  const int w = seed.cols, h = seed.rows, ws = words_ + 1;
  uint64_t* rest = rest_bits_.data();
  uint64_t* sp = seed_plane_.data();
  for (int y = 0; y < h; ++y) {
    const size_t o = static_cast<size_t>(y) * static_cast<size_t>(ws);
    pack_row(seed.ptr<uint8_t>(y), grow.ptr<uint8_t>(y), w, rest + o, sp + o, words_);
  }
  dst.create(seed.size(), CV_8UC1);
  for (int y = 0; y < h; ++y) std::memset(dst.ptr<uint8_t>(y), 0, static_cast<size_t>(w));
  kept_y0_ = h;
  kept_y1_ = -1;
  uint16_t* x0 = x0_.data();
  uint16_t* x1 = x1_.data();
  int* row_of = row_of_.data();
  auto row_bits = [&](int y) { return rest + static_cast<size_t>(y) * static_cast<size_t>(ws); };
  int top = 0;
  // Takes the run of not yet walked pixels at (x, y) out of `rest` into the queue.
  auto take = [&](int y, int x) {
    uint64_t* r = row_bits(y);
    const int a = run_start(r, x), b = run_end(r, x);
    clear_bits(r, a, b);
    x0[top] = static_cast<uint16_t>(a);
    x1[top] = static_cast<uint16_t>(b);
    row_of[top] = y;
    ++top;
  };
  // From each seed pixel not yet reached, a breadth-first walk over the runs of the rows above
  // and below that touch the run 8-connectedly (a pixel of [a - 1, b] there); each run is found
  // when the walk reaches it and taken out of `rest`, so no pixel is walked twice and the runs
  // no seed reaches are never formed.
  for (int y = 0; y < h; ++y) {
    const uint64_t* sy = sp + static_cast<size_t>(y) * static_cast<size_t>(ws);
    uint64_t* ry = row_bits(y);
    for (int i = 0; i < words_; ++i) {
      uint64_t m;
      while ((m = sy[i] & ry[i]) != 0) {
        top = 0;
        take(y, i * 64 + __builtin_ctzll(m));
        Shape shape{min_extent, min_extent.length > 0, min_extent.max_across > 0};
        for (int done = 0; done < top; ++done) {
          const int a = x0[done], b = x1[done], yq = row_of[done];
          shape.add(a, b, yq);
          for (int ny = yq - 1; ny <= yq + 1; ny += 2) {
            if (ny < 0 || ny >= h) continue;
            const uint64_t* r = row_bits(ny);
            const int lo = std::max(a - 1, 0), hi = std::min(b, w - 1);
            for (int x = first_bit(r, lo, hi); x >= 0; x = first_bit(r, lo, hi)) take(ny, x);
          }
        }
        if (!shape.keep(min_px)) continue;
        for (int q = 0; q < top; ++q) {
          std::memset(dst.ptr<uint8_t>(row_of[q]) + x0[q], 255, static_cast<size_t>(x1[q] - x0[q]));
          kept_y0_ = std::min(kept_y0_, row_of[q]);
          kept_y1_ = std::max(kept_y1_, row_of[q]);
        }
      }
    }
  }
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
  if (!all_seeded) {
    filter_from_seeds(seed, grow, min_px, dst, min_extent);
    return;
  }
  // Every component is seeded (a plain size filter): all runs are walked.
  uint64_t* sb = set_bits_.data();
  uint16_t* x0 = x0_.data();
  uint16_t* x1 = x1_.data();
  int* row_of = row_of_.data();
  int* up = up_.data();
  int* down = down_.data();
  const int* row_start = row_start_.data();
  // 1. Runs of set pixels, row by row, and each run's neighbour runs by merging each pair of
  // rows once.
  int n = 0;
  for (int y = 0; y < h; ++y) {
    pack_row(seed.ptr<uint8_t>(y), nullptr, w, sb, nullptr, words_);
    row_start_[static_cast<size_t>(y)] = n;
    // Runs from the word's start bits (set, left neighbour clear) and end bits (clear, left
    // neighbour set), which alternate along the row; the zero word past the row closes the last.
    uint64_t carry = 0;
    int open = -1;  // start of the run not yet closed
    for (int i = 0; i <= words_; ++i) {
      const uint64_t m = sb[i];
      const uint64_t left = (m << 1) | carry;
      carry = m >> 63;
      uint64_t st = m & ~left, en = ~m & left;
      while (true) {
        if (open < 0) {
          if (st == 0) break;
          open = i * 64 + __builtin_ctzll(st);
          st &= st - 1;
        } else {
          if (en == 0) break;
          const int e = i * 64 + __builtin_ctzll(en);
          en &= en - 1;
          x0[n] = static_cast<uint16_t>(open);
          x1[n] = static_cast<uint16_t>(e);
          row_of[n] = y;
          ++n;
          open = -1;
        }
      }
    }
    // Each run's first run in the row above that ends at or after its start, and for the row
    // above, the same in this row (the walk's neighbour lookups), by merging the two sorted rows,
    // since every run is walked (measured: a binary search per run was a fifth of the filter's
    // time).
    if (y > 0) {
      const int p0 = row_start_[static_cast<size_t>(y - 1)],
                p1 = row_start_[static_cast<size_t>(y)];
      for (int q = p1, k = p0; q < n; ++q) {
        while (k < p1 && x1[k] < x0[q]) ++k;
        up[q] = k;
      }
      for (int q = p0, k = p1; q < p1; ++q) {
        while (k < n && x1[k] < x0[q]) ++k;
        down[q] = k;
      }
    }
  }
  row_start_[static_cast<size_t>(h)] = n;
  if (h > 0) {  // the first row has no row above, the last none below
    for (int q = 0; q < row_start_[1]; ++q) up[q] = 0;
    for (int q = row_start_[static_cast<size_t>(h - 1)]; q < n; ++q) down[q] = n;
  }
  // 2. From each run not yet reached, a breadth-first walk over the runs of the rows above and
  // below that touch it 8-connectedly ([c, d) touches [a, b) when c <= b and d >= a).
  uint8_t* mark = mark_.data();  // 0 unvisited, 1 visited and dropped, 2 kept
  int* queue = queue_.data();
  std::fill(mark, mark + n, uint8_t{0});
  for (int r0 = 0; r0 < n; ++r0) {
    if (mark[r0]) continue;
    int top = 0, done = 0;
    Shape shape{min_extent, min_extent.length > 0, min_extent.max_across > 0};
    queue[top++] = r0;
    mark[r0] = 1;
    while (done < top) {
      const int q = queue[done++];
      const int a = x0[q], b = x1[q], y = row_of[q];
      shape.add(a, b, y);
      for (int ny = y - 1; ny <= y + 1; ny += 2) {
        if (ny < 0 || ny >= h) continue;
        // From the first run of row ny that ends at or after a (runs are sorted and disjoint).
        const int end = row_start[ny + 1];
        for (int k = ny < y ? up[q] : down[q]; k < end && x0[k] <= b; ++k) {
          if (mark[k]) continue;
          mark[k] = 1;
          queue[top++] = k;
        }
      }
    }
    if (!shape.keep(min_px)) continue;
    for (int i = 0; i < top; ++i) mark[queue[i]] = 2;
  }
  // 3. The kept runs.
  dst.create(seed.size(), CV_8UC1);
  kept_y0_ = h;
  kept_y1_ = -1;
  for (int y = 0; y < h; ++y) {
    uint8_t* d = dst.ptr<uint8_t>(y);
    std::memset(d, 0, static_cast<size_t>(w));
    for (int r = row_start[y]; r < row_start[y + 1]; ++r) {
      if (mark[r] != 2) continue;
      std::memset(d + x0[r], 255, static_cast<size_t>(x1[r] - x0[r]));
      kept_y0_ = std::min(kept_y0_, y);
      kept_y1_ = y;
    }
  }
}

}  // namespace stereoflow
