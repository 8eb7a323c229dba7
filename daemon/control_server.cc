#include "control_server.h"

#include <fcntl.h>
#include <grp.h>
#include <poll.h>
#include <pwd.h>
#include <sys/epoll.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <stdexcept>
#include <system_error>
#include <vector>

#include "log.h"
#include "lprcal/frames.h"

namespace lprcal {
namespace {

sockaddr_un socket_address(const std::string& path) {
  sockaddr_un address{};
  address.sun_family = AF_UNIX;
  if (path.size() >= sizeof address.sun_path) {
    throw std::runtime_error(path + ": control socket path longer than " +
                             std::to_string(sizeof address.sun_path - 1) + " bytes");
  }
  std::memcpy(address.sun_path, path.c_str(), path.size() + 1);
  return address;
}

std::string errno_text(const std::string& what) {
  return what + ": " + std::strerror(errno);
}

// True if something accepts connections at `path` (another daemon).
bool socket_is_live(const std::string& path) {
  const Fd fd(socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0));
  const sockaddr_un address = socket_address(path);
  return fd && connect(fd.get(), reinterpret_cast<const sockaddr*>(&address), sizeof address) == 0;
}

bool user_in_group(uid_t uid, gid_t primary, gid_t group) {
  if (primary == group) {
    return true;
  }
  const passwd* user = getpwuid(uid);
  if (user == nullptr) {
    return false;
  }
  int count = 64;
  std::vector<gid_t> groups(static_cast<std::size_t>(count));
  if (getgrouplist(user->pw_name, user->pw_gid, groups.data(), &count) < 0) {
    groups.resize(static_cast<std::size_t>(count));
    if (getgrouplist(user->pw_name, user->pw_gid, groups.data(), &count) < 0) {
      return false;
    }
  }
  for (int i = 0; i < count; ++i) {
    if (groups[static_cast<std::size_t>(i)] == group) {
      return true;
    }
  }
  return false;
}

// Nesting depth of arrays and objects in `line`, counted outside strings,
// stopping once it exceeds `limit`. Exact for valid JSON; for anything else
// the parser has the last word.
int nesting_depth(const std::string& line, int limit) {
  int depth = 0;
  int deepest = 0;
  bool in_string = false;
  bool escaped = false;
  for (const char c : line) {
    if (in_string) {
      if (escaped) {
        escaped = false;
      } else if (c == '\\') {
        escaped = true;
      } else if (c == '"') {
        in_string = false;
      }
      continue;
    }
    if (c == '"') {
      in_string = true;
    } else if (c == '[' || c == '{') {
      deepest = std::max(deepest, ++depth);
      if (deepest > limit) {
        return deepest;
      }
    } else if (c == ']' || c == '}') {
      --depth;
    }
  }
  return deepest;
}

// A parser's message quotes what it last read, which may be most of a huge
// line; the reply stays one readable line.
std::string shortened(const std::string& text) {
  constexpr std::size_t kMaxShown = 300;
  return text.size() <= kMaxShown ? text : text.substr(0, kMaxShown) + "...";
}

}  // namespace

nlohmann::json ControlServer::error_reply(const std::string& message) {
  return {{"ok", false}, {"error", message}};
}

std::optional<nlohmann::json> control_reply_for_line(const std::string& line,
                                                     const ControlHandler& handler,
                                                     const ControlPeer& peer) {
  if (line.empty() || line == "\r") {
    return std::nullopt;
  }
  if (nesting_depth(line, kMaxRequestDepth) > kMaxRequestDepth) {
    return ControlServer::error_reply("request nested deeper than " +
                                      std::to_string(kMaxRequestDepth) + " levels");
  }
  // The parser takes a NUL byte for the end of its input and would answer the
  // part before it; JSON text has none, so such a line is not a request.
  if (const std::size_t nul = line.find('\0'); nul != std::string::npos) {
    return ControlServer::error_reply("request is not JSON: a NUL byte at column " +
                                      std::to_string(nul + 1));
  }
  nlohmann::json request;
  try {
    request = nlohmann::json::parse(line);
  } catch (const nlohmann::json::exception& e) {
    // Not only parse_error: a number too large for a double (1e999) throws
    // out_of_range, which escaped here and ended the daemon (found by
    // fuzz_control_request).
    return ControlServer::error_reply(std::string("request is not JSON: ") + shortened(e.what()));
  }
  nlohmann::json reply;
  if (!request.is_object()) {
    reply = ControlServer::error_reply("request must be a JSON object");
  } else if (!request.contains("v") || !request["v"].is_number_integer() ||
             request["v"] != kControlProtocolVersion) {
    // Compared as JSON numbers: a get<int>() would take 4294967297 for 1.
    reply = ControlServer::error_reply("request field 'v': protocol version must be " +
                                       std::to_string(kControlProtocolVersion));
  } else if (!request.contains("cmd") || !request["cmd"].is_string()) {
    reply = ControlServer::error_reply("request field 'cmd': missing or not a string");
  } else {
    try {
      reply = handler(request, peer);
    } catch (const std::exception& e) {
      reply = ControlServer::error_reply(e.what());
    }
  }
  if (request.is_object() && request.contains("id")) {
    reply["id"] = request["id"];
  }
  return reply;
}

