#include "daemon/service/ws_transport.hpp"

#define ASIO_STANDALONE
#include <websocketpp/config/asio_no_tls.hpp>
#include <websocketpp/server.hpp>

#include <unistd.h>

#include <map>
#include <stdexcept>

namespace stereoflow {

using WsServer = websocketpp::server<websocketpp::config::asio>;
using Hdl = websocketpp::connection_hdl;

struct WsTransport::Impl {
  asio::io_context io;
  asio::executor_work_guard<asio::io_context::executor_type> work = asio::make_work_guard(io);
  WsServer ws;
  Handlers handlers;
  std::map<ClientId, Hdl> by_id;
  std::map<Hdl, ClientId, std::owner_less<Hdl>> by_hdl;
  ClientId next = 1;
  int port = 0;
  // wait(): the caller's descriptor (a dup, owned here) and its pending readiness wait.
  std::unique_ptr<asio::posix::stream_descriptor> watched;
  int watched_fd = -1;
  bool armed = false;

  WsServer::connection_ptr con(ClientId id) const {
    auto it = by_id.find(id);
    if (it == by_id.end()) return nullptr;
    std::error_code ec;
    auto c = const_cast<WsServer&>(ws).get_con_from_hdl(it->second, ec);
    return ec ? nullptr : c;
  }
  void closed(Hdl h) {
    auto it = by_hdl.find(h);
    if (it == by_hdl.end()) return;
    const ClientId id = it->second;
    by_hdl.erase(it);
    by_id.erase(id);
    if (handlers.close) handlers.close(id);
  }
};

WsTransport::WsTransport() : impl_(std::make_unique<Impl>()) {}
WsTransport::~WsTransport() = default;

void WsTransport::listen(const std::string& address, int port, Handlers handlers) {
  Impl& m = *impl_;
  m.handlers = std::move(handlers);
  m.ws.clear_access_channels(websocketpp::log::alevel::all);
  m.ws.clear_error_channels(websocketpp::log::elevel::all);
  m.ws.init_asio(&m.io);
  m.ws.set_reuse_addr(true);
  // Each message is written as soon as it is sent: without TCP_NODELAY, Nagle's algorithm holds
  // a small frame back until the previous one is acknowledged (up to the peer's delayed ACK).
  m.ws.set_socket_init_handler([](Hdl, asio::ip::tcp::socket& s) {
    std::error_code ec;
    s.set_option(asio::ip::tcp::no_delay(true), ec);
  });
  m.ws.set_validate_handler([&m](Hdl h) {
    auto c = m.ws.get_con_from_hdl(h);
    std::string chosen;
    const int refuse =
        m.handlers.validate ? m.handlers.validate(c->get_requested_subprotocols(), chosen) : 0;
    if (refuse) {
      c->set_status(static_cast<websocketpp::http::status_code::value>(refuse));
      return false;
    }
    if (!chosen.empty()) c->select_subprotocol(chosen);
    return true;
  });
  m.ws.set_open_handler([&m](Hdl h) {
    const ClientId id = m.next++;
    m.by_id[id] = h;
    m.by_hdl[h] = id;
    if (m.handlers.open) m.handlers.open(id);
  });
  m.ws.set_close_handler([&m](Hdl h) { m.closed(h); });
  m.ws.set_fail_handler([&m](Hdl h) { m.closed(h); });
  m.ws.set_message_handler([&m](Hdl h, WsServer::message_ptr msg) {
    auto it = m.by_hdl.find(h);
    if (it == m.by_hdl.end() || !m.handlers.message) return;
    m.handlers.message(it->second, msg->get_opcode() == websocketpp::frame::opcode::binary,
                       msg->get_payload());
  });
  std::error_code ec;
  const auto addr = asio::ip::make_address(address, ec);
  if (ec) throw std::runtime_error(address + ": " + ec.message());
  m.ws.listen(asio::ip::tcp::endpoint(addr, static_cast<uint16_t>(port)), ec);
  if (ec)
    throw std::runtime_error("cannot listen on " + address + ":" + std::to_string(port) + ": " +
                             ec.message());
  m.ws.start_accept(ec);
  if (ec) throw std::runtime_error(ec.message());
  m.port = m.ws.get_local_endpoint(ec).port();
}

int WsTransport::port() const { return impl_->port; }

void WsTransport::poll() { impl_->io.poll(); }

void WsTransport::wait(int fd, int limit_ms) {
  Impl& m = *impl_;
  if (m.watched_fd != fd) {
    if (m.watched) m.watched->cancel();
    m.io.poll();  // the cancelled wait's handler, before its descriptor goes
    m.watched = std::make_unique<asio::posix::stream_descriptor>(m.io, ::dup(fd));
    m.watched_fd = fd;
    m.armed = false;
  }
  if (!m.armed) {
    m.armed = true;
    m.watched->async_wait(asio::posix::stream_descriptor::wait_read,
                          [&m](const std::error_code&) { m.armed = false; });
  }
  // Returns after the first handler (a client's frame, a write done, or the descriptor), so the
  // caller acts on what it changed at once.
  m.io.run_one_for(std::chrono::milliseconds(limit_ms));
  m.io.poll();
}

bool WsTransport::send(ClientId id, const void* data, size_t size, bool binary) {
  auto c = impl_->con(id);
  if (!c) return false;
  const auto ec = c->send(
      data, size, binary ? websocketpp::frame::opcode::binary : websocketpp::frame::opcode::text);
  return !ec;
}

size_t WsTransport::buffered(ClientId id) const {
  auto c = impl_->con(id);
  return c ? c->get_buffered_amount() : 0;
}

void WsTransport::close_all(const std::string& reason) {
  Impl& m = *impl_;
  std::error_code ec;
  m.ws.stop_listening(ec);
  if (m.watched) m.watched->cancel();
  const auto ids = m.by_id;
  for (const auto& [id, h] : ids) m.ws.close(h, websocketpp::close::status::going_away, reason, ec);
  for (int i = 0; i < 50 && !m.by_id.empty(); ++i) {
    m.io.poll();
    m.io.run_for(std::chrono::milliseconds(5));
  }
  m.work.reset();
  m.io.stop();
}

}  // namespace stereoflow
