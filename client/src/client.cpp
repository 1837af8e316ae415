// The client's two halves: a REQ socket for control requests (one at a time, under a mutex,
// recreated after a timeout: ZeroMQ's "lazy pirate" pattern, because a REQ socket that lost
// its reply is stuck in the "expect reply" state) and a SUB socket owned by a subscriber
// thread that decodes [topic, payload] messages and calls back.
#include "stereoflow/client.hpp"

#include <atomic>
#include <cstdint>
#include <fstream>
#include <map>
#include <mutex>
#include <thread>

#include <zmq.hpp>
#include <zmq_addon.hpp>

#include "convert.hpp"

namespace stereoflow::client {

const char* error_code_name(ErrorCode code) {
  switch (code) {
    case ErrorCode::kUnspecified:
      return "UNSPECIFIED";
    case ErrorCode::kDecode:
      return "DECODE";
    case ErrorCode::kUnknownRequest:
      return "UNKNOWN_REQUEST";
    case ErrorCode::kInvalidArgument:
      return "INVALID_ARGUMENT";
    case ErrorCode::kOutOfRange:
      return "OUT_OF_RANGE";
    case ErrorCode::kFailedPrecondition:
      return "FAILED_PRECONDITION";
    case ErrorCode::kNotFound:
      return "NOT_FOUND";
    case ErrorCode::kInternal:
      return "INTERNAL";
    case ErrorCode::kUnavailable:
      return "UNAVAILABLE";
    case ErrorCode::kTimeout:
      return "TIMEOUT";
    case ErrorCode::kTransport:
      return "TRANSPORT";
    case ErrorCode::kBadReply:
      return "BAD_REPLY";
    case ErrorCode::kInvalidUsage:
      return "INVALID_USAGE";
  }
  return "UNKNOWN";
}

std::string Error::to_string() const {
  std::string s = std::string(error_code_name(code)) + ": " + message;
  if (!field.empty()) s += " (field " + field + ")";
  return s;
}

namespace {

constexpr const char* kTopicFrame = "flow";
constexpr const char* kTopicSummary = "flow.summary";
constexpr const char* kTopicStatus = "status";
constexpr const char* kTopicDepthFlow = "depth_flow";
constexpr const char* kTopicObjects = "objects";
constexpr const char* kTopicAvoidance = "avoidance";

Error make_error(ErrorCode code, std::string message) {
  return Error{code, std::move(message), {}};
}

// The Z85 key of a key file (docs/service.md): its first line that is neither empty nor a '#'
// comment. Empty, with `err` set, when there is none.
std::string read_key_file(const std::string& path, std::string& err) {
  std::ifstream in(path);
  if (!in) {
    err = path + ": cannot read the key file";
    return {};
  }
  std::string line;
  for (int n = 0; n < 64 && std::getline(in, line); ++n) {
    const size_t a = line.find_first_not_of(" \t\r");
    if (a == std::string::npos || line[a] == '#') continue;
    line = line.substr(a, line.find_last_not_of(" \t\r") - a + 1);
    uint8_t bin[32];
    if (line.size() != 40 || !zmq_z85_decode(bin, line.c_str())) break;
    return line;
  }
  err = path + ": expected a 40-character Z85 CURVE key (stereoflowctl keygen writes them)";
  return {};
}

// The CURVE keys of `o`; none when it names no key file, `err` set when they are unusable.
struct CurveKeys {
  std::string server_public, client_public, client_secret;
  bool enabled() const { return !server_public.empty(); }
};
CurveKeys load_curve_keys(const ClientOptions& o, std::string& err) {
  CurveKeys k;
  if (o.server_public_key_file.empty() && o.client_secret_key_file.empty()) return k;
  if (o.server_public_key_file.empty() || o.client_secret_key_file.empty()) {
    err = "CURVE needs both server_public_key_file and client_secret_key_file";
    return {};
  }
  if (!zmq_has("curve")) {
    err = "this libzmq is built without CURVE (libsodium)";
    return {};
  }
  k.server_public = read_key_file(o.server_public_key_file, err);
  if (!err.empty()) return {};
  k.client_secret = read_key_file(o.client_secret_key_file, err);
  if (!err.empty()) return {};
  char pub[41] = {};
  if (zmq_curve_public(pub, k.client_secret.c_str()) != 0) {
    err = o.client_secret_key_file + ": not a CURVE secret key";
    return {};
  }
  k.client_public = pub;
  return k;
}

}  // namespace

class Client::Impl {
 public:
  explicit Impl(ClientOptions o)
      : options(std::move(o)), ctx(1), keys(load_curve_keys(options, key_error)) {}