std::string control_reply_text(const nlohmann::json& reply) {
  nlohmann::json full = reply;
  full["v"] = kControlProtocolVersion;
  return full.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace) + "\n";
}

ControlServer::ControlServer(EventLoop& loop, ControlServerOptions options, Handler handler)
    : loop_(loop), options_(std::move(options)), handler_(std::move(handler)) {
  const sockaddr_un address = socket_address(options_.path);
  if (socket_is_live(options_.path)) {
    throw std::runtime_error(options_.path +
                             ": another lprcald is answering on this control socket");
  }
  unlink(options_.path.c_str());
  listen_fd_ = Fd(socket(AF_UNIX, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0));
  if (!listen_fd_) {
    throw std::runtime_error(errno_text("control socket"));
  }
  // The socket is created with no access for others, then opened to the group:
  // there is no moment where anyone could connect unchecked by mode.
  const mode_t old_mask = umask(0177);
  const int bound =
      bind(listen_fd_.get(), reinterpret_cast<const sockaddr*>(&address), sizeof address);
  umask(old_mask);
  if (bound != 0) {
    throw std::runtime_error(errno_text(options_.path + ": bind"));
  }
  if (!options_.group.empty()) {
    const group* g = getgrnam(options_.group.c_str());
    if (g == nullptr) {
      log_line(LogPriority::kWarning, "control.group '" + options_.group +
                                          "' does not exist; only root and the daemon's user "
                                          "may send commands");
    } else {
      group_id_ = g->gr_gid;
      if (chown(options_.path.c_str(), static_cast<uid_t>(-1), group_id_) != 0) {
        log_line(LogPriority::kWarning,
                 errno_text(options_.path + ": chown to group " + options_.group));
      }
    }
  }
  if (chmod(options_.path.c_str(), 0660) != 0) {
    throw std::runtime_error(errno_text(options_.path + ": chmod 0660"));
  }
  if (listen(listen_fd_.get(), 16) != 0) {
    throw std::runtime_error(errno_text(options_.path + ": listen"));
  }
  loop_.add(listen_fd_.get(), EPOLLIN, [this](std::uint32_t) { accept_clients(); });
}

ControlServer::~ControlServer() {
  for (auto& [fd, client] : clients_) {
    loop_.remove(fd);
  }
  loop_.remove(listen_fd_.get());
  unlink(options_.path.c_str());
}

bool ControlServer::peer_allowed(const ControlPeer& peer) const {
  if (peer.uid == 0 || peer.uid == geteuid()) {
    return true;
  }
  return group_id_ != static_cast<gid_t>(-1) && user_in_group(peer.uid, peer.gid, group_id_);
}

void ControlServer::accept_clients() {
  for (;;) {
    Fd fd(accept4(listen_fd_.get(), nullptr, nullptr, SOCK_NONBLOCK | SOCK_CLOEXEC));
    if (!fd) {
      if (errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR) {
        log_limited(LogPriority::kWarning, "control-accept", errno_text("control accept"));
      }
      return;
    }
    ucred credentials{};
    socklen_t length = sizeof credentials;
    if (getsockopt(fd.get(), SOL_SOCKET, SO_PEERCRED, &credentials, &length) != 0) {
      ++refused_;
      continue;
    }
    const ControlPeer peer{credentials.pid, credentials.uid, credentials.gid};
    std::string refusal;
    if (!peer_allowed(peer)) {
      refusal = "permission denied: uid " + std::to_string(peer.uid) +
                " is neither root nor in group '" + options_.group + "'";
    } else if (clients_.size() >= static_cast<std::size_t>(options_.max_clients) &&
               serve_hangups() == 0) {
      refusal = "busy: " + std::to_string(options_.max_clients) +
                " control clients connected already (control.max_clients)";
    }
    if (!refusal.empty()) {
      ++refused_;
      log_limited(LogPriority::kWarning, "control-refused",
                  "control client pid " + std::to_string(peer.pid) + " refused: " + refusal);
      nlohmann::json reply = error_reply(refusal);
      reply["v"] = kControlProtocolVersion;
      const std::string text = reply.dump() + "\n";
      // Best effort: the refusal must never block the loop.
      [[maybe_unused]] const ssize_t n = send(fd.get(), text.data(), text.size(), MSG_NOSIGNAL);
      continue;
    }
    const int raw = fd.get();
    Client client;
    client.fd = std::move(fd);
    client.peer = peer;
    clients_.emplace(raw, std::move(client));
    loop_.add(raw, EPOLLIN | EPOLLRDHUP,
              [this, raw](std::uint32_t events) { on_client(raw, events); });
    // A client sends its request right after connecting: answered now, it
    // does not wait for another turn of the loop (behind a commit slice).
    on_client(raw, EPOLLIN);
  }
}

