#include "daemon/service/foxglove_server.hpp"

#include <algorithm>
#include <map>
#include <mutex>
#include <stdexcept>
#include <vector>

#include <nlohmann/json.hpp>

#include "daemon/capture/start_clock.hpp"
#include "daemon/service/foxglove_images.hpp"
#include "daemon/service/foxglove_scene.hpp"
#include "daemon/service/log.hpp"
#include "daemon/service/ws_transport.hpp"
#include "descriptor_set.hpp"
#include "foxglove/PointCloud.pb.h"
#include "stereoflow/v1/depth_flow.pb.h"
#include "stereoflow/v1/flow.pb.h"

namespace stereoflow {
namespace {

using json = nlohmann::json;
using ClientId = WsTransport::ClientId;

constexpr const char* kSubprotocol = "foxglove.websocket.v1";
constexpr uint8_t kMessageData = 1;  // server binary opcodes
constexpr uint8_t kTime = 2;

std::string base64(const std::string& in) {
  static const char* t = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((in.size() + 2) / 3 * 4);
  size_t i = 0;
  for (; i + 2 < in.size(); i += 3) {
    const uint32_t v =
        (uint32_t(uint8_t(in[i])) << 16) | (uint32_t(uint8_t(in[i + 1])) << 8) | uint8_t(in[i + 2]);
    for (int k = 18; k >= 0; k -= 6) out += t[(v >> k) & 63];
  }
  if (i < in.size()) {
    uint32_t v = uint32_t(uint8_t(in[i])) << 16;
    if (i + 1 < in.size()) v |= uint32_t(uint8_t(in[i + 1])) << 8;
    out += t[(v >> 18) & 63];
    out += t[(v >> 12) & 63];
    out += i + 1 < in.size() ? t[(v >> 6) & 63] : '=';
    out += '=';
  }
  return out;
}

// A Foxglove channel: a daemon topic forwarded as it is, or converted (points; the scene, sent
// with every summary and when the volumes in force change).
enum class Convert { kNone, kPoints, kScene, kImages };
struct Channel {
  uint32_t id;
  const char* daemon_topic;
  const char* topic;
  const char* schema;
  Convert convert;
};
constexpr uint32_t kSceneChannel = 6;
const Channel kChannels[] = {
    {1, "flow", "/flow/points", "foxglove.PointCloud", Convert::kPoints},
    {2, "flow.summary", "/flow/summary", "stereoflow.v1.FlowSummaryMsg", Convert::kNone},
    {3, "status", "/status", "stereoflow.v1.Status", Convert::kNone},
    {4, "objects", "/depth_flow/objects", "stereoflow.v1.ObjectsFrame", Convert::kNone},
    {5, "avoidance", "/depth_flow/avoidance", "stereoflow.v1.AvoidanceMsg", Convert::kNone},
    {kSceneChannel, "flow.summary", "/scene", "foxglove.SceneUpdate", Convert::kScene},
    // From the pipeline's frames through FoxgloveImages, not from a topic.
    {7, "", "/camera/left", "foxglove.CompressedImage", Convert::kImages},
    {8, "", "/camera/right", "foxglove.CompressedImage", Convert::kImages},
    {9, "", "/camera/left/calibration", "foxglove.CameraCalibration", Convert::kImages},
    {10, "", "/camera/right/calibration", "foxglove.CameraCalibration", Convert::kImages},
    {11, "", "/tf", "foxglove.FrameTransform", Convert::kImages},
};
constexpr uint32_t kImageChannel[2] = {7, 8}, kCalibrationChannel[2] = {9, 10}, kTfChannel = 11;

}  // namespace

struct FoxgloveServer::Impl {
  Impl(zmq::context_t& ctx, std::string feed_endpoint, FoxgloveConfig cfg,
       const ServiceState& state)
      : config(std::move(cfg)),
        feed(std::move(feed_endpoint)),
        sub(ctx, zmq::socket_type::sub),
        scene(state),
        images(config, state.rectifier_ptr()) {}

  struct Client {
    std::map<uint32_t, uint32_t> subscriptions;  // subscription id -> channel id
  };

