#pragma once
// One epoll loop where everything is a file descriptor: the bus, the control
// socket and its clients, timers (timerfd), signals (signalfd) and workers
// reporting back (eventfd). Callbacks run on the loop's thread only.

#include <cstdint>
#include <functional>
#include <map>
#include <memory>

namespace lprcal {

class EventLoop {
 public:
  using Callback = std::function<void(std::uint32_t events)>;

  EventLoop();
  ~EventLoop();
  EventLoop(const EventLoop&) = delete;
  EventLoop& operator=(const EventLoop&) = delete;

  // Watches `fd` for `events` (EPOLLIN, ...). The loop does not own fd.
  void add(int fd, std::uint32_t events, Callback callback);
  void modify(int fd, std::uint32_t events);
  // Safe to call from inside a callback, also for the fd being dispatched.
  void remove(int fd);
  // Runs until stop(); a callback's exception is not caught here (callers
  // catch what they can recover from: the loop asserts only invariants).
  void run();
  void stop() { running_ = false; }

 private:
  int epoll_fd_ = -1;
  bool running_ = false;
  std::map<int, std::shared_ptr<Callback>> callbacks_;
};

// Owned descriptors made for the loop; each throws std::system_error naming
// what failed.
class Fd {
 public:
  Fd() = default;
  explicit Fd(int fd) : fd_(fd) {}
  ~Fd();
  Fd(Fd&& other) noexcept : fd_(other.release()) {}
  Fd& operator=(Fd&& other) noexcept;
  Fd(const Fd&) = delete;
  Fd& operator=(const Fd&) = delete;
  int get() const { return fd_; }
  int release() {
    const int fd = fd_;
    fd_ = -1;
    return fd;
  }
  explicit operator bool() const { return fd_ >= 0; }

 private:
  int fd_ = -1;
};

// A periodic CLOCK_MONOTONIC timer; read_expirations() after it fires.
Fd make_periodic_timer(int period_ms);
std::uint64_t read_expirations(int timer_fd);
// Blocks SIGTERM, SIGINT, SIGHUP for the process and returns a signalfd for them.
Fd make_signal_fd();
int read_signal(int signal_fd);  // the signal number, or 0 if none pending
// A non-blocking eventfd; notify() from any thread, drain() on the loop.
Fd make_event_fd();
void notify_event_fd(int fd);
void drain_event_fd(int fd);

}  // namespace lprcal