int ControlServer::serve_hangups() {
  // Clients that hung up since the loop last looked still hold their slots:
  // their hangups are served now, in the order the loop would have served
  // them, rather than a new client refused for room they no longer use.
  std::vector<pollfd> polled;
  polled.reserve(clients_.size());
  for (const auto& [fd, client] : clients_) {
    polled.push_back(pollfd{fd, POLLIN | POLLRDHUP, 0});
  }
  if (poll(polled.data(), polled.size(), 0) <= 0) {
    return 0;
  }
  const std::size_t before = clients_.size();
  for (const pollfd& p : polled) {
    if ((p.revents & (POLLRDHUP | POLLHUP | POLLERR)) != 0) {
      on_client(p.fd, EPOLLIN | EPOLLRDHUP);
    }
  }
  return static_cast<int>(before - clients_.size());
}

void ControlServer::on_client(int fd, std::uint32_t events) {
  auto it = clients_.find(fd);
  if (it == clients_.end()) {
    return;
  }
  Client& client = it->second;
  if ((events & EPOLLOUT) != 0) {
    flush(client);
    // Room for replies again: the requests read but not yet answered.
    if (clients_.find(fd) == clients_.end() || !handle_lines(fd, client)) {
      return;
    }
  }
  if ((events & (EPOLLIN | EPOLLRDHUP | EPOLLHUP | EPOLLERR)) == 0) {
    watch(client);
    return;
  }
  if ((events & (EPOLLHUP | EPOLLERR)) != 0 && client.out.size() >= kMaxQueuedReplyBytes) {
    // Gone, with replies it will never read: nothing is left to do for it.
    close_client(fd);
    return;
  }
  char buffer[65536];
  // A client that does not read its replies is not read from either (watch()
  // leaves EPOLLIN off meanwhile): the socket's own buffer then holds the
  // client back, not the daemon's memory.
  while (client.out.size() < kMaxQueuedReplyBytes) {
    const ssize_t n = recv(fd, buffer, sizeof buffer, 0);
    if (n == 0) {
      close_client(fd);
      return;
    }
    if (n < 0) {
      if (errno == EAGAIN || errno == EWOULDBLOCK) {
        break;
      }
      if (errno == EINTR) {
        continue;
      }
      close_client(fd);
      return;
    }
    if (client.in.empty()) {
      client.in_since_s = monotonic_now_s();
    }
    client.in.append(buffer, static_cast<std::size_t>(n));
    if (!handle_lines(fd, client)) {
      return;
    }
    // Only the unfinished last line counts against the limit.
    if (client.scanned == client.in.size() && client.in.size() > options_.max_request_bytes) {
      client.in.clear();
      client.scanned = 0;
      client.close_after_write = true;
      queue_reply(client,
                  error_reply("request longer than " + std::to_string(options_.max_request_bytes) +
                              " bytes (control.max_request_bytes); connection closed"));
      return;
    }
  }
  watch(client);
}

bool ControlServer::handle_lines(int fd, Client& client) {
  std::size_t newline = std::string::npos;
  // Bounded by the replies it queues, so one client's burst of requests
  // holds up the loop (the bus, the commits) for a few milliseconds at most.
  while (client.out.size() < kMaxQueuedReplyBytes &&
         (newline = client.in.find('\n', client.scanned)) != std::string::npos) {
    const std::string line = client.in.substr(0, newline);
    client.in.erase(0, newline + 1);
    client.scanned = 0;
    client.in_since_s = monotonic_now_s();
    handle_line(client, line);
    if (clients_.find(fd) == clients_.end()) {
      return false;
    }
  }
  // Only bytes known to hold no line end are skipped next time: scanning
  // the whole buffer on every read would make a long request quadratic.
  client.scanned = newline == std::string::npos ? client.in.size() : 0;
  return true;
}

void ControlServer::handle_line(Client& client, const std::string& line) {
  const std::optional<nlohmann::json> reply = control_reply_for_line(line, handler_, client.peer);
  if (reply) {
    queue_reply(client, *reply);
  }
}