  FoxgloveConfig config;
  std::string feed;
  zmq::socket_t sub;
  WsTransport ws;
  std::map<ClientId, Client> clients;
  std::string advertise;  // the advertise message, the same for every client
  std::atomic<bool> stopping{false};
  std::atomic<uint64_t> n_clients{0}, sent{0}, dropped{0};
  // Reused per message.
  v1::FlowFrame frame;
  v1::FlowSummaryMsg summary;
  v1::ObjectsFrame objects;
  foxglove::PointCloud cloud;
  uint64_t time_ns = 0;  // the last Time sent: the capture clock of the newest update
  FoxgloveScene scene;
  FoxgloveImages images;
  FoxgloveImages::Encoded encoded;  // swapped with the encoder's
  bool scene_due = false;  // a client subscribed to /scene: send it without waiting for a summary
  std::string in, payload, packet;

  void text(ClientId h, const std::string& s) { ws.send(h, s.data(), s.size(), false); }
  void status(ClientId h, int level, const std::string& message) {
    text(h, json{{"op", "status"}, {"level", level}, {"message", message}}.dump());
  }

  void on_open(ClientId h) {
    clients[h] = Client{};
    n_clients.store(clients.size());
    const json info = {{"op", "serverInfo"},
                       {"name", "stereoflowd"},
                       {"capabilities", json::array({"time"})},
                       {"supportedEncodings", json::array()},
                       {"metadata", json::object()}};
    text(h, info.dump());
    text(h, advertise);
  }

  void on_close(ClientId h) {
    clients.erase(h);
    n_clients.store(clients.size());
    subscriptions_changed();
  }

  void subscriptions_changed() {
    bool any = false;
    for (const Channel& ch : kChannels) any |= ch.convert == Convert::kImages && wanted(ch.id);
    images.set_wanted(any);
  }

  void images_if_ready() {
    if (!images.take(encoded)) return;
    for (int side = 0; side < 2; ++side) {
      const uint64_t t = static_cast<uint64_t>(encoded.t_ns[side]);
      deliver(kCalibrationChannel[side], t, encoded.calibration[side]);
      deliver(kImageChannel[side], t, encoded.image[side]);
    }
    for (const std::string& tf : encoded.transforms)
      deliver(kTfChannel, static_cast<uint64_t>(encoded.t_ns[0]), tf);
  }

  void on_message(ClientId h, bool binary, const std::string& payload) {
    auto it = clients.find(h);
    if (it == clients.end()) return;
    if (binary) {
      status(h, 2, "client publishing and services are not supported by stereoflowd");
      return;
    }
    const json m = json::parse(payload, nullptr, /*allow_exceptions=*/false);
    if (!m.is_object() || !m.contains("op") || !m["op"].is_string()) {
      status(h, 2, "a client message must be a JSON object with an \"op\"");
      return;
    }
    const std::string op = m["op"];
    Client& c = it->second;
    if (op == "subscribe") {
      if (!m.contains("subscriptions") || !m["subscriptions"].is_array()) {
        status(h, 2, "subscribe: \"subscriptions\" must be an array");
        return;
      }
      for (const json& s : m["subscriptions"]) {
        if (!s.is_object() || !s.contains("id") || !s.contains("channelId") ||
            !s["id"].is_number_unsigned() || !s["channelId"].is_number_unsigned()) {
          status(h, 2, "subscribe: each subscription needs unsigned \"id\" and \"channelId\"");
          continue;
        }
        const uint32_t id = s["id"], channel = s["channelId"];
        const bool known = std::any_of(std::begin(kChannels), std::end(kChannels),
                                       [&](const Channel& ch) { return ch.id == channel; });
        if (!known) {
          status(h, 2, "subscribe: no channel " + std::to_string(channel));
        } else if (c.subscriptions.count(id)) {
          status(h, 2, "subscribe: subscription id " + std::to_string(id) + " is in use");
        } else {
          c.subscriptions[id] = channel;
          scene_due |= channel == kSceneChannel;
        }
      }
    } else if (op == "unsubscribe") {
      if (!m.contains("subscriptionIds") || !m["subscriptionIds"].is_array()) {
        status(h, 2, "unsubscribe: \"subscriptionIds\" must be an array");
        return;
      }
      for (const json& id : m["subscriptionIds"])
        if (id.is_number_unsigned()) c.subscriptions.erase(id.get<uint32_t>());
    } else {
      status(h, 1, "operation \"" + op + "\" is not supported by stereoflowd");
    }
    subscriptions_changed();
  }

  bool wanted(uint32_t channel) const {
    for (const auto& [h, c] : clients)
      for (const auto& [id, ch] : c.subscriptions)
        if (ch == channel) return true;
    return false;
  }

