#pragma once
// A real browser for the report tests: Debian's chromium, headless, with a
// fresh profile, no network services, a deadline on every run, and its whole
// process group killed when the deadline passes. Plus the little PNG
// decoding needed to tell a rendered page from a blank one.

#include <chrono>
#include <cstdint>
#include <string>
#include <vector>

namespace lprcal::testing {

// The chromium to use: $LPRCAL_CHROMIUM if set, else chromium or
// chromium-browser on the PATH; "" if there is none.
std::string find_chromium();

// True when a missing browser must fail the test instead of skipping it.
bool browser_required();

struct BrowserRun {
  int exit_code = -1;  // -1: killed at the deadline
  double seconds = 0.0;
  std::string out;  // stdout (the DOM for --dump-dom)
  std::string err;
};

// Runs chromium headless on the file `html` with `extra` arguments
// (--screenshot=..., --dump-dom). Never waits past `timeout`.
BrowserRun run_chromium(const std::string& chromium, const std::string& html,
                        const std::vector<std::string>& extra,
                        std::chrono::seconds timeout = std::chrono::seconds(60));

// chromium --screenshot of `html` at width x height into `png`.
BrowserRun screenshot(const std::string& chromium, const std::string& html, const std::string& png,
                      int width, int height);
// chromium --dump-dom of `html`: the DOM after parsing, as the browser built it.
BrowserRun dump_dom(const std::string& chromium, const std::string& html);

struct Image {
  int width = 0;
  int height = 0;
  std::vector<std::uint8_t> rgb;  // width * height * 3
};
// Decodes an 8-bit RGB or RGBA, non-interlaced PNG (what chromium writes).
// Returns "" or the problem.
std::string read_png(const std::string& path, Image* image);

// Occurrences of `needle` in `text`.
std::size_t count_of(const std::string& text, const std::string& needle);

}  // namespace lprcal::testing
