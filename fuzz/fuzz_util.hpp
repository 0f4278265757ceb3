#pragma once
// Shared by the fuzz harnesses (fuzz/*.cpp). A harness feeds one input to one reader and accepts
// exactly two outcomes: it parses, or it throws an lde::Error (the CLI turns that into a clear
// message and exit code 2/3). Any other exception escaping a reader (std::out_of_range,
// YAML::Exception, nlohmann::json::exception, std::bad_alloc, ...) would reach the user as
// "internal error" (exit 1), so it aborts here and the fuzzer records it as a crash; ASan/UBSan
// catch the rest.
//
// Readers that take a directory get a private copy of a tests/fixtures fixture under a scratch
// directory (tmpfs when there is one); the input replaces one file of it, which is put back
// after the run, so each input sees the fixture plus exactly one changed file.

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <filesystem>
#include <map>
#include <string>
#include <string_view>

#include "lde/core/error.hpp"

#ifndef LDE_TEST_DATA_DIR
#error "LDE_TEST_DATA_DIR must name tests/fixtures"
#endif

namespace lde::fuzz {

namespace fs = std::filesystem;

/// This process's scratch directory, created on first use and removed at exit.
const fs::path& scratch();

/// Copies tests/fixtures/<rel> (a file or a directory) to scratch()/<rel> the first time it is asked
/// for; returns the copy.
fs::path fixture_copy(const std::string& rel);

void write_bytes(const fs::path& path, std::string_view bytes);

/// Replaces one file of a fixture copy for the lifetime of the object, then restores it.
class ReplacedFile {
 public:
  ReplacedFile(fs::path path, std::string_view bytes);
  ~ReplacedFile();
  ReplacedFile(const ReplacedFile&) = delete;
  ReplacedFile& operator=(const ReplacedFile&) = delete;

 private:
  fs::path path_;
  bool existed_ = false;
  std::string original_;
};

/// Runs `f`; an lde::Error is the expected way to reject an input, anything else aborts.
template <class F>
void expect_clear_error(F&& f) {
  try {
    f();
  } catch (const lde::Error& e) {
    // Rejected with a clear message: fine. LDE_FUZZ_VERBOSE=1 prints it (to see what a corpus
    // file exercises).
    if (std::getenv("LDE_FUZZ_VERBOSE")) std::fprintf(stderr, "  rejected: %s\n", e.what());
  } catch (const std::exception& e) {
    std::fprintf(stderr, "fuzz: a reader let a non-lde exception escape: %s\n", e.what());
    std::abort();
  }
}

inline std::string_view as_view(const std::uint8_t* data, std::size_t size) {
  return {reinterpret_cast<const char*>(data), size};
}

}  // namespace lde::fuzz