  // A CURVE client (before connect) when the options name keys.
  void secure(zmq::socket_t& sock) const {
    if (!keys.enabled()) return;
    sock.set(zmq::sockopt::curve_serverkey, keys.server_public);
    sock.set(zmq::sockopt::curve_publickey, keys.client_public);
    sock.set(zmq::sockopt::curve_secretkey, keys.client_secret);
  }

  ~Impl() {
    stop_subscriber();
    std::lock_guard lock(req_mutex);
    req.reset();
  }

  // Sends `request` and waits for a reply of kind `expected`. `read_only` requests are
  // retried on timeout; each attempt waits request_timeout.
  // `extra_wait` is added to the timeout for requests the daemon answers only later.
  Result<v1::Reply> call(v1::Request& request, v1::Reply::ResultCase expected, bool read_only,
                         std::chrono::milliseconds extra_wait = std::chrono::milliseconds{0}) {
    const auto timeout = options.request_timeout + extra_wait;
    if (!key_error.empty()) return make_error(ErrorCode::kInvalidUsage, key_error);
    std::lock_guard lock(req_mutex);
    request.set_request_id(++next_request_id);
    std::string bytes;
    if (!request.SerializeToString(&bytes)) {
      return make_error(ErrorCode::kInvalidUsage, "request could not be serialized");
    }
    const int attempts = 1 + (read_only ? std::max(0, options.read_retries) : 0);
    for (int attempt = 0; attempt < attempts; ++attempt) {
      try {
        if (!req) {
          req = std::make_unique<zmq::socket_t>(ctx, zmq::socket_type::req);
          req->set(zmq::sockopt::linger, 0);
          req->set(zmq::sockopt::maxmsgsize, options.max_message_bytes);
          secure(*req);
          req->connect(options.control_endpoint);
        }
        // The send only queues (the connection is made in the background), so it cannot block.
        if (!req->send(zmq::buffer(bytes), zmq::send_flags::dontwait)) {
          req.reset();
          continue;
        }
        zmq::pollitem_t item{req->handle(), 0, ZMQ_POLLIN, 0};
        zmq::poll(&item, 1, timeout);
        if (!(item.revents & ZMQ_POLLIN)) {
          req.reset();  // lazy pirate: a REQ socket without its reply cannot send again
          continue;
        }
        zmq::message_t msg;
        if (!req->recv(msg, zmq::recv_flags::dontwait)) {
          req.reset();
          continue;
        }
        v1::Reply reply;
        if (!reply.ParseFromArray(msg.data(), static_cast<int>(msg.size()))) {
          return make_error(ErrorCode::kBadReply, "reply from " + options.control_endpoint +
                                                      " is not a stereoflow.v1.Reply");
        }
        if (reply.has_error()) {
          const auto& e = reply.error();
          return Error{detail::from_proto(e.code()), e.message(), e.field()};
        }
        if (reply.request_id() != request.request_id()) {
          return make_error(ErrorCode::kBadReply,
                            "reply for request " + std::to_string(reply.request_id()) +
                                ", expected " + std::to_string(request.request_id()));
        }
        if (reply.result_case() != expected) {
          return make_error(ErrorCode::kBadReply, "reply of an unexpected kind (result field " +
                                                      std::to_string(reply.result_case()) + ")");
        }
        return reply;
      } catch (const zmq::error_t& e) {
        req.reset();
        return make_error(ErrorCode::kTransport,
                          "control endpoint " + options.control_endpoint + ": " + e.what());
      }
    }
    return make_error(ErrorCode::kTimeout, "no reply from " + options.control_endpoint +
                                               " within " + std::to_string(timeout.count()) +
                                               " ms (" + std::to_string(attempts) +
                                               (attempts == 1 ? " attempt)" : " attempts)"));
  }