  // The "time" capability: the server's clock is the capture clock (CLOCK_MONOTONIC) of the
  // newest update, the log time of every message; sent to every client whenever it advances.
  void advance_time(uint64_t t_ns) {
    if (t_ns <= time_ns) return;
    time_ns = t_ns;
    const size_t limit = static_cast<size_t>(config.client_buffer_kib) << 10;
    char msg[9];
    msg[0] = static_cast<char>(kTime);
    for (int i = 0; i < 8; ++i) msg[1 + i] = static_cast<char>((t_ns >> (8 * i)) & 0xFF);
    for (auto& [h, c] : clients) {
      if (ws.buffered(h) + sizeof msg > limit) {
        dropped.fetch_add(1, std::memory_order_relaxed);
        continue;
      }
      if (ws.send(h, msg, sizeof msg, true)) sent.fetch_add(1, std::memory_order_relaxed);
    }
  }

  // The left capture time of a pipeline update (its points, its summary or, depth flow alone,
  // its objects), before any of its messages is delivered.
  void time_from(const std::string& topic, const zmq::message_t& body) {
    if (clients.empty()) return;
    const void* data = body.data();
    const int size = static_cast<int>(body.size());
    if (topic == "flow" && frame.ParseFromArray(data, size))
      advance_time(static_cast<uint64_t>(frame.header().t_left_ns()));
    else if (topic == "flow.summary" && summary.ParseFromArray(data, size))
      advance_time(static_cast<uint64_t>(summary.header().t_left_ns()));
    else if (topic == "objects" && objects.ParseFromArray(data, size))
      advance_time(static_cast<uint64_t>(objects.header().t_left_ns()));
  }

  void deliver(uint32_t channel, uint64_t t_ns, const std::string& data) {
    const size_t limit = static_cast<size_t>(config.client_buffer_kib) << 10;
    for (auto& [h, c] : clients) {
      for (const auto& [id, ch] : c.subscriptions) {
        if (ch != channel) continue;
        if (ws.buffered(h) + data.size() > limit) {
          dropped.fetch_add(1, std::memory_order_relaxed);
          continue;
        }
        packet.resize(13 + data.size());
        packet[0] = static_cast<char>(kMessageData);
        for (int i = 0; i < 4; ++i) packet[1 + i] = static_cast<char>((id >> (8 * i)) & 0xFF);
        for (int i = 0; i < 8; ++i) packet[5 + i] = static_cast<char>((t_ns >> (8 * i)) & 0xFF);
        std::copy(data.begin(), data.end(), packet.begin() + 13);
        if (ws.send(h, packet.data(), packet.size(), true))
          sent.fetch_add(1, std::memory_order_relaxed);
      }
    }
  }

  void send_scene(int64_t t_ns, const v1::FlowSummary* s) {
    scene.update(t_ns, s, payload);
    deliver(kSceneChannel, static_cast<uint64_t>(t_ns), payload);
    scene_due = false;
  }

  // The scene when a subscriber has not got it yet or the volumes changed (between summaries).
  void scene_if_due() {
    if (wanted(kSceneChannel) && (scene_due || scene.changed()))
      send_scene(monotonic_now_ns(), nullptr);
  }

  void on_daemon_message(const std::string& topic, const zmq::message_t& body) {
    time_from(topic, body);
    bool parsed = false;
    for (const Channel& ch : kChannels) {
      if (ch.convert == Convert::kImages || topic != ch.daemon_topic || !wanted(ch.id)) continue;
      if (!parsed) in.assign(static_cast<const char*>(body.data()), body.size());
      parsed = true;
      const std::string& bytes = in;
      uint64_t t_ns = static_cast<uint64_t>(monotonic_now_ns());
      if (ch.convert == Convert::kScene) {
        if (!summary.ParseFromString(bytes)) continue;
        send_scene(summary.header().t_left_ns(), &summary.summary());
      } else if (ch.convert == Convert::kPoints) {
        if (!frame.ParseFromString(bytes)) continue;
        const v1::PointCloud& p = frame.points();
        t_ns = static_cast<uint64_t>(frame.header().t_left_ns());
        cloud.Clear();
        cloud.mutable_timestamp()->set_seconds(static_cast<int64_t>(t_ns / 1000000000));
        cloud.mutable_timestamp()->set_nanos(static_cast<int32_t>(t_ns % 1000000000));
        cloud.set_frame_id(p.frame_id().empty() ? "world" : p.frame_id());
        cloud.mutable_pose()->mutable_orientation()->set_w(1.0);
        cloud.set_point_stride(p.point_stride());
        for (const auto& f : p.fields()) {
          auto* g = cloud.add_fields();
          g->set_name(f.name());
          g->set_offset(f.offset());
          g->set_type(static_cast<foxglove::PackedElementField::NumericType>(f.type()));
        }
        cloud.set_data(p.data());
        cloud.SerializeToString(&payload);
        deliver(ch.id, t_ns, payload);
      } else {
        if (ch.id == 2 && summary.ParseFromString(bytes))
          t_ns = static_cast<uint64_t>(summary.header().t_left_ns());
        deliver(ch.id, t_ns, bytes);
      }
    }
  }

