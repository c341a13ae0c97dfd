// libFuzzer harness for the weight-file reader: every input is written to a memory file and opened with
// lbmpc::Lstm::load, the one entry point of the reader. The documented errors (FileOpenError, FileFormatError,
// std::invalid_argument) are the expected outcome for almost every input; anything else (another exception, a
// sanitizer report, a crash, a leak, a timeout) is a finding. A file that loads is run once on a zero window, so
// that whatever the reader accepted is also used. Built by fuzz/CMakeLists.txt; run by `make fuzz`.
#include <sys/mman.h>
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <stdexcept>
#include <string>

#include "lbmpc/lstm.hpp"
#include "lbmpc/safetensors.hpp"

namespace {

/// A memory file (memfd) reached through /proc/self/fd, rewritten for every input.
const std::string& memory_file_path() {
  static const std::string path = [] {
    const int fd = memfd_create("lbmpc_lstm_fuzz", 0);
    if (fd < 0) {
      std::perror("memfd_create");
      std::abort();
    }
    return "/proc/self/fd/" + std::to_string(fd);
  }();
  return path;
}

void write_memory_file(const std::uint8_t* data, std::size_t size) {
  const int fd = std::stoi(memory_file_path().substr(std::string("/proc/self/fd/").size()));
  if (ftruncate(fd, 0) != 0 || (size > 0 && pwrite(fd, data, size, 0) != static_cast<ssize_t>(size))) {
    std::perror("writing the memory file");
    std::abort();
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  write_memory_file(data, size);
  try {
    lbmpc::Lstm lstm = lbmpc::Lstm::load(memory_file_path());
    const Eigen::VectorXd dx = lstm.predict(Eigen::MatrixXd::Zero(lstm.window(), lstm.n_in()));
    if (dx.size() != lstm.n_out()) std::abort();
  } catch (const lbmpc::FileOpenError&) {
  } catch (const lbmpc::FileFormatError&) {
  } catch (const std::invalid_argument&) {
  }
  return 0;
}
