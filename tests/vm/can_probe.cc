// can_probe: proves that SocketCAN works where it runs (tests/vm/can-vm.sh).
// Opens a raw AF_CAN socket on vcan0 with loopback and CAN_RAW_RECV_OWN_MSGS
// on, sends one classic frame and one CAN FD frame and reads both back.
// Exit status: 0 both frames came back intact, 77 this kernel has no AF_CAN
// (skip), 1 anything else went wrong (one line on stderr says what).

#include <linux/can.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <string>

namespace {

constexpr const char* kInterface = "vcan0";
constexpr int kSkip = 77;
constexpr int kReceiveTimeoutMs = 2000;

int Fail(const std::string& what) {
  std::fprintf(stderr, "can_probe: %s: %s\n", what.c_str(), std::strerror(errno));
  return 1;
}

int FailPlain(const std::string& what) {
  std::fprintf(stderr, "can_probe: %s\n", what.c_str());
  return 1;
}

std::string Hex(const unsigned char* data, std::size_t length) {
  std::string text;
  char byte[4];
  for (std::size_t i = 0; i < length; ++i) {
    std::snprintf(byte, sizeof byte, "%02x", data[i]);
    text += byte;
  }
  return text;
}

// Reads one frame into `frame`; returns the byte count, 0 on timeout, -1 on error.
ssize_t ReceiveOne(int fd, canfd_frame& frame) {
  pollfd ready{fd, POLLIN, 0};
  int polled = poll(&ready, 1, kReceiveTimeoutMs);
  if (polled <= 0) {
    return polled;
  }
  return read(fd, &frame, sizeof frame);
}

std::string Describe(const canfd_frame& frame) {
  char head[48];
  std::snprintf(head, sizeof head, "id 0x%x len %u data ", frame.can_id & CAN_EFF_MASK,
                static_cast<unsigned>(frame.len));
  return head + Hex(frame.data, frame.len);
}

bool SameFrame(const canfd_frame& sent, const canfd_frame& got) {
  return sent.can_id == got.can_id && sent.len == got.len &&
         std::memcmp(sent.data, got.data, sent.len) == 0;
}

int Run() {
  int fd = socket(AF_CAN, SOCK_RAW, CAN_RAW);
  if (fd < 0) {
    if (errno == EAFNOSUPPORT) {
      std::printf("SKIP: no AF_CAN in this kernel (socket(AF_CAN): %s)\n", std::strerror(errno));
      return kSkip;
    }
    return Fail("socket(AF_CAN, SOCK_RAW, CAN_RAW)");
  }
  std::printf("can_probe: raw AF_CAN socket open\n");

  int on = 1;
  if (setsockopt(fd, SOL_CAN_RAW, CAN_RAW_LOOPBACK, &on, sizeof on) != 0) {
    return Fail("setsockopt(CAN_RAW_LOOPBACK)");
  }
  if (setsockopt(fd, SOL_CAN_RAW, CAN_RAW_RECV_OWN_MSGS, &on, sizeof on) != 0) {
    return Fail("setsockopt(CAN_RAW_RECV_OWN_MSGS)");
  }
  if (setsockopt(fd, SOL_CAN_RAW, CAN_RAW_FD_FRAMES, &on, sizeof on) != 0) {
    return Fail("setsockopt(CAN_RAW_FD_FRAMES)");
  }

  unsigned int index = if_nametoindex(kInterface);
  if (index == 0) {
    return Fail(std::string("if_nametoindex(") + kInterface + ")");
  }
  sockaddr_can address{};
  address.can_family = AF_CAN;
  address.can_ifindex = static_cast<int>(index);
  if (bind(fd, reinterpret_cast<const sockaddr*>(&address), sizeof address) != 0) {
    return Fail(std::string("bind(") + kInterface + ")");
  }
  std::printf("can_probe: bound to %s (ifindex %u)\n", kInterface, index);

  // A classic frame travels as struct can_frame (CAN_MTU bytes), an FD frame
  // as struct canfd_frame (CANFD_MTU bytes); both fit in a canfd_frame.
  canfd_frame classic{};
  classic.can_id = 0x123;
  classic.len = 8;
  for (unsigned char i = 0; i < 8; ++i) {
    classic.data[i] = static_cast<unsigned char>(0xa0 + i);
  }
  canfd_frame fd_frame{};
  fd_frame.can_id = 0x1abcdef0 | CAN_EFF_FLAG;
  fd_frame.len = 64;
  fd_frame.flags = CANFD_BRS;
  for (unsigned char i = 0; i < 64; ++i) {
    fd_frame.data[i] = static_cast<unsigned char>(i * 3 + 1);
  }

  struct Case {
    const char* name;
    const canfd_frame* frame;
    std::size_t mtu;
  };
  const Case cases[] = {{"classic", &classic, CAN_MTU}, {"CAN FD", &fd_frame, CANFD_MTU}};
  for (const Case& c : cases) {
    ssize_t written = write(fd, c.frame, c.mtu);
    if (written < 0) {
      return Fail(std::string("write ") + c.name + " frame");
    }
    if (static_cast<std::size_t>(written) != c.mtu) {
      return FailPlain(std::string("short write of ") + c.name + " frame: " +
                       std::to_string(written) + " of " + std::to_string(c.mtu) + " bytes");
    }
    std::printf("can_probe: sent %s frame %s\n", c.name, Describe(*c.frame).c_str());

    canfd_frame got{};
    ssize_t received = ReceiveOne(fd, got);
    if (received < 0) {
      return Fail(std::string("read ") + c.name + " frame");
    }
    if (received == 0) {
      return FailPlain(std::string("no ") + c.name + " frame came back within " +
                       std::to_string(kReceiveTimeoutMs) + " ms");
    }
    if (static_cast<std::size_t>(received) != c.mtu) {
      return FailPlain(std::string(c.name) + " frame came back as " + std::to_string(received) +
                       " bytes, expected " + std::to_string(c.mtu));
    }
    if (!SameFrame(*c.frame, got)) {
      return FailPlain(std::string(c.name) + " frame came back changed: " + Describe(got));
    }
    std::printf("can_probe: received %s frame back, %zd bytes, identical\n", c.name, received);
  }
  close(fd);
  std::printf("can_probe: OK\n");
  return 0;
}

}  // namespace

int main() {
  return Run();
}