  void listen() {
    WsTransport::Handlers hs;
    hs.validate = [this](const std::vector<std::string>& offered, std::string& chosen) {
      if (clients.size() >= static_cast<size_t>(config.max_clients)) return 503;
      if (std::find(offered.begin(), offered.end(), kSubprotocol) == offered.end()) return 400;
      chosen = kSubprotocol;
      return 0;
    };
    hs.open = [this](ClientId h) { on_open(h); };
    hs.close = [this](ClientId h) { on_close(h); };
    hs.message = [this](ClientId h, bool binary, const std::string& p) {
      on_message(h, binary, p);
    };
    try {
      ws.listen(config.address, config.port, std::move(hs));
    } catch (const std::exception& e) {
      throw std::runtime_error(std::string("foxglove: ") + e.what());
    }

    json channels = json::array();
    for (const Channel& ch : kChannels) {
      channels.push_back({{"id", ch.id},
                          {"topic", ch.topic},
                          {"encoding", "protobuf"},
                          {"schemaName", ch.schema},
                          {"schema", base64(file_descriptor_set(ch.schema))},
                          {"schemaEncoding", "protobuf"}});
    }
    advertise = json{{"op", "advertise"}, {"channels", channels}}.dump();

    sub.set(zmq::sockopt::rcvhwm, 64);  // a stalled server loses messages, the daemon never waits
    sub.set(zmq::sockopt::linger, 0);
    for (const Channel& ch : kChannels)
      if (ch.convert != Convert::kImages) sub.set(zmq::sockopt::subscribe, ch.daemon_topic);
    sub.connect(feed);
  }

  void run() {
    zmq::message_t topic, body;
    // One wait for both sources: a client's frames and the feed (its ZMQ_FD signals an edge
    // once what it announced is drained, hence the events check first). The 5 ms bound is for
    // the encoded images, the stop flag, and a feed left undrained by the cap below.
    const int feed_fd = static_cast<int>(sub.get(zmq::sockopt::fd));
    while (!stopping.load(std::memory_order_acquire)) {
      if (!(sub.get(zmq::sockopt::events) & ZMQ_POLLIN)) ws.wait(feed_fd, 5);
      for (int n = 0; n < 256; ++n) {
        if (!sub.recv(topic, zmq::recv_flags::dontwait)) break;
        if (!topic.more() || !sub.recv(body, zmq::recv_flags::none)) continue;
        while (body.more() && sub.recv(body, zmq::recv_flags::none)) {
        }
        on_daemon_message(topic.to_string(), body);
      }
      scene_if_due();
      images_if_ready();
      ws.poll();  // write what was just queued, without waiting for the next round
    }
    ws.close_all("stereoflowd stops");
  }
};

FoxgloveServer::FoxgloveServer(zmq::context_t& ctx, std::string feed, FoxgloveConfig config,
                               const ServiceState& state)
    : impl_(std::make_unique<Impl>(ctx, std::move(feed), std::move(config), state)) {}

FoxgloveServer::~FoxgloveServer() { stop(); }

void FoxgloveServer::start() {
  if (thread_.joinable()) return;
  impl_->listen();
  port_.store(impl_->ws.port());
  thread_ = std::thread([this] {
    try {
      impl_->run();
    } catch (const std::exception& e) {
      logf(LogLevel::kError, "foxglove server stopped: %s", e.what());
    }
  });
}

void FoxgloveServer::stop() {
  impl_->stopping.store(true, std::memory_order_release);
  if (thread_.joinable()) thread_.join();
}

bool FoxgloveServer::offer_images(const cv::Mat& left, const cv::Mat& right,
                                  const cv::Mat& flow_left, const cv::Mat& flow_right,
                                  int64_t t_left_ns, int64_t t_right_ns,
                                  const cv::Matx44d& T_world_camera) {
  return impl_->images.offer(left, right, flow_left, flow_right, t_left_ns, t_right_ns,
                             T_world_camera);
}

FoxgloveServer::Counters FoxgloveServer::counters() const {
  return {impl_->n_clients.load(), impl_->sent.load(), impl_->dropped.load()};
}

}  // namespace stereoflow
