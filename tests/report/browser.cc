#include "browser.h"

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>
#include <zlib.h>

#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <thread>

extern char** environ;

namespace lprcal::testing {
namespace {

std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream text;
  text << in.rdbuf();
  return text.str();
}

std::uint32_t be32(const std::string& data, std::size_t at) {
  return (static_cast<std::uint32_t>(static_cast<unsigned char>(data[at])) << 24) |
         (static_cast<std::uint32_t>(static_cast<unsigned char>(data[at + 1])) << 16) |
         (static_cast<std::uint32_t>(static_cast<unsigned char>(data[at + 2])) << 8) |
         static_cast<std::uint32_t>(static_cast<unsigned char>(data[at + 3]));
}

int paeth(int a, int b, int c) {
  const int p = a + b - c;
  const int pa = std::abs(p - a);
  const int pb = std::abs(p - b);
  const int pc = std::abs(p - c);
  if (pa <= pb && pa <= pc) {
    return a;
  }
  return pb <= pc ? b : c;
}

}  // namespace

std::string find_chromium() {
  if (const char* given = std::getenv("LPRCAL_CHROMIUM"); given != nullptr && *given != '\0') {
    return access(given, X_OK) == 0 ? given : "";
  }
  const char* path = std::getenv("PATH");
  std::istringstream dirs(path != nullptr ? path : "/usr/bin:/bin");
  std::string dir;
  while (std::getline(dirs, dir, ':')) {
    for (const char* name : {"chromium", "chromium-browser"}) {
      const std::string candidate = dir + "/" + name;
      if (access(candidate.c_str(), X_OK) == 0) {
        return candidate;
      }
    }
  }
  return "";
}

bool browser_required() {
  const char* ci = std::getenv("CI");
  return ci != nullptr && std::string(ci) == "true";
}

BrowserRun run_chromium(const std::string& chromium, const std::string& html,
                        const std::vector<std::string>& extra, std::chrono::seconds timeout) {
  char profile[] = "/tmp/lprcal-chromium-XXXXXX";
  if (mkdtemp(profile) == nullptr) {
    return {};
  }
  const std::string out_path = std::string(profile) + ".out";
  const std::string err_path = std::string(profile) + ".err";
  // A fresh profile and none of the services that phone home: the run
  // depends on nothing but the page.
  std::vector<std::string> argv = {
      chromium, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
      "--disable-background-networking", "--disable-component-update", "--disable-sync",
      "--disable-extensions",
      // No crash handler: it would run outside the
      // process group and write under ~/.config.
      "--disable-crash-reporter", "--disable-breakpad", std::string("--user-data-dir=") + profile};
  argv.insert(argv.end(), extra.begin(), extra.end());
  argv.push_back("file://" + std::filesystem::absolute(html).string());
  std::vector<char*> args;
  for (std::string& a : argv) {
    args.push_back(a.data());
  }
  args.push_back(nullptr);

  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, 0, "/dev/null", O_RDONLY, 0);
  posix_spawn_file_actions_addopen(&actions, 1, out_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC,
                                   0644);
  posix_spawn_file_actions_addopen(&actions, 2, err_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC,
                                   0644);
  // Its own process group: chromium forks a zygote, renderers and helpers,
  // and a deadline must take all of them down, not only the wrapper script.
  // (Only its crash handler leaves the group; it watches the browser and
  // exits with it.)
  posix_spawnattr_t attributes;
  posix_spawnattr_init(&attributes);
  posix_spawnattr_setpgroup(&attributes, 0);
  sigset_t empty;
  sigemptyset(&empty);
  posix_spawnattr_setsigmask(&attributes, &empty);
  posix_spawnattr_setflags(&attributes, POSIX_SPAWN_SETPGROUP | POSIX_SPAWN_SETSIGMASK);
  BrowserRun run;
  pid_t pid = -1;
  const auto started = std::chrono::steady_clock::now();
  const int failed = posix_spawn(&pid, args[0], &actions, &attributes, args.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  posix_spawnattr_destroy(&attributes);
  if (failed == 0) {
    const auto deadline = started + timeout;
    int status = 0;
    bool exited = false;
    while (!exited) {
      // WNOWAIT leaves the exited browser a zombie, so its pid, which names
      // the process group, cannot be reused before the group is killed.
      siginfo_t info{};
      exited = waitid(P_PID, static_cast<id_t>(pid), &info, WEXITED | WNOHANG | WNOWAIT) == 0 &&
               info.si_pid == pid;
      if (!exited && std::chrono::steady_clock::now() > deadline) {
        break;
      }
      if (!exited) {
        std::this_thread::sleep_for(std::chrono::milliseconds(5));
      }
    }
    run.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
    // At the deadline everything goes; after an exit, the helpers that
    // outlived the browser (they are ours too).
    kill(-pid, SIGKILL);
    waitpid(pid, &status, 0);
    run.exit_code = exited && WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  } else {
    run.err = std::string("cannot start ") + chromium + ": " + std::strerror(failed);
  }
  if (failed == 0) {
    run.out = slurp(out_path);
    run.err = slurp(err_path);
  }
  std::error_code ignored;
  std::filesystem::remove(out_path, ignored);
  std::filesystem::remove(err_path, ignored);
  std::filesystem::remove_all(profile, ignored);
  return run;
}

