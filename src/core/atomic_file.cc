#include "core/atomic_file.h"

#include <fcntl.h>
#include <limits.h>
#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <mutex>
#include <system_error>

#include "core/errors.h"
#include "core/log.h"

namespace lensqc {
namespace fs = std::filesystem;

namespace {

constexpr const char* kTemporaryPrefix = ".lensqc.tmp-";

// The registry of temporaries in progress, readable from a signal handler: fixed slots, each a
// lock-free state and a path buffer. A slot is written while its state is kWriting and read by
// the handler only while it is kRegistered. When every slot is taken a temporary goes
// unregistered; a later run removes it if a signal leaves it behind.
enum SlotState : int { kFree = 0, kWriting = 1, kRegistered = 2 };
struct Slot {
  std::atomic<int> state{kFree};
  char path[PATH_MAX];
};
constexpr int kSlots = 256;  // a batch worker holds at most 4 at a time
// Constant-initialised (all zero: in .bss, untouched until used), not by a loop at start-up that
// wrote its 1 MB: 256 page faults, some 2 ms of every lensqc command on a virtual machine.
constinit Slot g_slots[kSlots];
static_assert(std::atomic<int>::is_always_lock_free, "the signal handler needs lock-free atomics");

int Register(const fs::path& path) {
  const std::string& s = path.native();
  if (s.size() + 1 > sizeof(Slot::path)) return -1;
  for (int i = 0; i < kSlots; ++i) {
    int expected = kFree;
    if (!g_slots[i].state.compare_exchange_strong(expected, kWriting, std::memory_order_acquire))
      continue;
    std::memcpy(g_slots[i].path, s.c_str(), s.size() + 1);
    g_slots[i].state.store(kRegistered, std::memory_order_release);
    return i;
  }
  return -1;
}

void Unregister(int slot) {
  if (slot < 0) return;
  g_slots[slot].state.store(kWriting, std::memory_order_release);
  g_slots[slot].path[0] = '\0';
  g_slots[slot].state.store(kFree, std::memory_order_release);
}

// SIGINT and SIGTERM where nobody else handles them: the temporaries go, then the process ends
// by the signal's default action (so its parent sees "killed by SIGTERM", as without us).
extern "C" void RemoveTemporariesAndDie(int sig) {
  RemoveRegisteredTemporaries();
  struct sigaction default_action{};
  default_action.sa_handler = SIG_DFL;
  sigemptyset(&default_action.sa_mask);
  sigaction(sig, &default_action, nullptr);
  raise(sig);  // pending until this handler returns, then the default action
}

// Installed on the first temporary. A program with its own handler (batch: Ctrl-C finishes the
// lenses in progress) or an ignored signal (a background job) keeps it.
void InstallSignalCleanup() {
  static std::once_flag once;
  std::call_once(once, [] {
    for (int sig : {SIGINT, SIGTERM}) {
      struct sigaction old{};
      if (sigaction(sig, nullptr, &old) != 0) continue;
      if ((old.sa_flags & SA_SIGINFO) || old.sa_handler != SIG_DFL) continue;
      struct sigaction action{};
      action.sa_handler = RemoveTemporariesAndDie;
      sigemptyset(&action.sa_mask);
      sigaddset(&action.sa_mask, SIGINT);
      sigaddset(&action.sa_mask, SIGTERM);
      sigaction(sig, &action, nullptr);
    }
  });
}

fs::path TemporaryBeside(const fs::path& path) {
  static std::atomic<unsigned> counter{0};
  const fs::path dir = path.has_parent_path() ? path.parent_path() : fs::path(".");
  // Names stay within the 255 bytes of a file name whatever the target's length.
  const std::string name = path.filename().string().substr(0, 160);
  return dir / Str(kTemporaryPrefix, ::getpid(), "-", counter++, "-", name);
}

// Digits at `at` as a number (0 if none); `end` gets the first position after them.
long DigitsAt(const std::string& s, size_t at, size_t* end) {
  long v = 0;
  size_t i = at;
  while (i < s.size() && i - at < 10 && s[i] >= '0' && s[i] <= '9') v = v * 10 + (s[i++] - '0');
  *end = i;
  return i == at ? 0 : v;
}

// The process id in a temporary name of this tool or an earlier version; 0 if it is not one.
long TemporaryPid(const std::string& name) {
  size_t end = 0;
  for (const char* prefix : {kTemporaryPrefix, ".tmp-"}) {
    if (name.rfind(prefix, 0) != 0) continue;
    const long pid = DigitsAt(name, std::strlen(prefix), &end);
    return pid > 0 && end < name.size() && name[end] == '-' ? pid : 0;
  }
  // ".<name>.tmp-<pid>-<n>" (WriteFileAtomically before the prefix above).
  const size_t at = name.rfind(".tmp-");
  if (name.empty() || name[0] != '.' || at == std::string::npos || at == 0) return 0;
  const long pid = DigitsAt(name, at + 5, &end);
  if (pid <= 0 || end >= name.size() || name[end] != '-') return 0;
  size_t last = 0;
  DigitsAt(name, end + 1, &last);
  return last == name.size() && last > end + 1 ? pid : 0;
}

bool ProcessRunning(long pid) { return ::kill(static_cast<pid_t>(pid), 0) == 0 || errno == EPERM; }

fs::path Canonical(const fs::path& p) {
  std::error_code ec;
  fs::path c = fs::weakly_canonical(fs::absolute(p, ec), ec);
  return ec ? fs::absolute(p).lexically_normal() : c;
}

}  // namespace

void RemoveRegisteredTemporaries() noexcept {
  for (Slot& slot : g_slots)
    if (slot.state.load(std::memory_order_acquire) == kRegistered) ::unlink(slot.path);
}

TemporaryFile::TemporaryFile(const fs::path& target) : path_(TemporaryBeside(target)) {
  InstallSignalCleanup();
  std::error_code ec;
  slot_ = Register(fs::absolute(path_, ec));
}

TemporaryFile::~TemporaryFile() {
  if (path_.empty()) return;
  Unregister(slot_);
  std::error_code ignored;
  fs::remove(path_, ignored);
}

TemporaryFile::TemporaryFile(TemporaryFile&& other) noexcept
    : path_(std::move(other.path_)), slot_(other.slot_) {
  other.path_.clear();
  other.slot_ = -1;
}

void TemporaryFile::Release() {
  Unregister(slot_);
  slot_ = -1;
  path_.clear();
}

size_t RemoveStaleTemporaries(const fs::path& dir) {
  size_t removed = 0;
  std::error_code ec;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    const long pid = TemporaryPid(it->path().filename().string());
    if (pid == 0 || ProcessRunning(pid)) continue;
    std::error_code type_ec;
    if (!it->is_regular_file(type_ec) || it->is_symlink(type_ec)) continue;
    std::error_code remove_ec;
    if (fs::remove(it->path(), remove_ec)) ++removed;
  }
  if (removed) LogDebug(dir.string(), ": removed ", removed, " temporary files of an ended run");
  return removed;
}

