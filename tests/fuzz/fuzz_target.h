#pragma once
// One harness per parser, compiled two ways:
//  - as a libFuzzer target (LPRCAL_FUZZ_LIBFUZZER; clang -fsanitize=fuzzer),
//    where LPRCAL_FUZZ_TARGET(name) is LLVMFuzzerTestOneInput;
//  - into lprcal_fuzz_regression_tests (any compiler), where it is the plain
//    function lprcal::fuzz::name, replayed on every file of
//    tests/fuzz/regressions/<name>/ and tests/fuzz/corpus/<name>/.
// So a crash the fuzzer found stays found by the ordinary test suite, through
// the very same code path.
//
// A harness returns normally when the parser accepted the input or refused it
// the documented way (InputError and the like). Anything else is a finding:
// a sanitizer report, an unexpected exception, or a broken property, which
// fuzz_check() turns into an abort under libFuzzer and an exception (a test
// failure naming the property) under gtest.

#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <string>

// Every target, for the regression test's table.
#define LPRCAL_FUZZ_TARGETS(X) \
  X(drive_csv)                 \
  X(odometry_csv)              \
  X(site_toml)                 \
  X(daemon_config)             \
  X(can_frames)                \
  X(candump)                   \
  X(modbus_registers)          \
  X(control_request)

#ifdef LPRCAL_FUZZ_LIBFUZZER
#include <cstdio>
#include <cstdlib>
#define LPRCAL_FUZZ_TARGET(name) \
  extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size)
#else
#define LPRCAL_FUZZ_TARGET(name) int lprcal::fuzz::name(const std::uint8_t* data, std::size_t size)
#endif

namespace lprcal::fuzz {

#define LPRCAL_FUZZ_DECLARE(name) int name(const std::uint8_t* data, std::size_t size);
LPRCAL_FUZZ_TARGETS(LPRCAL_FUZZ_DECLARE)
#undef LPRCAL_FUZZ_DECLARE

// A property the harness checks beyond "does not crash".
class PropertyBroken : public std::logic_error {
 public:
  using std::logic_error::logic_error;
};

inline void fuzz_check(bool condition, const std::string& property) {
  if (condition) {
    return;
  }
#ifdef LPRCAL_FUZZ_LIBFUZZER
  std::fprintf(stderr, "property broken: %s\n", property.c_str());
  std::abort();
#else
  throw PropertyBroken(property);
#endif
}

inline std::string as_text(const std::uint8_t* data, std::size_t size) {
  return std::string(reinterpret_cast<const char*>(data), size);
}

}  // namespace lprcal::fuzz