void ControlServer::queue_reply(Client& client, const nlohmann::json& reply) {
  if (client.out.empty()) {
    client.out_since_s = monotonic_now_s();
  }
  client.out += control_reply_text(reply);
  flush(client);
}

void ControlServer::flush(Client& client) {
  const int fd = client.fd.get();
  while (!client.out.empty()) {
    const ssize_t n = send(fd, client.out.data(), client.out.size(), MSG_NOSIGNAL);
    if (n < 0) {
      if (errno == EAGAIN || errno == EWOULDBLOCK) {
        break;
      }
      if (errno == EINTR) {
        continue;
      }
      close_client(fd);
      return;
    }
    client.out.erase(0, static_cast<std::size_t>(n));
    client.out_since_s = monotonic_now_s();
  }
  if (client.out.empty() && client.close_after_write) {
    close_client(fd);
    return;
  }
  watch(client);
}

// Readable while its replies are below the limit, writable while some wait.
void ControlServer::watch(Client& client) {
  std::uint32_t events = 0;
  if (client.out.size() < kMaxQueuedReplyBytes && !client.close_after_write) {
    events |= EPOLLIN | EPOLLRDHUP;
  }
  if (!client.out.empty()) {
    events |= EPOLLOUT;
  }
  loop_.modify(client.fd.get(), events);
}

void ControlServer::close_client(int fd) {
  loop_.remove(fd);
  clients_.erase(fd);
}

void ControlServer::expire_idle_clients() {
  const double now = monotonic_now_s();
  std::vector<int> expired;
  for (const auto& [fd, client] : clients_) {
    const bool stuck_reading =
        !client.in.empty() && now - client.in_since_s > options_.idle_timeout_s;
    const bool stuck_writing =
        !client.out.empty() && now - client.out_since_s > options_.idle_timeout_s;
    if (stuck_reading || stuck_writing) {
      expired.push_back(fd);
    }
  }
  for (const int fd : expired) {
    log_limited(LogPriority::kNotice, "control-idle",
                "control client dropped: half a request or an unread reply for more than " +
                    std::to_string(options_.idle_timeout_s) + " s");
    close_client(fd);
  }
}

nlohmann::json control_request(const std::string& socket_path, nlohmann::json request,
                               int timeout_ms) {
  const sockaddr_un address = socket_address(socket_path);
  const Fd fd(socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0));
  if (!fd) {
    throw std::runtime_error(errno_text("socket"));
  }
  if (connect(fd.get(), reinterpret_cast<const sockaddr*>(&address), sizeof address) != 0) {
    throw std::runtime_error(errno_text(socket_path + ": cannot reach lprcald") +
                             (errno == ENOENT || errno == ECONNREFUSED
                                  ? " (is lprcald running? --socket PATH names another socket)"
                                  : ""));
  }
  request["v"] = kControlProtocolVersion;
  const std::string text = request.dump() + "\n";
  std::size_t sent = 0;
  while (sent < text.size()) {
    const ssize_t n = send(fd.get(), text.data() + sent, text.size() - sent, MSG_NOSIGNAL);
    if (n < 0) {
      if (errno == EINTR) {
        continue;
      }
      throw std::runtime_error(errno_text(socket_path + ": send"));
    }
    sent += static_cast<std::size_t>(n);
  }
  std::string in;
  const double deadline = monotonic_now_s() + timeout_ms / 1000.0;
  char buffer[65536];
  while (in.find('\n') == std::string::npos) {
    const double left_s = deadline - monotonic_now_s();
    if (left_s <= 0) {
      throw std::runtime_error(socket_path + ": no reply from lprcald within " +
                               std::to_string(timeout_ms) + " ms");
    }
    pollfd p{fd.get(), POLLIN, 0};
    const int ready = poll(&p, 1, static_cast<int>(left_s * 1000) + 1);
    if (ready < 0 && errno != EINTR) {
      throw std::runtime_error(errno_text(socket_path + ": poll"));
    }
    if (ready <= 0) {
      continue;
    }
    const ssize_t n = recv(fd.get(), buffer, sizeof buffer, 0);
    if (n == 0) {
      throw std::runtime_error(socket_path + ": lprcald closed the connection without a reply");
    }
    if (n < 0) {
      if (errno == EINTR) {
        continue;
      }
      throw std::runtime_error(errno_text(socket_path + ": recv"));
    }
    in.append(buffer, static_cast<std::size_t>(n));
  }
  try {
    return nlohmann::json::parse(in.substr(0, in.find('\n')));
  } catch (const nlohmann::json::exception& e) {  // parse_error and out_of_range alike
    throw std::runtime_error(socket_path + ": reply is not JSON: " + e.what());
  }
}

}  // namespace lprcal
