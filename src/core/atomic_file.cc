#include "core/atomic_file.h"

#include <fcntl.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <system_error>

#include "core/errors.h"
#include "core/log.h"

namespace lensqc {
namespace fs = std::filesystem;

namespace {
fs::path TemporaryBeside(const fs::path& path) {
  static std::atomic<unsigned> counter{0};
  const fs::path dir = path.has_parent_path() ? path.parent_path() : fs::path(".");
  return dir / Str(".", path.filename().string(), ".tmp-", ::getpid(), "-", counter++);
}
}  // namespace

void EnsureDirectory(const fs::path& dir) {
  if (dir.empty()) return;
  std::error_code ec;
  if (fs::exists(dir, ec)) {
    if (!fs::is_directory(dir, ec)) throw IoError(Str(dir.string(), ": exists and is not a folder"));
    return;
  }
  fs::create_directories(dir, ec);
  if (ec) throw IoError(Str(dir.string(), ": cannot create folder: ", ec.message()));
}

namespace {
// Writes straight into an existing device or pipe (/dev/stdout, /dev/full, a FIFO): those cannot be
// replaced by a rename, and must not be (a rename as root would put a regular file in /dev).
void WriteInPlace(const fs::path& path, const std::function<void(std::ostream&)>& write) {
  std::ofstream out(path, std::ios::binary);
  if (!out) throw IoError(Str(path.string(), ": cannot write: ", std::strerror(errno)));
  write(out);
  out.flush();
  const int flush_errno = errno;
  if (!out) throw IoError(Str(path.string(), ": write failed: ", std::strerror(flush_errno)));
}

// Makes the file's bytes durable before the rename publishes it: without it a power cut can leave
// a renamed but empty report on ext4 and others.
bool SyncFile(const fs::path& path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return false;
  const bool ok = ::fsync(fd) == 0;
  ::close(fd);
  return ok;
}

void SyncFolder(const fs::path& dir) {  // best effort: the rename itself survives a power cut
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) return;
  (void)::fsync(fd);
  ::close(fd);
}
}  // namespace

void WriteFileAtomically(const fs::path& path, const std::function<void(std::ostream&)>& write) {
  std::error_code ec;
  const fs::file_status status = fs::status(path, ec);
  if (!ec && fs::exists(status) && !fs::is_regular_file(status)) {
    if (fs::is_directory(status)) throw IoError(Str(path.string(), ": is a folder, not a file"));
    WriteInPlace(path, write);
    return;
  }
  const fs::path tmp = TemporaryBeside(path);
  auto discard = [&tmp] {
    std::error_code ignored;
    fs::remove(tmp, ignored);
  };
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw IoError(Str(path.string(), ": cannot write: ", std::strerror(errno)));
    try {
      write(out);
      out.flush();
    } catch (...) {
      out.close();
      discard();
      throw;
    }
    int write_errno = errno;
    if (out) {
      out.close();  // close can fail too (the last buffered bytes, network file systems)
      write_errno = errno;
    }
    if (!out) {
      discard();
      throw IoError(Str(path.string(), ": write failed: ", std::strerror(write_errno)));
    }
  }
  if (!SyncFile(tmp)) {
    const int sync_errno = errno;
    discard();
    throw IoError(Str(path.string(), ": write failed: ", std::strerror(sync_errno)));
  }
  fs::rename(tmp, path, ec);
  if (ec) {
    discard();
    throw IoError(Str(path.string(), ": cannot replace: ", ec.message()));
  }
  SyncFolder(path.has_parent_path() ? path.parent_path() : fs::path("."));
}

void WriteFileAtomically(const fs::path& path, std::string_view bytes) {
  WriteFileAtomically(path, [&](std::ostream& out) {
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  });
}

}  // namespace lensqc
