// Whole-file reads and atomic writes.
//
// Results are written to a temporary file next to the destination and
// renamed over it, so a crash, a full disk or a kill mid-write leaves either
// the old file or the new one, never half of the new one.

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <filesystem>
#include <string>
#include <system_error>
#include <utility>
#include <vector>

#include "lprcal/error.h"
#include "lprcal/io.h"

namespace lprcal {
namespace {

// A failed step of writing the tmp file; write_file_atomic turns it into the
// std::system_error that names the destination.
struct StepFailure {
  int error;
  const char* step;
};

// Closes the descriptor on every path out, errors included.
class FileDescriptor {
 public:
  explicit FileDescriptor(int fd) : fd_(fd) {}
  FileDescriptor(const FileDescriptor&) = delete;
  FileDescriptor& operator=(const FileDescriptor&) = delete;
  ~FileDescriptor() {
    if (fd_ >= 0) {
      ::close(fd_);
    }
  }

  int get() const { return fd_; }
  // close() can report a deferred write error (NFS), so the writer checks it.
  int close() {
    const int result = ::close(fd_);
    fd_ = -1;
    return result;
  }

 private:
  int fd_;
};

std::string directory_of(const std::string& path) {
  const std::string parent = std::filesystem::path(path).parent_path().string();
  return parent.empty() ? std::string(".") : parent;
}

// Creates the tmp file next to `path`. The name is unique within the process
// (counter) and across processes (pid); O_EXCL makes sure it is ours, never a
// file or symlink already there (a leftover of a crashed run that had the
// same pid is skipped, not overwritten and not removed).
int create_temporary(const std::string& path, std::string* tmp) {
  static std::atomic<unsigned> counter{0};
  constexpr int kAttempts = 100;
  for (int attempt = 0; attempt < kAttempts; ++attempt) {
    *tmp = path + ".tmp-" + std::to_string(::getpid()) + "-" + std::to_string(counter++);
    // Mode 0666 leaves the permissions to the umask, as for any new file.
    const int fd = ::open(tmp->c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
    if (fd >= 0 || errno != EEXIST) {
      return fd;
    }
  }
  return -1;
}

void write_all(int fd, const std::string& content) {
  const char* data = content.data();
  std::size_t left = content.size();
  while (left > 0) {
    const ssize_t written = ::write(fd, data, left);
    if (written < 0) {
      if (errno == EINTR) {
        continue;
      }
      throw StepFailure{errno, "writing"};
    }
    data += written;
    left -= static_cast<std::size_t>(written);
  }
}

void write_content(FileDescriptor& fd, const std::string& content) {
  write_all(fd.get(), content);
  if (::fsync(fd.get()) != 0) {
    throw StepFailure{errno, "syncing"};
  }
  if (fd.close() != 0) {
    throw StepFailure{errno, "closing"};
  }
}

// Makes the rename itself durable. Some file systems cannot sync a directory
// (EINVAL); the data is already safe there, so that is not an error.
void sync_directory(const std::string& directory, const std::string& path) {
  FileDescriptor fd(::open(directory.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC));
  if (fd.get() < 0) {
    const int error = errno;
    throw std::system_error(error, std::generic_category(),
                            "wrote '" + path + "' but cannot open its directory to sync it");
  }
  if (::fsync(fd.get()) != 0 && errno != EINVAL) {
    const int error = errno;
    throw std::system_error(error, std::generic_category(),
                            "wrote '" + path + "' but cannot sync its directory");
  }
}

}  // namespace

void write_file_atomic(const std::string& path, const std::string& content) {
  write_files_atomic({{path, content}});
}

void write_files_atomic(const std::vector<std::pair<std::string, std::string>>& files) {
  // Every tmp file is written and synced before the first rename, so a full
  // disk or a missing directory leaves all destinations as they were.
  std::vector<std::string> tmps;
  auto discard = [&tmps]() {
    for (const std::string& tmp : tmps) {
      ::unlink(tmp.c_str());
    }
  };
  for (const auto& [path, content] : files) {
    std::string tmp;
    FileDescriptor fd(create_temporary(path, &tmp));
    if (fd.get() < 0) {
      const int error = errno;
      discard();
      throw std::system_error(error, std::generic_category(),
                              "cannot write '" + path + "' (creating the temporary file)");
    }
    tmps.push_back(tmp);
    try {
      write_content(fd, content);
    } catch (const StepFailure& failure) {
      discard();
      // Name the destination: the user never asked for the tmp file.
      throw std::system_error(failure.error, std::generic_category(),
                              "cannot write '" + path + "' (" + failure.step + ")");
    }
  }
  for (std::size_t i = 0; i < files.size(); ++i) {
    if (::rename(tmps[i].c_str(), files[i].first.c_str()) != 0) {
      const int error = errno;
      for (std::size_t j = i; j < tmps.size(); ++j) {
        ::unlink(tmps[j].c_str());
      }
      throw std::system_error(
          error, std::generic_category(),
          "cannot write '" + files[i].first + "' (renaming the temporary file over it)");
    }
  }
  for (const auto& file : files) {
    sync_directory(directory_of(file.first), file.first);
  }
}

std::string read_file(const std::string& path) {
  FileDescriptor fd(::open(path.c_str(), O_RDONLY | O_CLOEXEC));
  if (fd.get() < 0) {
    const int error = errno;
    throw InputError(path, 0, "", std::generic_category().message(error));
  }
  std::string content;
  struct stat info {};
  if (::fstat(fd.get(), &info) == 0 && S_ISREG(info.st_mode)) {
    content.reserve(static_cast<std::size_t>(info.st_size));
  }
  char buffer[1 << 16];
  while (true) {
    const ssize_t got = ::read(fd.get(), buffer, sizeof buffer);
    if (got < 0) {
      if (errno == EINTR) {
        continue;
      }
      const int error = errno;
      throw InputError(path, 0, "", std::generic_category().message(error));
    }
    if (got == 0) {
      break;
    }
    content.append(buffer, static_cast<std::size_t>(got));
  }
  return content;
}

}  // namespace lprcal
