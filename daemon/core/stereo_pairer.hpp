// Pairs the flow images of two unsynchronized cameras by capture time.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace stereoflow {

/// Pairs every left frame with the right frame nearest to it in capture time, or with one at
/// most the right camera's jitter bound farther than the nearest, decided as soon as that holds.
///
/// From the right camera's last kIntervalHistory intervals (known from kMinIntervals on) the
/// pairer keeps its interval I (their median) and a jitter bound J (2.5 times the median less
/// the second shortest): no credible interval is shorter than I - J. For a regular camera
/// (J <= I/3) a left frame at distance d after the latest right frame before it goes with that
/// frame when d <= I/2 (the next one cannot be more than J nearer), decided when the left frame
/// arrives; otherwise with the next right frame when it is at most J farther than the one
/// before (always, unless frames were lost), decided when it arrives. An irregular camera (or
/// too few intervals) keeps the strict rule: the frame before when d <= (I - J)/2, else the
/// nearest once a frame at or after the left one is here. `expire` and `finish` decide with the
/// frames at hand. I and J travel with each right frame, computed from the frames up to it, so
/// the outcome depends only on the two time series, not on thread timing: the offline runner
/// and the daemon pair alike (docs/algorithms.md, "Pairing unsynchronized cameras").
/// Entries are (t_ns, handle); the handle is the caller's (e.g. a ring-buffer slot). Fixed
/// capacity, no allocation.
///
/// A live daemon cannot wait forever, so under load its decisions also depend on when frames
/// arrived (`expire`). A recording therefore keeps the daemon's decisions (SEQ/pairs.csv) and a
/// replay `follow`s them, pairing exactly as the live run did.
class StereoPairer {
 public:
  struct Params {
    /// Pairs further apart than this are not stereo pairs (the left frame is reported
    /// unpaired). Default: 3/4 of a frame at 60 FPS.
    int64_t max_skew_ns = 12'500'000;
  };
  struct Entry {
    int64_t t_ns = 0;
    int handle = -1;
  };
  struct Pair {
    Entry left, right;    ///< right.handle == -1 when unpaired
    int64_t skew_ns = 0;  ///< t_right - t_left
    bool paired() const { return right.handle >= 0; }
  };
  static constexpr size_t kCapacity = 16;
  static constexpr size_t kIntervalHistory = 32;
  static constexpr size_t kMinIntervals = 8;
  static constexpr int64_t kUnpaired = INT64_MIN;
  /// A pairing decision taken elsewhere: the left frame at t_left_ns went with the right frame
  /// at t_right_ns (kUnpaired: with none).
  struct Decision {
    int64_t t_left_ns = 0;
    int64_t t_right_ns = kUnpaired;
  };

  StereoPairer() = default;
  explicit StereoPairer(const Params& p) : params_(p) {}

  /// Frames of each camera must come in increasing time. When the pending-left queue is full
  /// the oldest is dropped and counted.
  void push_left(Entry e);
  void push_right(Entry e);
  /// The next decided pair, oldest left first; false when none is decided yet.
  bool pop(Pair& out);
  /// Left frames older than `now_ns - wait_ns` are decided with the right frames at hand.
  void expire(int64_t now_ns, int64_t wait_ns);
  /// No more right frames will come: every pending left frame is decided.
  void finish() { finished_ = true; }
  /// Replays recorded decisions (sorted by t_left_ns) instead of pairing by time: a left frame
  /// with a decision is decided as recorded (unpaired at once; paired as soon as that right
  /// frame is here). A left frame without a decision, or whose recorded right frame is not in
  /// this stream (a later right frame came instead, or `finish`/`expire`), is paired by time.
  void follow(std::vector<Decision> decisions);
  /// The oldest right handle that a future pair may still use (-1 when none): slots older than
  /// it may be reused by the producer.
  int oldest_right_in_use() const { return nr_ ? rights_[rh_].handle : -1; }
  uint64_t dropped_left() const { return dropped_left_; }
  void reset();

 private:
  /// The right camera's interval and jitter bound as known at one right frame (0, 0: unknown).
  struct Cadence {
    int64_t interval_ns = 0, jitter_ns = 0;
    bool regular() const { return interval_ns > 0 && 3 * jitter_ns <= interval_ns; }
  };
  bool decide(const Entry& left, bool force, Pair& out);
  Cadence cadence() const;
  enum class Followed { kDecided, kWaiting, kNoDecision };
  Followed decide_as_recorded(const Entry& left, bool force, Pair& out);

  Params params_;
  std::array<Entry, kCapacity> lefts_{}, rights_{};
  std::array<Cadence, kCapacity> right_cadence_{};     // per right frame
  std::array<int64_t, kIntervalHistory> intervals_{};  // the right camera's latest, a ring
  size_t n_intervals_ = 0, next_interval_ = 0;
  int64_t last_right_t_ns_ = INT64_MIN;
  size_t lh_ = 0, nl_ = 0, rh_ = 0, nr_ = 0;
  int64_t expire_before_ns_ = INT64_MIN;
  bool finished_ = false;
  uint64_t dropped_left_ = 0;
  std::vector<Decision> decisions_;
  size_t next_decision_ = 0;
};

}  // namespace stereoflow
