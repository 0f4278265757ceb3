#include "lde/io/atomic_file.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <sstream>

#include "lde/core/error.hpp"

namespace lde::io {

namespace fs = std::filesystem;

namespace {

std::string errno_text(int err) { return std::strerror(err); }

// A unique name beside `path`: same directory, so the rename never crosses file systems.
fs::path temporary_beside(const fs::path& path) {
  static std::atomic<unsigned> counter{0};
  fs::path tmp = path;
  tmp += ".tmp." + std::to_string(::getpid()) + "." + std::to_string(counter.fetch_add(1));
  return tmp;
}

// Closes the descriptor and removes the temporary unless released.
struct TempFile {
  fs::path path;
  int fd = -1;
  bool keep = false;
  ~TempFile() {
    if (fd >= 0) ::close(fd);
    if (!keep) {
      std::error_code ec;
      fs::remove(path, ec);
    }
  }
};

}  // namespace

void write_file_atomic(const fs::path& path, std::span<const std::byte> bytes, bool fsync) {
  if (path.empty()) throw IoError("", "empty output path");
  const fs::path parent = path.parent_path().empty() ? fs::path(".") : path.parent_path();
  std::error_code ec;
  if (!fs::is_directory(parent, ec)) {
    throw IoError(path.string(), "cannot write: directory " + parent.string() + " does not exist");
  }
  if (fs::is_directory(path, ec)) throw IoError(path.string(), "cannot write: is a directory");

  TempFile tmp{temporary_beside(path)};
  tmp.fd = ::open(tmp.path.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
  if (tmp.fd < 0)
    throw IoError(path.string(), "cannot create temporary file: " + errno_text(errno));
  const auto* p = reinterpret_cast<const char*>(bytes.data());
  std::size_t left = bytes.size();
  while (left > 0) {
    const ssize_t n = ::write(tmp.fd, p, left);
    if (n < 0) {
      if (errno == EINTR) continue;
      throw IoError(path.string(), "write failed: " + errno_text(errno));
    }
    p += n;
    left -= static_cast<std::size_t>(n);
  }
  if (fsync && ::fsync(tmp.fd) != 0)
    throw IoError(path.string(), "fsync failed: " + errno_text(errno));
  const int fd = tmp.fd;
  tmp.fd = -1;
  if (::close(fd) != 0) throw IoError(path.string(), "close failed: " + errno_text(errno));
  if (::rename(tmp.path.c_str(), path.c_str()) != 0) {
    throw IoError(path.string(), "rename into place failed: " + errno_text(errno));
  }
  tmp.keep = true;
}

void write_file_atomic(const fs::path& path, std::string_view text, bool fsync) {
  write_file_atomic(path, std::as_bytes(std::span<const char>(text.data(), text.size())), fsync);
}

std::string read_file(const fs::path& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) throw IoError(path.string(), "no such file");
  if (fs::is_directory(path, ec)) throw IoError(path.string(), "is a directory, expected a file");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw IoError(path.string(), "cannot open for reading: " + errno_text(errno));
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) throw IoError(path.string(), "read failed");
  return std::move(ss).str();
}

}  // namespace lde::io