void RemoveAtomically(const fs::path& path) {
  std::error_code ec;
  if (!fs::is_regular_file(fs::symlink_status(path, ec))) return;
  TemporaryFile aside(path);
  fs::rename(path, aside.Path(), ec);
  if (ec) throw IoError(Str(path.string(), ": cannot remove the earlier file: ", ec.message()));
}  // `aside` unlinks it

void SyncFolder(const fs::path& dir) {  // best effort: the rename itself survives a power cut
  const int fd = ::open(dir.empty() ? "." : dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) return;
  (void)::fsync(fd);
  ::close(fd);
}

bool SameFile(const fs::path& a, const fs::path& b) {
  std::error_code ea, eb, eq;
  if (fs::exists(a, ea) && fs::exists(b, eb)) return fs::equivalent(a, b, eq) && !eq;
  return Canonical(a) == Canonical(b);
}

bool IsSameOrInside(const fs::path& path, const fs::path& dir) {
  const fs::path p = Canonical(path), d = Canonical(dir);
  // `dir`'s components (a trailing separator gives an empty last one) lead `path`'s.
  bool prefix = true;
  auto pi = p.begin();
  for (auto di = d.begin(); di != d.end() && prefix; ++di) {
    if (di->empty()) break;
    prefix = pi != p.end() && *pi == *di;
    ++pi;
  }
  if (prefix) return true;
  // The same folder under another name (a bind mount, a case-insensitive file system).
  std::error_code ec;
  if (!fs::is_directory(d, ec)) return false;
  for (fs::path up = p; !up.empty() && up != up.root_path(); up = up.parent_path())
    if (fs::exists(up, ec) && fs::equivalent(up, d, ec) && !ec) return true;
  return false;
}

void RefuseOutputsOverInputs(const std::vector<fs::path>& outputs,
                             const std::vector<NamedInput>& inputs) {
  for (const fs::path& out : outputs)
    for (const NamedInput& in : inputs)
      if (!in.path.empty() && SameFile(out, in.path))
        throw InvalidInputError(Str(out.string(), " would replace the input ", in.given_as, " ",
                                    in.path.string(), ": choose another output folder"));
}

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

}  // namespace

void WriteFileAtomically(const fs::path& path, const std::function<void(std::ostream&)>& write) {
  std::error_code ec;
  const fs::file_status status = fs::status(path, ec);
  if (!ec && fs::exists(status) && !fs::is_regular_file(status)) {
    if (fs::is_directory(status)) throw IoError(Str(path.string(), ": is a folder, not a file"));
    WriteInPlace(path, write);
    return;
  }
  // Registered while it exists: a SIGINT or SIGTERM during the write removes it.
  TemporaryFile temporary(path);
  const fs::path& tmp = temporary.Path();
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw IoError(Str(path.string(), ": cannot write: ", std::strerror(errno)));
    try {
      write(out);
      out.flush();
    } catch (...) {
      out.close();
      throw;  // `temporary` removes the file
    }
    int write_errno = errno;
    if (out) {
      out.close();  // close can fail too (the last buffered bytes, network file systems)
      write_errno = errno;
    }
    if (!out) throw IoError(Str(path.string(), ": write failed: ", std::strerror(write_errno)));
  }
  if (!SyncFile(tmp)) {
    const int sync_errno = errno;
    throw IoError(Str(path.string(), ": write failed: ", std::strerror(sync_errno)));
  }
  fs::rename(tmp, path, ec);
  if (ec) throw IoError(Str(path.string(), ": cannot replace: ", ec.message()));
  temporary.Release();
  SyncFolder(path.has_parent_path() ? path.parent_path() : fs::path("."));
}

void WriteFileAtomically(const fs::path& path, std::string_view bytes) {
  WriteFileAtomically(path, [&](std::ostream& out) {
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  });
}

}  // namespace lensqc
