// Pairs the flow images of two unsynchronized cameras by capture time.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace stereoflow {

/// Pairs every left frame with the right frame nearest to it in capture time.
///
/// The decision for a left frame is taken as soon as it is determined: when the latest right
/// frame before it is closer than half the right camera's shortest credible frame interval (the
/// next one cannot be nearer), when a right frame at or after it has arrived (the nearest is
/// then that one or the one before), or when the caller says no more right frames can come in
/// time (`expire`, `finish`). The shortest credible interval is the second shortest of the
/// right camera's last kIntervalHistory intervals less 1.5 times its distance to their median,
/// known from
/// kMinIntervals intervals on; it travels with each right frame, computed from the frames up to
/// it. So the outcome depends only on the two time series, not on thread timing: the offline
/// runner and the daemon pair alike (docs/algorithms.md, "Pairing unsynchronized cameras").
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
    Entry left, right;   ///< right.handle == -1 when unpaired
    int64_t skew_ns = 0; ///< t_right - t_left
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
  bool decide(const Entry& left, bool force, Pair& out);
  int64_t shortest_credible_interval_ns() const;
  enum class Followed { kDecided, kWaiting, kNoDecision };
  Followed decide_as_recorded(const Entry& left, bool force, Pair& out);

  Params params_;
  std::array<Entry, kCapacity> lefts_{}, rights_{};
  std::array<int64_t, kCapacity> right_credible_ns_{};  // per right frame; 0: not known yet
  std::array<int64_t, kIntervalHistory> intervals_{};    // the right camera's latest, a ring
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
