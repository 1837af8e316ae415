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
    row_of_.resize(runs);
    up_.resize(runs);
    down_.resize(runs);
    queue_.resize(runs);
    seeded_.resize(runs);
    mark_.resize(runs);
  }
  if (row_start_.size() < static_cast<size_t>(size.height) + 1)
    row_start_.resize(static_cast<size_t>(size.height) + 1);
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
  const bool across = min_extent.max_across > 0;
  uint64_t* sb = set_bits_.data();
  uint64_t* kb = seed_bits_.data();
  uint16_t* x0 = x0_.data();
  uint16_t* x1 = x1_.data();
  int* row_of = row_of_.data();
  uint8_t* seeded = seeded_.data();
  int* up = up_.data();
  int* down = down_.data();
  const int* row_start = row_start_.data();
  // 1. Runs of set pixels, row by row, and whether each holds a seed pixel.
  // Grow masks are mostly isolated noise pixels that no seed reaches: with separate seeds, the
  // walk finds its neighbour runs by a binary search (only walked runs pay); when every run is
  // seeded (all are walked), by merging each pair of rows once.
  int n = 0;
  for (int y = 0; y < h; ++y) {
    const uint8_t* s = seed.ptr<uint8_t>(y);
    pack_row(s, all_seeded ? nullptr : grow.ptr<uint8_t>(y), w, sb, all_seeded ? nullptr : kb,
             words_);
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
          seeded[n] = all_seeded || any_bit(kb, open, e);
          ++n;
          open = -1;
        }
      }
    }
    // All seeded: each run's first run in the row above that ends at or after its start, and
    // for the row above, the same in this row (the walk's neighbour lookups), by merging the two
    // sorted rows, since every run is walked (measured: a binary search per run was a fifth of
    // the filter's time there; with separate seeds the walk searches, see above).
    if (y > 0 && all_seeded) {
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
  if (h > 0 && all_seeded) {  // the first row has no row above, the last none below
    for (int q = 0; q < row_start_[1]; ++q) up[q] = 0;
    for (int q = row_start_[static_cast<size_t>(h - 1)]; q < n; ++q) down[q] = n;
  }
  // 2. From each seeded run not yet reached, a breadth-first walk over the runs of the rows
  // above and below that touch it 8-connectedly ([c, d) touches [a, b) when c <= b and d >= a).
  // Runs no seed reaches (most of a noisy grow mask) are never walked.
  uint8_t* mark = mark_.data();  // 0 unvisited, 1 visited and dropped, 2 kept
  int* queue = queue_.data();
  std::fill(mark, mark + n, uint8_t{0});
  for (int r0 = 0; r0 < n; ++r0) {
    if (!seeded[r0] || mark[r0]) continue;
    int top = 0, done = 0;
    long size = 0;
    float lo = 0, hi = 0;    // the component's projections along min_extent's direction
    float clo = 0, chi = 0;  // ...and across it
    queue[top++] = r0;
    mark[r0] = 1;
    while (done < top) {
      const int q = queue[done++];
      const int a = x0[q], b = x1[q], y = row_of[q];
      size += b - a;
      if (extent) {
        const float ta =
            static_cast<float>(a) * min_extent.dx + static_cast<float>(y) * min_extent.dy;
        const float tb = ta + static_cast<float>(b - 1 - a) * min_extent.dx;
        const float rl = std::min(ta, tb), rh = std::max(ta, tb);
        lo = q == r0 ? rl : std::min(lo, rl);
        hi = q == r0 ? rh : std::max(hi, rh);
      }
      if (across) {
        const float ta =
            static_cast<float>(y) * min_extent.dx - static_cast<float>(a) * min_extent.dy;
        const float tb = ta - static_cast<float>(b - 1 - a) * min_extent.dy;
        const float rl = std::min(ta, tb), rh = std::max(ta, tb);
        clo = q == r0 ? rl : std::min(clo, rl);
        chi = q == r0 ? rh : std::max(chi, rh);
      }
      for (int ny = y - 1; ny <= y + 1; ny += 2) {
        if (ny < 0 || ny >= h) continue;
        // From the first run of row ny that ends at or after a (runs are sorted and disjoint).
        const int end = row_start[ny + 1];
        const int k0 =
            all_seeded ? (ny < y ? up[q] : down[q])
                       : static_cast<int>(std::lower_bound(x1 + row_start[ny], x1 + end, a) - x1);
        for (int k = k0; k < end && x0[k] <= b; ++k) {
          if (mark[k]) continue;
          mark[k] = 1;
          queue[top++] = k;
        }
      }
    }
    if (size < min_px) continue;
    if (extent && hi - lo + 1 < min_extent.length) continue;
    if (across && chi - clo + 1 > min_extent.max_across) continue;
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
