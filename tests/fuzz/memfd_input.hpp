#pragma once
// The readers under fuzz open a path. Writing each input to a real file would make the disk the
// bottleneck, so the input goes into one anonymous in-memory file (memfd) that the reader opens
// again through /proc/self/fd/N: a fresh open file description, a real path, no disk.
#include <sys/mman.h>
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>

namespace splam::fuzz {

class MemfdInput {
 public:
  MemfdInput() : fd_(::memfd_create("splam-fuzz-input", 0)) {
    if (fd_ < 0) std::abort();
    path_ = "/proc/self/fd/" + std::to_string(fd_);
  }
  MemfdInput(const MemfdInput&) = delete;
  MemfdInput& operator=(const MemfdInput&) = delete;
  ~MemfdInput() { ::close(fd_); }

  /// Replaces the file's content with the input; returns the path to open.
  const std::string& hold(const std::uint8_t* data, std::size_t size) {
    if (::ftruncate(fd_, 0) != 0) std::abort();
    std::size_t done = 0;
    while (done < size) {
      const ::ssize_t n = ::pwrite(fd_, data + done, size - done, static_cast<off_t>(done));
      if (n <= 0) std::abort();
      done += static_cast<std::size_t>(n);
    }
    return path_;
  }

 private:
  int fd_;
  std::string path_;
};

}  // namespace splam::fuzz
