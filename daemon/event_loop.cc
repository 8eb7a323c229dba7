#include "event_loop.h"

#include <signal.h>
#include <sys/epoll.h>
#include <sys/eventfd.h>
#include <sys/signalfd.h>
#include <sys/timerfd.h>
#include <unistd.h>

#include <cerrno>
#include <system_error>
#include <vector>

namespace lprcal {
namespace {

[[noreturn]] void throw_errno(const std::string& what) {
  throw std::system_error(errno, std::generic_category(), what);
}

}  // namespace

EventLoop::EventLoop() : epoll_fd_(epoll_create1(EPOLL_CLOEXEC)) {
  if (epoll_fd_ < 0) {
    throw_errno("epoll_create1");
  }
}

EventLoop::~EventLoop() {
  close(epoll_fd_);
}

void EventLoop::add(int fd, std::uint32_t events, Callback callback) {
  epoll_event event{};
  event.events = events;
  event.data.fd = fd;
  if (epoll_ctl(epoll_fd_, EPOLL_CTL_ADD, fd, &event) != 0) {
    throw_errno("epoll_ctl(ADD, fd " + std::to_string(fd) + ")");
  }
  callbacks_[fd] = std::make_shared<Callback>(std::move(callback));
}

void EventLoop::modify(int fd, std::uint32_t events) {
  epoll_event event{};
  event.events = events;
  event.data.fd = fd;
  if (epoll_ctl(epoll_fd_, EPOLL_CTL_MOD, fd, &event) != 0) {
    throw_errno("epoll_ctl(MOD, fd " + std::to_string(fd) + ")");
  }
}

void EventLoop::remove(int fd) {
  epoll_ctl(epoll_fd_, EPOLL_CTL_DEL, fd, nullptr);
  callbacks_.erase(fd);
}

void EventLoop::run() {
  running_ = true;
  std::vector<epoll_event> events(64);
  while (running_) {
    const int n = epoll_wait(epoll_fd_, events.data(), static_cast<int>(events.size()), -1);
    if (n < 0) {
      if (errno == EINTR) {
        continue;
      }
      throw_errno("epoll_wait");
    }
    for (int i = 0; i < n && running_; ++i) {
      // A callback may remove other descriptors (a client closed by a
      // command); their pending events are skipped, and the shared_ptr keeps
      // the running callback alive if it removes itself.
      const auto it = callbacks_.find(events[i].data.fd);
      if (it == callbacks_.end()) {
        continue;
      }
      const std::shared_ptr<Callback> callback = it->second;
      (*callback)(events[i].events);
    }
  }
}

Fd::~Fd() {
  if (fd_ >= 0) {
    close(fd_);
  }
}

Fd& Fd::operator=(Fd&& other) noexcept {
  if (this != &other) {
    if (fd_ >= 0) {
      close(fd_);
    }
    fd_ = other.release();
  }
  return *this;
}

Fd make_periodic_timer(int period_ms) {
  Fd fd(timerfd_create(CLOCK_MONOTONIC, TFD_NONBLOCK | TFD_CLOEXEC));
  if (!fd) {
    throw_errno("timerfd_create");
  }
  itimerspec spec{};
  spec.it_interval.tv_sec = period_ms / 1000;
  spec.it_interval.tv_nsec = static_cast<long>(period_ms % 1000) * 1000000L;
  spec.it_value = spec.it_interval;
  if (timerfd_settime(fd.get(), 0, &spec, nullptr) != 0) {
    throw_errno("timerfd_settime");
  }
  return fd;
}

std::uint64_t read_expirations(int timer_fd) {
  std::uint64_t count = 0;
  if (read(timer_fd, &count, sizeof count) != sizeof count) {
    return 0;
  }
  return count;
}

Fd make_signal_fd() {
  sigset_t mask;
  sigemptyset(&mask);
  sigaddset(&mask, SIGTERM);
  sigaddset(&mask, SIGINT);
  sigaddset(&mask, SIGHUP);
  if (pthread_sigmask(SIG_BLOCK, &mask, nullptr) != 0) {
    throw_errno("pthread_sigmask");
  }
  Fd fd(signalfd(-1, &mask, SFD_NONBLOCK | SFD_CLOEXEC));
  if (!fd) {
    throw_errno("signalfd");
  }
  return fd;
}

int read_signal(int signal_fd) {
  signalfd_siginfo info{};
  if (read(signal_fd, &info, sizeof info) != sizeof info) {
    return 0;
  }
  return static_cast<int>(info.ssi_signo);
}

Fd make_event_fd() {
  Fd fd(eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC));
  if (!fd) {
    throw_errno("eventfd");
  }
  return fd;
}

void notify_event_fd(int fd) {
  const std::uint64_t one = 1;
  // EAGAIN means the counter is saturated: the loop will wake anyway.
  [[maybe_unused]] const ssize_t n = write(fd, &one, sizeof one);
}

void drain_event_fd(int fd) {
  std::uint64_t count = 0;
  [[maybe_unused]] const ssize_t n = read(fd, &count, sizeof count);
}

}  // namespace lprcal