  Result<void> start_subscriber(Subscription s) {
    stop_subscriber();
    if (!key_error.empty()) return make_error(ErrorCode::kInvalidUsage, key_error);
    std::unique_ptr<zmq::socket_t> sub;
    try {
      sub = std::make_unique<zmq::socket_t>(ctx, zmq::socket_type::sub);
      sub->set(zmq::sockopt::linger, 0);
      sub->set(zmq::sockopt::maxmsgsize, options.max_message_bytes);
      // SUB filters are prefixes: "flow" also lets "flow.summary" through; the thread matches
      // topics exactly.
      if (s.on_frame || s.on_summary) sub->set(zmq::sockopt::subscribe, kTopicFrame);
      if (s.on_status) sub->set(zmq::sockopt::subscribe, kTopicStatus);
      if (s.on_depth_flow) sub->set(zmq::sockopt::subscribe, kTopicDepthFlow);
      if (s.on_objects) sub->set(zmq::sockopt::subscribe, kTopicObjects);
      if (s.on_avoidance) sub->set(zmq::sockopt::subscribe, kTopicAvoidance);
      secure(*sub);
      sub->connect(options.pub_endpoint);
    } catch (const zmq::error_t& e) {
      return make_error(ErrorCode::kTransport,
                        "pub endpoint " + options.pub_endpoint + ": " + e.what());
    }
    {
      std::lock_guard lock(stats_mutex);
      stats = {};
    }
    stop_flag = false;
    // The socket moves to the thread; thread creation is the full barrier ZeroMQ requires.
    subscriber = std::thread([this, sock = std::move(sub), cb = std::move(s)]() mutable {
      run_subscriber(*sock, cb);
      sock.reset();
    });
    return {};
  }

  void stop_subscriber() {
    stop_flag = true;
    if (subscriber.joinable()) subscriber.join();
  }

  void run_subscriber(zmq::socket_t& sock, const Subscription& cb) {
    std::map<std::string, uint64_t> last_seq;
    std::vector<zmq::message_t> parts;
    v1::FlowFrame frame_msg;
    v1::FlowSummaryMsg summary_msg;
    v1::Status status_msg;
    v1::DepthFlowFrame df_msg;
    v1::ObjectsFrame objects_msg;
    v1::AvoidanceMsg avoidance_msg;
    FlowFrame frame;
    DepthFlowUpdate df;
    while (!stop_flag) {
      zmq::pollitem_t item{sock.handle(), 0, ZMQ_POLLIN, 0};
      try {
        zmq::poll(&item, 1, options.subscriber_poll);
        if (!(item.revents & ZMQ_POLLIN)) continue;
        parts.clear();
        if (!zmq::recv_multipart(sock, std::back_inserter(parts), zmq::recv_flags::dontwait))
          continue;
      } catch (const zmq::error_t&) {
        if (stop_flag) break;
        continue;
      }
      if (parts.size() != 2) {
        report(cb,
               "published message with " + std::to_string(parts.size()) + " frames, expected 2");
        continue;
      }
      const std::string topic = parts[0].to_string();
      const void* data = parts[1].data();
      const int size = static_cast<int>(parts[1].size());
      if (topic == kTopicFrame && cb.on_frame) {
        std::string error;
        if (!frame_msg.ParseFromArray(data, size) || !detail::from_proto(frame_msg, frame, error)) {
          report(cb, "topic flow: " + (error.empty() ? "not a FlowFrame" : error));
          continue;
        }
        count(topic, frame.header.sequence, last_seq, &SubscriberStats::frames);
        cb.on_frame(frame);
      } else if (topic == kTopicSummary && cb.on_summary) {
        if (!summary_msg.ParseFromArray(data, size)) {
          report(cb, "topic flow.summary: not a FlowSummaryMsg");
          continue;
        }
        const SummaryMessage m{detail::from_proto(summary_msg.header()),
                               detail::from_proto(summary_msg.summary())};
        count(topic, m.header.sequence, last_seq, &SubscriberStats::summaries);
        cb.on_summary(m);
      } else if (topic == kTopicStatus && cb.on_status) {
        if (!status_msg.ParseFromArray(data, size)) {
          report(cb, "topic status: not a Status");
          continue;
        }
        const Status st = detail::from_proto(status_msg);
        count(topic, st.sequence, last_seq, &SubscriberStats::statuses);
        cb.on_status(st);
      } else if (topic == kTopicDepthFlow && cb.on_depth_flow) {
        std::string error;
        if (!df_msg.ParseFromArray(data, size) || !detail::from_proto(df_msg, df, error)) {
          report(cb, "topic depth_flow: " + (error.empty() ? "not a DepthFlowFrame" : error));
          continue;
        }
        count(topic, df.header.sequence, last_seq, &SubscriberStats::depth_flows);
        cb.on_depth_flow(df);
      } else if (topic == kTopicObjects && cb.on_objects) {
        if (!objects_msg.ParseFromArray(data, size)) {
          report(cb, "topic objects: not an ObjectsFrame");
          continue;
        }
        const ObjectsMessage m = detail::from_proto(objects_msg);
        count(topic, m.header.sequence, last_seq, &SubscriberStats::objects);
        cb.on_objects(m);
      } else if (topic == kTopicAvoidance && cb.on_avoidance) {
        if (!avoidance_msg.ParseFromArray(data, size)) {
          report(cb, "topic avoidance: not an AvoidanceMsg");
          continue;
        }
        const AvoidanceMessage m = detail::from_proto(avoidance_msg);
        count(topic, m.header.sequence, last_seq, &SubscriberStats::avoidances);
        cb.on_avoidance(m);
      }
    }
  }