BrowserRun screenshot(const std::string& chromium, const std::string& html, const std::string& png,
                      int width, int height) {
  return run_chromium(
      chromium, html,
      {"--hide-scrollbars", "--window-size=" + std::to_string(width) + "," + std::to_string(height),
       "--screenshot=" + png});
}

BrowserRun dump_dom(const std::string& chromium, const std::string& html) {
  return run_chromium(chromium, html, {"--dump-dom"});
}

std::string read_png(const std::string& path, Image* image) {
  const std::string data = slurp(path);
  if (data.size() < 8 || data.compare(0, 8, "\x89PNG\r\n\x1a\n") != 0) {
    return path + ": not a PNG file";
  }
  std::string compressed;
  int colour_type = -1;
  for (std::size_t at = 8; at + 8 <= data.size();) {
    const std::uint32_t length = be32(data, at);
    const std::string type = data.substr(at + 4, 4);
    if (at + 12 + length > data.size()) {
      return path + ": chunk " + type + " runs past the end";
    }
    const std::size_t body = at + 8;
    if (type == "IHDR") {
      image->width = static_cast<int>(be32(data, body));
      image->height = static_cast<int>(be32(data, body + 4));
      const int depth = static_cast<unsigned char>(data[body + 8]);
      colour_type = static_cast<unsigned char>(data[body + 9]);
      const int interlace = static_cast<unsigned char>(data[body + 12]);
      if (depth != 8 || (colour_type != 2 && colour_type != 6) || interlace != 0) {
        return path + ": only 8-bit RGB or RGBA without interlace is decoded here";
      }
    } else if (type == "IDAT") {
      compressed.append(data, body, length);
    } else if (type == "IEND") {
      break;
    }
    at = body + length + 4;  // + CRC
  }
  if (colour_type < 0 || image->width <= 0 || image->height <= 0) {
    return path + ": no IHDR";
  }
  const std::size_t channels = colour_type == 6 ? 4 : 3;
  const std::size_t stride = static_cast<std::size_t>(image->width) * channels;
  const std::size_t rows = static_cast<std::size_t>(image->height);
  std::vector<std::uint8_t> raw((stride + 1) * rows);
  uLongf raw_size = static_cast<uLongf>(raw.size());
  if (uncompress(raw.data(), &raw_size, reinterpret_cast<const Bytef*>(compressed.data()),
                 static_cast<uLong>(compressed.size())) != Z_OK ||
      raw_size != raw.size()) {
    return path + ": the image data does not inflate to " + std::to_string(raw.size()) + " bytes";
  }
  std::vector<std::uint8_t> pixels(stride * rows);
  for (std::size_t y = 0; y < rows; ++y) {
    const std::uint8_t filter = raw[y * (stride + 1)];
    const std::uint8_t* in = &raw[y * (stride + 1) + 1];
    std::uint8_t* out = &pixels[y * stride];
    const std::uint8_t* up = y > 0 ? &pixels[(y - 1) * stride] : nullptr;
    for (std::size_t i = 0; i < stride; ++i) {
      const int a = i >= channels ? out[i - channels] : 0;
      const int b = up != nullptr ? up[i] : 0;
      const int c = (up != nullptr && i >= channels) ? up[i - channels] : 0;
      int predictor = 0;
      switch (filter) {
        case 0:
          break;
        case 1:
          predictor = a;
          break;
        case 2:
          predictor = b;
          break;
        case 3:
          predictor = (a + b) / 2;
          break;
        case 4:
          predictor = paeth(a, b, c);
          break;
        default:
          return path + ": unknown filter " + std::to_string(filter) + " in row " +
                 std::to_string(y);
      }
      out[i] = static_cast<std::uint8_t>((in[i] + predictor) & 0xFF);
    }
  }
  image->rgb.resize(static_cast<std::size_t>(image->width) * rows * 3);
  for (std::size_t p = 0; p < static_cast<std::size_t>(image->width) * rows; ++p) {
    for (std::size_t c = 0; c < 3; ++c) {
      image->rgb[p * 3 + c] = pixels[p * channels + c];
    }
  }
  return "";
}

std::size_t count_of(const std::string& text, const std::string& needle) {
  std::size_t count = 0;
  for (std::size_t at = text.find(needle); at != std::string::npos;
       at = text.find(needle, at + needle.size())) {
    ++count;
  }
  return count;
}

}  // namespace lprcal::testing
