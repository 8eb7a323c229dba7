// Every input the fuzzers ever crashed on (tests/fuzz/regressions/<target>/),
// and the seed corpora (tests/fuzz/corpus/<target>/), replayed through the
// same harnesses the fuzzers run (fuzz_*.cc, built here as plain functions):
// each must parse or be refused the documented way. A harness that throws
// anything else, breaks a property or trips a sanitizer fails the test.

#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <ostream>
#include <string>
#include <vector>

#include "fuzz_target.h"

namespace lprcal::fuzz {
namespace {

namespace fs = std::filesystem;

using Harness = int (*)(const std::uint8_t*, std::size_t);

struct Target {
  const char* name;
  Harness harness;
};

// The target's name in test listings, not its bytes.
void PrintTo(const Target& target, std::ostream* out) {
  *out << target.name;
}

#define LPRCAL_FUZZ_ENTRY(name) Target{#name, &name},
const Target kTargets[] = {LPRCAL_FUZZ_TARGETS(LPRCAL_FUZZ_ENTRY)};
#undef LPRCAL_FUZZ_ENTRY

std::vector<fs::path> files_in(const fs::path& dir) {
  std::vector<fs::path> files;
  if (fs::is_directory(dir)) {
    for (const fs::directory_entry& entry : fs::directory_iterator(dir)) {
      if (entry.is_regular_file() && entry.path().filename() != "README.md") {
        files.push_back(entry.path());
      }
    }
  }
  std::sort(files.begin(), files.end());
  return files;
}

std::string read_bytes(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

// Runs one harness on every file of `dir`; returns how many it ran.
std::size_t replay(const Target& target, const fs::path& dir) {
  std::size_t count = 0;
  for (const fs::path& file : files_in(dir)) {
    SCOPED_TRACE(file.string());
    const std::string bytes = read_bytes(file);
    try {
      target.harness(reinterpret_cast<const std::uint8_t*>(bytes.data()), bytes.size());
    } catch (const PropertyBroken& e) {
      ADD_FAILURE() << target.name << ": property broken: " << e.what();
    } catch (const std::exception& e) {
      ADD_FAILURE() << target.name << ": unexpected exception: " << e.what();
    }
    ++count;
  }
  return count;
}

class FuzzRegression : public ::testing::TestWithParam<Target> {};

TEST_P(FuzzRegression, EveryRegressionInputIsHandledCleanly) {
  if (replay(GetParam(), fs::path(LPRCAL_FUZZ_DIR) / "regressions" / GetParam().name) == 0) {
    GTEST_SKIP() << "no crash found by fuzz_" << GetParam().name << " so far";
  }
}

TEST_P(FuzzRegression, EverySeedIsHandledCleanly) {
  const std::size_t seeds =
      replay(GetParam(), fs::path(LPRCAL_FUZZ_DIR) / "corpus" / GetParam().name);
  EXPECT_GE(seeds, 3u) << "tests/fuzz/corpus/" << GetParam().name << " needs a few seeds";
}

// The empty input and a long run of one byte, which every parser must survive.
TEST_P(FuzzRegression, DegenerateInputsAreHandledCleanly) {
  const std::string inputs[] = {"", std::string(1, '\0'), std::string(100000, '\n'),
                                std::string(100000, '['), std::string(100000, '\xff')};
  for (const std::string& input : inputs) {
    EXPECT_NO_THROW(
        GetParam().harness(reinterpret_cast<const std::uint8_t*>(input.data()), input.size()))
        << "input of " << input.size() << " bytes";
  }
}

std::string target_name(const ::testing::TestParamInfo<Target>& param) {
  return param.param.name;
}

INSTANTIATE_TEST_SUITE_P(Targets, FuzzRegression, ::testing::ValuesIn(kTargets), target_name);

}  // namespace
}  // namespace lprcal::fuzz