  void count(const std::string& topic, uint64_t seq, std::map<std::string, uint64_t>& last,
             uint64_t SubscriberStats::*counter) {
    std::lock_guard lock(stats_mutex);
    ++(stats.*counter);
    auto it = last.find(topic);
    // A sequence that goes backwards is a daemon restart, not a loss.
    if (it != last.end() && seq > it->second + 1) stats.sequence_gaps += seq - it->second - 1;
    last[topic] = seq;
  }

  void report(const Subscription& cb, std::string message) {
    {
      std::lock_guard lock(stats_mutex);
      ++stats.decode_errors;
    }
    if (cb.on_error) cb.on_error(make_error(ErrorCode::kBadReply, std::move(message)));
  }

  ClientOptions options;
  zmq::context_t ctx;
  std::string key_error;  // why the options' key files are unusable; set before `keys`
  CurveKeys keys;
  std::mutex req_mutex;
  std::unique_ptr<zmq::socket_t> req;
  uint64_t next_request_id = 0;
  std::thread subscriber;
  std::atomic<bool> stop_flag{false};
  mutable std::mutex stats_mutex;
  SubscriberStats stats;
};

Client::Client(ClientOptions options) : impl_(std::make_unique<Impl>(std::move(options))) {}
Client::~Client() = default;

const ClientOptions& Client::options() const { return impl_->options; }

Result<void> Client::subscribe(Subscription subscription) {
  return impl_->start_subscriber(std::move(subscription));
}

void Client::unsubscribe() { impl_->stop_subscriber(); }

SubscriberStats Client::subscriber_stats() const {
  std::lock_guard lock(impl_->stats_mutex);
  return impl_->stats;
}

Result<Status> Client::status() {
  v1::Request req;
  req.mutable_get_status();
  auto r = impl_->call(req, v1::Reply::kStatus, true);
  if (!r) return r.error();
  return detail::from_proto(r->status());
}

Result<std::optional<FlowFrame>> Client::latest(bool include_points) {
  v1::Request req;
  req.mutable_get_latest_flow()->set_include_points(include_points);
  auto r = impl_->call(req, v1::Reply::kLatestFlow, true);
  if (!r) return r.error();
  const auto& lf = r->latest_flow();
  if (!lf.available()) return std::optional<FlowFrame>{};
  FlowFrame frame;
  std::string error;
  if (!detail::from_proto(lf.frame(), frame, error)) return make_error(ErrorCode::kBadReply, error);
  return std::optional<FlowFrame>(std::move(frame));
}

Result<std::optional<Snapshot>> Client::snapshot() {
  v1::Request req;
  req.mutable_get_snapshot();
  auto r = impl_->call(req, v1::Reply::kSnapshot, true, impl_->options.snapshot_wait);
  if (!r) return r.error();
  // The daemon answers with an empty reply (no frame) before its first processed pair.
  if (!r->snapshot().has_frame() && r->snapshot().left().data().empty()) {
    return std::optional<Snapshot>{};
  }
  Snapshot snap;
  std::string error;
  if (!detail::from_proto(r->snapshot(), snap, error))
    return make_error(ErrorCode::kBadReply, error);
  return std::optional<Snapshot>(std::move(snap));
}

Result<std::optional<LatestDepthFlow>> Client::latest_depth_flow(bool include_grid) {
  v1::Request req;
  req.mutable_get_latest_depth_flow()->set_include_grid(include_grid);
  auto r = impl_->call(req, v1::Reply::kLatestDepthFlow, true);
  if (!r) return r.error();
  const auto& l = r->latest_depth_flow();
  if (!l.available()) return std::optional<LatestDepthFlow>{};
  LatestDepthFlow out;
  std::string error;
  if (!detail::from_proto(l.depth_flow(), out.depth_flow, error))
    return make_error(ErrorCode::kBadReply, error);
  out.objects = detail::from_proto(l.objects());
  out.avoidance = detail::from_proto(l.avoidance());
  return std::optional<LatestDepthFlow>(std::move(out));
}

Result<std::optional<ObjectsMessage>> Client::latest_objects() {
  auto r = latest_depth_flow(false);
  if (!r) return r.error();
  if (!r.value()) return std::optional<ObjectsMessage>{};
  return std::optional<ObjectsMessage>(std::move(r.value()->objects));
}

Result<OdometryAck> Client::send_odometry(const std::vector<OdometrySample>& samples) {
  v1::Request req;
  v1::StreamOdometry* m = req.mutable_stream_odometry();
  for (const OdometrySample& s : samples) {
    v1::OdometrySample* o = m->add_samples();
    o->set_t_ns(s.t_ns);
    if (const auto* T = std::get_if<Transform4d>(&s.motion)) {
      for (double v : *T) o->mutable_pose()->add_m(v);
    } else {
      const Twist& tw = std::get<Twist>(s.motion);
      v1::Twist* t = o->mutable_twist();
      t->mutable_linear_mps()->set_x(tw.linear_mps.x);
      t->mutable_linear_mps()->set_y(tw.linear_mps.y);
      t->mutable_linear_mps()->set_z(tw.linear_mps.z);
      t->mutable_angular_radps()->set_x(tw.angular_radps.x);
      t->mutable_angular_radps()->set_y(tw.angular_radps.y);
      t->mutable_angular_radps()->set_z(tw.angular_radps.z);
    }
  }
  auto r = impl_->call(req, v1::Reply::kStreamOdometry, false);
  if (!r) return r.error();
  const auto& a = r->stream_odometry();
  return OdometryAck{a.accepted(), a.samples_total(), a.last_t_ns()};
}

Result<OpeningResult> Client::fit_opening(const OpeningRequest& q) {
  v1::Request req;
  auto* m = req.mutable_fit_opening();
  for (const Vec3& p : q.polyline) {
    m->add_polyline(p.x);
    m->add_polyline(p.y);
    m->add_polyline(p.z);
  }
  m->set_circle_radius_m(q.circle_radius_m);
  m->set_axisymmetric(q.axisymmetric);
  for (double v : q.t_world_container) m->add_t_world_container(v);
  m->set_bound_translation_m(q.bound_translation_m);
  m->set_bound_rotation_rad(q.bound_rotation_rad);
  m->set_bound_scale(q.bound_scale);
  m->set_wall_m(q.wall_m);
  m->set_pairs(q.pairs);
  auto r = impl_->call(req, v1::Reply::kFitOpening, false, impl_->options.snapshot_wait);
  if (!r) return r.error();
  const v1::FitOpeningReply& f = r->fit_opening();
  OpeningResult out;
  out.fitted = f.fitted();
  out.reason = f.reason();
  for (int i = 0; i < std::min(16, f.t_world_container_size()); ++i)
    out.t_world_container[i] = f.t_world_container(i);
  out.centre = {f.centre().x(), f.centre().y(), f.centre().z()};
  out.axis = {f.axis().x(), f.axis().y(), f.axis().z()};
  out.scale = f.scale();
  out.quality = f.quality();
  out.matched_left = f.matched_left();
  out.matched_right = f.matched_right();
  out.evaluations = f.evaluations();
  out.fit_ms = f.fit_ms();
  out.margin = f.margin();
  out.competitor = {f.competitor().x(), f.competitor().y(), f.competitor().z()};
  out.stereo_support = f.stereo_support();
  out.wall_m = f.wall_m();
  out.pairs = f.pairs();
  out.modes = f.modes();
  out.spread_centre_m = f.spread_centre_m();
  out.spread_axis_deg = f.spread_axis_deg();
  return out;
}

Result<uint64_t> Client::set_roi(const Roi& roi) {
  v1::Request req;
  detail::to_proto(roi, *req.mutable_set_roi());
  auto r = impl_->call(req, v1::Reply::kSetRoi, false);
  if (!r) return r.error();
  return r->set_roi().roi_version();
}

Result<uint64_t> Client::clear_roi() {
  v1::Request req;
  req.mutable_clear_roi();
  auto r = impl_->call(req, v1::Reply::kClearRoi, false);
  if (!r) return r.error();
  return r->clear_roi().roi_version();
}

Result<uint32_t> Client::set_camera_pose(int64_t t_ns, const Transform4d& T_world_camera) {
  v1::Request req;
  auto* p = req.mutable_set_camera_pose();
  p->set_t_ns(t_ns);
  for (double v : T_world_camera) p->add_t_world_camera(v);
  auto r = impl_->call(req, v1::Reply::kSetCameraPose, false);
  if (!r) return r.error();
  return r->set_camera_pose().poses_held();
}

Result<uint64_t> Client::set_source_container(const SourceContainer& container) {
  v1::Request req;
  detail::to_proto(container, *req.mutable_set_source_container());
  auto r = impl_->call(req, v1::Reply::kSetSourceContainer, false);
  if (!r) return r.error();
  return r->set_source_container().container_version();
}

Result<uint64_t> Client::clear_source_container() {
  v1::Request req;
  req.mutable_clear_source_container();
  auto r = impl_->call(req, v1::Reply::kClearSourceContainer, false);
  if (!r) return r.error();
  return r->clear_source_container().container_version();
}

Result<uint32_t> Client::set_container_pose(int64_t t_ns, const Transform4d& T_world_container) {
  v1::Request req;
  auto* p = req.mutable_set_container_pose();
  p->set_t_ns(t_ns);
  for (double v : T_world_container) p->add_t_world_container(v);
  auto r = impl_->call(req, v1::Reply::kSetContainerPose, false);
  if (!r) return r.error();
  return r->set_container_pose().poses_held();
}

Result<Config> Client::get_config() {
  v1::Request req;
  req.mutable_get_config();
  auto r = impl_->call(req, v1::Reply::kConfig, true);
  if (!r) return r.error();
  Config c;
  c.yaml = r->config().yaml();
  for (const auto& p : r->config().params()) c.params.push_back(detail::from_proto(p));
  c.params_version = r->config().params_version();
  return c;
}

Result<ParamsUpdate> Client::set_params(const std::vector<std::pair<std::string, double>>& params) {
  v1::Request req;
  auto* sp = req.mutable_set_params();
  for (const auto& [name, value] : params) {
    auto* pv = sp->add_params();
    pv->set_name(name);
    pv->set_value(value);
  }
  auto r = impl_->call(req, v1::Reply::kSetParams, false);
  if (!r) return r.error();
  ParamsUpdate u;
  for (const auto& p : r->set_params().params()) u.params.push_back(detail::from_proto(p));
  u.params_version = r->set_params().params_version();
  return u;
}

Result<bool> Client::pause() {
  v1::Request req;
  req.mutable_pause();
  auto r = impl_->call(req, v1::Reply::kPause, false);
  if (!r) return r.error();
  return r->pause().paused();
}

Result<bool> Client::resume() {
  v1::Request req;
  req.mutable_resume();
  auto r = impl_->call(req, v1::Reply::kResume, false);
  if (!r) return r.error();
  return r->resume().paused();
}

Result<RecordingState> Client::start_recording(const std::string& dir,
                                               const std::string& image_format, double max_seconds,
                                               uint64_t max_bytes) {
  v1::Request req;
  auto* s = req.mutable_start_recording();
  s->set_dir(dir);
  s->set_image_format(image_format);
  s->set_max_seconds(max_seconds);
  s->set_max_bytes(max_bytes);
  // The daemon answers after it has allocated and touched the recording's buffers (the frame
  // ring and each camera's flow state: ~170 MB at 640x480 the first time) and written calib.yaml
  // and config.yaml;
  // at load 10-14 that took longer than the 1 s request timeout, and a started recording was
  // reported as a timeout.
  auto r = impl_->call(req, v1::Reply::kStartRecording, false, std::chrono::seconds(10));
  if (!r) return r.error();
  return detail::from_proto(r->start_recording());
}

Result<RecordingState> Client::stop_recording() {
  v1::Request req;
  req.mutable_stop_recording();
  // The daemon answers once its writer has written what is queued (at most 60 s, then it drops
  // the rest and says so): a loaded machine took more than the 1 s request timeout for 1 s of
  // recording, and the stop was reported as a timeout although it succeeded.
  auto r = impl_->call(req, v1::Reply::kStopRecording, false, std::chrono::seconds(60));
  if (!r) return r.error();
  return detail::from_proto(r->stop_recording());
}

}  // namespace stereoflow::client
