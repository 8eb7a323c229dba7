#pragma once
// The control socket: a Unix stream socket speaking newline-delimited JSON
// (docs/control.md). Each request line gets exactly one reply line. Peers are
// checked with SO_PEERCRED: root, the daemon's own user and members of the
// control group are served, everyone else gets one refusal and is closed.
// Oversized lines, bad JSON and silent half-open clients are refused without
// touching anything else the daemon does.

#include <sys/types.h>

#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>

#include "event_loop.h"

namespace lprcal {

inline constexpr int kControlProtocolVersion = 1;
// Deepest nesting of arrays and objects a request may have. Requests are
// flat; the limit keeps a hostile line from making the recursive copy and
// dump of the reply (the echoed "id") run off the stack.
inline constexpr int kMaxRequestDepth = 32;
// Replies queued for a client that does not read them: above this the
// server stops reading that client's requests until it has read its replies,
// so a flood of requests cannot fill the daemon's memory.
inline constexpr std::size_t kMaxQueuedReplyBytes = 256 << 10;

struct ControlServerOptions {
  std::string path;
  std::string group;  // "" or unknown group: root and the daemon's user only
  int max_clients = 16;
  std::size_t max_request_bytes = 1 << 20;
  int idle_timeout_s = 60;
};

struct ControlPeer {
  pid_t pid = 0;
  uid_t uid = 0;
  gid_t gid = 0;
};

// Returns the reply for one well-formed request (an object with "v" and
// "cmd"); the server adds "v" and echoes "id".
using ControlHandler =
    std::function<nlohmann::json(const nlohmann::json& request, const ControlPeer&)>;

// What the server does with one request line, without the socket: parses and
// checks it, asks `handler` when it is a well-formed request (an exception
// from it becomes an error reply) and echoes "id". nullopt for a blank line,
// which gets no reply. The fuzzer drives exactly this.
std::optional<nlohmann::json> control_reply_for_line(const std::string& line,
                                                     const ControlHandler& handler,
                                                     const ControlPeer& peer);
// The reply as it goes on the wire: "v" added, one line of JSON ending in
// '\n'; bad UTF-8 in messages (file names, a parser's quote of the input) is
// replaced rather than failing the reply.
std::string control_reply_text(const nlohmann::json& reply);

class ControlServer {
 public:
  using Handler = ControlHandler;

  // Creates the socket (a stale one is replaced; a live one means another
  // daemon owns it: std::runtime_error), mode 0660, group as configured.
  ControlServer(EventLoop& loop, ControlServerOptions options, Handler handler);
  ~ControlServer();
  ControlServer(const ControlServer&) = delete;
  ControlServer& operator=(const ControlServer&) = delete;

  // Drops clients that sat on a partial request longer than the idle timeout.
  void expire_idle_clients();
  std::size_t client_count() const { return clients_.size(); }
  std::uint64_t refused_count() const { return refused_; }

  static nlohmann::json error_reply(const std::string& message);

 private:
  struct Client {
    Fd fd;
    ControlPeer peer;
    std::string in;
    std::size_t scanned = 0;  // bytes of `in` known to hold no line end
    std::string out;
    double in_since_s = 0.0;   // when the partial request in `in` began
    double out_since_s = 0.0;  // when `out` last made progress
    bool close_after_write = false;
  };

  void accept_clients();
  // Serves the hangups of clients that have gone; returns how many closed.
  int serve_hangups();
  void on_client(int fd, std::uint32_t events);
  // Answers the complete lines in `in` while the client's unread replies
  // stay below kMaxQueuedReplyBytes; false when the client was closed.
  bool handle_lines(int fd, Client& client);
  void handle_line(Client& client, const std::string& line);
  void queue_reply(Client& client, const nlohmann::json& reply);
  void flush(Client& client);
  void watch(Client& client);
  void close_client(int fd);
  bool peer_allowed(const ControlPeer& peer) const;

  EventLoop& loop_;
  ControlServerOptions options_;
  Handler handler_;
  Fd listen_fd_;
  gid_t group_id_ = static_cast<gid_t>(-1);
  std::map<int, Client> clients_;
  std::uint64_t refused_ = 0;
};

// Client side, for `lprcal status` etc.: one request, one reply. Throws
// std::runtime_error naming the socket path and errno, or the timeout.
nlohmann::json control_request(const std::string& socket_path, nlohmann::json request,
                               int timeout_ms = 30000);

}  // namespace lprcal
