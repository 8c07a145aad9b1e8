#include "qc/plant/watch.h"

#include <fcntl.h>
#include <poll.h>
#include <stdio.h>  // renameat2
#include <sys/file.h>  // flock
#include <sys/inotify.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <deque>
#include <map>
#include <set>
#include <system_error>

#include "core/atomic_file.h"
#include "core/errors.h"
#include "core/log.h"
#include "core/text.h"
#include "core/timer.h"
#include "qc/plant/station.h"
#include "render/render_session.h"
#include "reports/csv.h"

namespace lensqc::qc {
namespace {

namespace fs = std::filesystem;
using WallClock = std::chrono::system_clock;

bool IsMeasurementExtension(const std::string& name) {
  const std::string ext = AsciiLower(fs::path(name).extension().string());
  return ext == ".xyz" || ext == ".csv" || ext == ".ply";
}

using reports::CsvField;

WallClock::time_point FromTimespec(const struct timespec& t) {
  return WallClock::time_point(std::chrono::duration_cast<WallClock::duration>(
      std::chrono::seconds(t.tv_sec) + std::chrono::nanoseconds(t.tv_nsec)));
}

// The last change of a file: its status change time, which a write and a rename into the folder
// both set (the modification time of a renamed file may be much older).
std::optional<WallClock::time_point> LastChange(const fs::path& path) {
  struct stat st{};
  if (::lstat(path.c_str(), &st) != 0) return std::nullopt;
  return std::max(FromTimespec(st.st_mtim), FromTimespec(st.st_ctim));
}

double SecondsBetween(WallClock::time_point from, WallClock::time_point to) {
  return std::chrono::duration<double>(to - from).count();
}

}  // namespace

std::string PrintableName(const std::string& name) {
  std::string out;
  for (unsigned char c : name) {
    if (c >= 0x20 && c < 0x7f && c != '\\') {
      out += static_cast<char>(c);
    } else {
      char buf[8];
      std::snprintf(buf, sizeof buf, "\\x%02x", c);
      out += buf;
    }
  }
  return out;
}

LensMapper::LensMapper(std::vector<ManifestEntry> manifest, std::vector<fs::path> designs)
    : manifest_(std::move(manifest)), designs_(std::move(designs)) {
  if (manifest_.empty() == designs_.empty())
    throw InvalidInputError("watch needs exactly one of --manifest CSV and --design FILE...");
  std::map<std::string, long> names;  // measured file name -> manifest line
  for (const ManifestEntry& e : manifest_) {
    const std::string name = e.measured.filename().string();
    if (const auto [it, fresh] = names.emplace(name, e.line); !fresh)
      throw InvalidInputError(Str("manifest lines ", it->second, " and ", e.line,
                                  " both name the measurement file '", PrintableName(name),
                                  "' (watch finds a lens by its measurement's file name)"));
  }
  std::map<std::string, fs::path> stems;
  for (const fs::path& d : designs_) {
    const std::string stem = AsciiLower(d.stem().string());
    if (const auto [it, fresh] = stems.emplace(stem, d); !fresh)
      throw InvalidInputError(Str("--design ", it->second.string(), " and ", d.string(),
                                  " have the same name without extension: a measurement's name "
                                  "could not tell them apart"));
  }
}

namespace {

// A DCS job file (issue 30): the name ends in .dcs (any case).
bool IsJobFileName(const std::string& name) {
  const std::string lower = AsciiLower(name);
  return lower.size() > 4 && lower.compare(lower.size() - 4, 4, ".dcs") == 0;
}

// The job file beside a measurement, unless the manifest's line names one: the measurement's
// name with .dcs (or .DCS) for its extension ("lens42.xyz" -> "lens42.dcs"); else, for a name
// ending in an eye ("4711-R.xyz", "4711_l.csv": '-', '_' or '.' and R or L), the name without it
// ("4711.dcs"), read for that eye (unless the manifest's line gives the eye).
void AttachJobFile(ManifestEntry& e, const fs::path& dir) {
  if (e.options.count("job_file")) return;
  const std::string stem = e.measured.stem().string();
  std::vector<std::pair<std::string, std::string>> names = {{stem, ""}};  // name, eye
  const size_t n = stem.size();
  if (n > 2 && std::strchr("-_.", stem[n - 2]) && std::strchr("RrLl", stem[n - 1]))
    names.emplace_back(stem.substr(0, n - 2), std::strchr("Rr", stem[n - 1]) ? "R" : "L");
  for (const auto& [name, eye] : names)
    for (const char* ext : {".dcs", ".DCS"}) {
      const fs::path job = dir / (name + ext);
      std::error_code ec;
      if (!fs::is_regular_file(job, ec)) continue;
      e.options["job_file"] = job.string();
      if (!eye.empty() && !e.options.count("eye")) e.options["eye"] = eye;
      return;
    }
}

}  // namespace

LensMapper::Mapping LensMapper::Map(const std::string& name, const fs::path& dir) const {
  Mapping m;
  if (name.empty() || name[0] == '.') {
    m.kind = Kind::kIgnore;
    return m;
  }
  if (IsJobFileName(name)) {  // a job file waits beside its measurement (AttachJobFile)
    m.kind = Kind::kIgnore;
    return m;
  }
  if (!IsMeasurementExtension(name)) {
    m.reason = "not a measurement file (the name must end in .xyz, .csv or .ply)";
    return m;
  }
  if (!manifest_.empty()) {
    const auto it = std::find_if(manifest_.begin(), manifest_.end(), [&](const ManifestEntry& e) {
      return e.measured.filename().string() == name;
    });
    if (it == manifest_.end()) {
      m.reason = "no line of the manifest has this file as its measurement";
      return m;
    }
    m.entry = *it;
  } else {
    const fs::path* best = nullptr;
    size_t best_size = 0;
    const std::string lower = AsciiLower(name);
    for (const fs::path& d : designs_) {
      const std::string stem = AsciiLower(d.stem().string());
      const bool prefixes = lower.size() > stem.size() && lower.compare(0, stem.size(), stem) == 0 &&
                            std::strchr("-_.", lower[stem.size()]) != nullptr;
      if ((designs_.size() == 1 || prefixes) && (!best || stem.size() > best_size))
        best = &d, best_size = stem.size();
    }
    if (!best) {
      std::string known;
      for (const fs::path& d : designs_) known += (known.empty() ? "" : ", ") + d.stem().string();
      m.reason = Str("no design's name begins the file's name followed by '-', '_' or '.' "
                     "(designs: ", known, ")");
      return m;
    }
    m.entry.lens_id = fs::path(name).stem().string();
    m.entry.design = *best;
    try {
      ValidateLensId(m.entry.lens_id);
    } catch (const InvalidInputError& e) {
      m.reason = Str("the name without extension is the lens id: ", e.what());
      return m;
    }
  }
  m.entry.measured = dir / name;
  AttachJobFile(m.entry, dir);
  m.entry.line = 0;
  m.kind = Kind::kLens;
  return m;
}

std::vector<fs::path> LensMapper::Designs() const {
  std::vector<fs::path> out = designs_;
  for (const ManifestEntry& e : manifest_)
    if (std::find(out.begin(), out.end(), e.design) == out.end()) out.push_back(e.design);
  return out;
}

fs::path MoveWithoutReplacing(const fs::path& from, const fs::path& to_dir,
                              const std::string& name) {
  EnsureDirectory(to_dir);
  // Within NAME_MAX with a reason file's suffix and a counter, whatever the name's length.
  const std::string base = name.substr(0, 200);
  for (int n = 1; n < 10000; ++n) {
    const fs::path to = to_dir / (n == 1 ? base : Str(base, "~", n));
    // Never over another file, nor over one that appears meanwhile.
    if (::renameat2(AT_FDCWD, from.c_str(), AT_FDCWD, to.c_str(), RENAME_NOREPLACE) == 0) {
      SyncFolder(to_dir);
      SyncFolder(from.parent_path());
      return to;
    }
    if (errno == ENOENT && ::access(from.c_str(), F_OK) != 0) return {};
    if (errno != EEXIST)
      throw IoError(Str(from.string(), ": cannot be moved to ", to_dir.string(), ": ",
                        std::strerror(errno)));
  }
  throw IoError(Str(from.string(), ": cannot be moved to ", to_dir.string(),
                    ": too many files of that name there"));
}

fs::path MoveAside(const fs::path& dir, const std::string& name, const std::string& reason) {
  const fs::path rejected = dir / "rejected";
  EnsureDirectory(rejected);
  RemoveStaleTemporaries(rejected);  // of reason files a killed watch was writing
  const fs::path to = MoveWithoutReplacing(dir / name, rejected, name);
  if (to.empty()) return to;
  WriteFileAtomically(rejected / (to.filename().string() + ".reason.txt"),
                      Str("file: ", PrintableName(name), "\nrejected_utc: ", UtcNowIso(),
                          "\nreason: ", reason, "\n"));
  SyncFolder(rejected);
  return to;
}

fs::path WatchOptions::DoneDir() const { return done_dir.empty() ? dir / "done" : done_dir; }

void WatchOptions::Validate() const {
  if (dir.empty()) throw InvalidInputError("watch: no folder to watch given");
  if (out_dir.empty()) throw InvalidInputError("watch needs --out DIR");
  if (!(settle_s >= 0 && settle_s <= 3600))
    throw InvalidInputError(Str("--settle-s must be in [0, 3600], got ", settle_s));
  if (manifest.empty() == designs.empty())
    throw InvalidInputError("watch needs exactly one of --manifest CSV and --design FILE...");
  if (!keep_measured && !done_dir.empty() && fs::absolute(done_dir).lexically_normal() ==
                                                 fs::absolute(dir).lexically_normal())
    throw InvalidInputError("--done-dir is the watched folder: checked files would arrive again");
  // Each lens's options as it will be checked (a manifest line's own, or the defaults with a
  // design), so that a bad value stops the watch before the first file.
  for (const ManifestEntry& e : manifest) OptionsForEntry(e, defaults).Validate();
  for (const fs::path& d : designs) {
    ManifestEntry e;
    e.lens_id = "watch";
    e.design = d;
    e.measured = dir / "measurement.xyz";
    OptionsForEntry(e, defaults).Validate();
  }
}

const char* ToString(WatchOutcome outcome) {
  switch (outcome) {
    case WatchOutcome::kChecked: return "checked";
    case WatchOutcome::kSkipped: return "skipped";
    case WatchOutcome::kRejected: return "rejected";
  }
  return "rejected";
}

namespace {

// Before anything is written: the watch's outputs and the watched folder stay apart, and no file
// it reads lies in the folder (it would be taken, or moved aside, as a measurement).
void RefuseOverlaps(const WatchOptions& o, const LensMapper& mapper, const fs::path& db_path) {
  if (IsSameOrInside(o.out_dir, o.dir))
    throw InvalidInputError(Str("the output folder ", o.out_dir.string(), " is the watched folder ",
                                o.dir.string(), " or inside it: choose an output folder outside it"));
  if (IsSameOrInside(db_path, o.dir))
    throw InvalidInputError(Str("the history ", db_path.string(), " lies inside the watched folder ",
                                o.dir.string(), ": choose another --db"));
  if (IsSameOrInside(o.dir, o.out_dir / "lenses"))
    throw InvalidInputError(Str("the watched folder ", o.dir.string(), " lies inside ",
                                (o.out_dir / "lenses").string(),
                                ", which the watch writes: choose another folder"));
  if (!o.keep_measured && IsSameOrInside(o.DoneDir(), o.out_dir / "lenses"))
    throw InvalidInputError(Str("the --done-dir ", o.DoneDir().string(), " lies inside ",
                                (o.out_dir / "lenses").string(),
                                ", which the watch writes: choose another folder"));
  std::vector<NamedInput> inputs = o.other_inputs;
  // The summaries and the index the watch keeps (as batch's) replace no file it reads.
  lensqc::RefuseOutputsOverInputs(
      {o.out_dir / "summary.csv", o.out_dir / "summary.json", o.out_dir / "index.html"}, inputs);
  for (const fs::path& d : mapper.Designs()) inputs.push_back({d, "design"});
  for (const NamedInput& in : inputs)
    if (IsSameOrInside(in.path, o.dir))
      throw InvalidInputError(Str("the ", in.given_as, " ", in.path.string(),
                                  " lies inside the watched folder ", o.dir.string(),
                                  " (it would be taken as a measurement): keep it elsewhere"));
}

// Appends one line to OUT/rejects.csv (made with its header), whole in one write.
void LogReject(const fs::path& log, const std::string& name, const fs::path& moved_to,
               const std::string& reason) {
  std::error_code ec;
  const bool fresh = !fs::exists(log, ec);
  const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  if (fd < 0) throw IoError(Str(log.string(), ": cannot open: ", std::strerror(errno)));
  std::string line = fresh ? "utc,file,moved_to,reason\n" : "";
  line += Str(UtcNowIso(), ",", CsvField(PrintableName(name)), ",",
              CsvField(PrintableName(moved_to.string())), ",", CsvField(reason), "\n");
  const ssize_t n = ::write(fd, line.data(), line.size());
  const int err = errno;
  ::close(fd);
  if (n != static_cast<ssize_t>(line.size()))
    throw IoError(Str(log.string(), ": cannot write: ", std::strerror(err)));
}

// The files waiting to be checked, in arrival order, each once; and those not yet complete
// (closed after a write, or found at the start): they wait until their size and last change
// have stayed the same for settle_s.
class ArrivalQueue {
 public:
  void Add(const std::string& name, WallClock::time_point arrival) {
    young_.erase(name);
    if (queued_.insert(name).second) order_.push_back({name, arrival});
  }
  void AddYoung(const std::string& name, WallClock::time_point changed) {
    if (queued_.count(name)) return;
    Young& y = young_[name];
    y.changed = std::max(y.changed, changed);
    y.size_since = WallClock::now();  // a new write: the size is looked at again from now
  }
  // Young files quiet for `settle_s` join the queue; returns the seconds until the next may.
  double PromoteSettled(const fs::path& dir, double settle_s, WallClock::time_point start) {
    double wait = -1;
    const WallClock::time_point now = WallClock::now();
    for (auto it = young_.begin(); it != young_.end();) {
      struct stat st{};
      const std::optional<WallClock::time_point> changed = LastChange(dir / it->first);
      if (!changed || ::lstat((dir / it->first).c_str(), &st) != 0) {
        it = young_.erase(it);  // gone
        continue;
      }
      Young& y = it->second;
      if (st.st_size != y.size) y.size = st.st_size, y.size_since = now;
      y.changed = std::max(y.changed, *changed);
      const double quiet = SecondsBetween(std::max(y.changed, y.size_since), now);
      if (quiet >= settle_s) {
        const std::string name = it->first;
        const WallClock::time_point arrival = y.changed;
        it = young_.erase(it);
        Add(name, std::max(arrival, start));
        continue;
      }
      wait = wait < 0 ? settle_s - quiet : std::min(wait, settle_s - quiet);
      ++it;
    }
    return wait;
  }
  bool Empty() const { return order_.empty(); }
  std::pair<std::string, WallClock::time_point> Pop() {
    auto front = order_.front();
    order_.pop_front();
    queued_.erase(front.first);
    return front;
  }

 private:
  std::deque<std::pair<std::string, WallClock::time_point>> order_;
  std::set<std::string> queued_;
  struct Young {
    WallClock::time_point changed{};     // its last change seen
    off_t size = -1;                     // its size when last looked at
    WallClock::time_point size_since{};  // since when it has had that size
  };
  std::map<std::string, Young> young_;
};

class Inotify {
 public:
  explicit Inotify(const fs::path& dir) {
    fd_ = ::inotify_init1(IN_NONBLOCK | IN_CLOEXEC);
    if (fd_ < 0) throw IoError(Str(dir.string(), ": cannot watch: ", std::strerror(errno)));
    if (::inotify_add_watch(fd_, dir.c_str(),
                            IN_CLOSE_WRITE | IN_MOVED_TO | IN_DELETE_SELF | IN_MOVE_SELF |
                                IN_ONLYDIR) < 0) {
      const int err = errno;
      ::close(fd_);
      throw IoError(Str(dir.string(), ": cannot watch: ", std::strerror(err)));
    }
  }
  ~Inotify() { ::close(fd_); }
  Inotify(const Inotify&) = delete;
  Inotify& operator=(const Inotify&) = delete;
  int fd() const { return fd_; }

 private:
  int fd_ = -1;
};

// A claim on one file of the watched folder, between stations watching the same folder (issue
// 32): the lock file DIR/.lensqc-claims/<name>, held with flock(LOCK_EX) while the file is
// checked and moved to done/ or rejected/, then removed. The kernel releases a lock when its
// holder ends (kill -9 included), so the claim file a dead station left is taken over by the
// next station that tries: a stale claim never blocks a file. A lock taken on a claim file that
// another station removed meanwhile (its inode no longer the name's) is dropped and taken again.
// flock is between processes of one machine (a local file system; not NFS).
class FileClaim {
 public:
  FileClaim(const fs::path& claims_dir, const std::string& name) : path_(claims_dir / name) {
    for (;;) {
      fd_ = ::open(path_.c_str(), O_RDWR | O_CREAT | O_CLOEXEC | O_NOFOLLOW, 0644);
      if (fd_ < 0) throw IoError(Str(path_.string(), ": cannot claim: ", std::strerror(errno)));
      if (::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
        const int err = errno;
        Drop();
        if (err == EWOULDBLOCK) return;  // another station checks it now
        throw IoError(Str(path_.string(), ": cannot claim: ", std::strerror(err)));
      }
      struct stat held{}, named{};
      if (::fstat(fd_, &held) == 0 && ::lstat(path_.c_str(), &named) == 0 &&
          held.st_dev == named.st_dev && held.st_ino == named.st_ino)
        return;  // ours
      Drop();  // removed by its holder after we opened it: claim the name again
    }
  }
  ~FileClaim() {
    if (fd_ >= 0) ::unlink(path_.c_str());  // while the lock is held: no one else has it
    Drop();
  }
  FileClaim(const FileClaim&) = delete;
  FileClaim& operator=(const FileClaim&) = delete;
  bool Held() const { return fd_ >= 0; }

 private:
  void Drop() {
    if (fd_ >= 0) ::close(fd_);
    fd_ = -1;
  }
  fs::path path_;
  int fd_ = -1;
};

// A server that does not answer never outlasts the watch's stop.
HistoryOptions HistoryAt(const WatchOptions& o) {
  HistoryOptions h;
  h.stop = o.stop;
  return h;
}

// The watch's state: what stays warm between lenses and the files waiting.
class Station {
 public:
  Station(const WatchOptions& options, const LensMapper& mapper, const fs::path& db_path,
          const std::function<void(const WatchFileResult&)>& on_file)
      : o_(options), mapper_(mapper), on_file_(on_file), history_(db_path, HistoryAt(options)),
        gfx_(StationRenderSession(WantsEglRenderer(options.defaults))),
        rules_{false, false, options.lensqc_version} {
    w_.db_path = db_path;
    batch_options_.defaults = o_.defaults;
    batch_options_.out_dir = o_.out_dir;
    batch_options_.per_lens_scale = true;  // a scale for all would redraw every thumbnail
    batch_.jobs = 1;
    w_.rejects_log = o_.out_dir / "rejects.csv";
    // Lens ids met so far, by lower case: folders differing only in case collide on a
    // case-insensitive file system, as batch refuses too.
    std::error_code ec;
    for (const auto& e : fs::directory_iterator(o_.out_dir / "lenses", ec))
      if (e.is_directory(ec))
        ids_.emplace(AsciiLower(e.path().filename().string()), e.path().filename().string());
    try {
      EnsureDirectory(claims_dir_);
    } catch (const IoError& e) {
      throw IoError(Str(e.what(), " (the claims of stations watching ", o_.dir.string(),
                        " live there)"));
    }
    PrepareDesigns();
  }

  WatchResult Run() {
    // The watch before the listing: a file closed in between is seen by both, and queued once.
    Inotify inotify(o_.dir);
    start_ = WallClock::now();
    const size_t found = Scan();
    if (o_.on_ready) o_.on_ready(w_.designs_prepared, found);
    auto stopped = [&] { return o_.stop && o_.stop->load(); };
    while (!stopped()) {
      Drain(inotify.fd());
      const double settle_wait = queue_.PromoteSettled(o_.dir, o_.settle_s, start_);
      if (!queue_.Empty()) {
        const auto [name, arrival] = queue_.Pop();
        Process(name, arrival);
        continue;
      }
      if (RetryClaimedElsewhere()) continue;
      // Idle: wake on an event, a signal (EINTR), a young file's time, or to look at the flag.
      int timeout_ms = 250;
      if (settle_wait >= 0)
        timeout_ms = std::min(timeout_ms, static_cast<int>(settle_wait * 1000) + 1);
      struct pollfd p{inotify.fd(), POLLIN, 0};
      ::poll(&p, 1, timeout_ms);
    }
    return w_;
  }

 private:
  // Every design before the first file: its first lens is as fast as the others.
  void PrepareDesigns() {
    for (const fs::path& d : mapper_.Designs()) {
      CheckOptions o = o_.defaults;
      o.design_path = d;
      std::string sha;
      try {
        sha = Sha256File(d);
      } catch (const IoError& e) {
        LogWarning("watch: ", e.what(), " (its lenses will be rejected)");
        continue;
      }
      if (!designs_.Get(o, sha))
        LogWarning("watch: design ", d.string(), " cannot be prepared (its lenses will be rejected)");
    }
    w_.designs_prepared = designs_.Prepared();
  }

  // The files there now, in name order; those changed within settle_s wait. Returns how many.
  size_t Scan() {
    std::error_code ec;
    std::vector<std::string> names;
    for (fs::directory_iterator it(o_.dir, ec), end; !ec && it != end; it.increment(ec))
      if (it->path() != claims_dir_) names.push_back(it->path().filename().string());
    if (ec) throw IoError(Str(o_.dir.string(), ": cannot list: ", ec.message()));
    std::sort(names.begin(), names.end());
    for (const std::string& name : names) {
      const fs::path p = o_.dir / name;
      if (fs::is_directory(fs::symlink_status(p, ec))) continue;
      const std::optional<WallClock::time_point> changed = LastChange(p);
      if (!changed) continue;
      if (SecondsBetween(*changed, WallClock::now()) < o_.settle_s) queue_.AddYoung(name, *changed);
      else queue_.Add(name, std::max(*changed, start_));
    }
    return names.size();
  }

  // Reads the events there are, without waiting.
  void Drain(int fd) {
    for (;;) {
      const ssize_t n = ::read(fd, buffer_, sizeof buffer_);
      if (n < 0 && errno == EINTR) continue;
      if (n < 0 && errno == EAGAIN) return;
      if (n <= 0) throw IoError(Str(o_.dir.string(), ": watch failed: ", std::strerror(errno)));
      for (ssize_t at = 0; at < n;) {
        const auto* ev = reinterpret_cast<const struct inotify_event*>(buffer_ + at);
        at += static_cast<ssize_t>(sizeof(struct inotify_event) + ev->len);
        if (ev->mask & (IN_DELETE_SELF | IN_MOVE_SELF | IN_IGNORED))
          throw IoError(Str(o_.dir.string(), ": the watched folder was removed or moved"));
        if (ev->mask & IN_Q_OVERFLOW) {
          // Events were lost: every file there is looked at again (those checked are skipped).
          LogWarning("watch: too many files at once, the folder is listed again");
          Scan();
          continue;
        }
        if (ev->len == 0 || (ev->mask & IN_ISDIR)) continue;
        const std::string name(ev->name);
        const WallClock::time_point changed = LastChange(o_.dir / name).value_or(WallClock::now());
        // Renamed in: complete (a writer renames a finished file). Closed after a write: it may
        // be written again (appends), so it waits until quiet (issue 27.8).
        if (ev->mask & IN_MOVED_TO)
          queue_.Add(name, changed);
        else
          queue_.AddYoung(name, changed);
      }
    }
  }

  void Reject(WatchFileResult& r, const std::string& reason) {
    r.outcome = WatchOutcome::kRejected;
    r.reason = reason;
    try {
      r.moved_to = MoveAside(o_.dir, r.file_name, reason);
      if (r.moved_to.empty()) r.reason += " (the file vanished before it could be moved aside)";
    } catch (const IoError& e) {
      r.reason += Str(" (left in place: ", e.what(), ")");
    }
    LogReject(w_.rejects_log, r.file_name, r.moved_to, r.reason);
    ++w_.rejected;
  }

  // The lens of a mapped file, checked into its folder and the history.
  void CheckLens(const ManifestEntry& entry, WatchFileResult& r) {
    r.lens.lens_id = entry.lens_id;
    r.lens.record.key.lens_id = entry.lens_id;
    r.lens.output_dir = LensOutputFolder(o_.out_dir, entry.lens_id);
    CheckOptions options;
    try {
      options = OptionsForEntry(entry, o_.defaults);
    } catch (const Error& e) {  // a job file beside the measurement that cannot be read (issue 30)
      return Reject(r, e.what());
    }
    CheckLensIntoHistory(options, rules_, history_, designs_, RendererOf(gfx_), r.lens, &r.times);
    r.outcome = r.lens.status == LensStatus::kSkipped ? WatchOutcome::kSkipped
                                                       : WatchOutcome::kChecked;
    if (r.lens.record.verdict == Verdict::kError) return Reject(r, r.lens.record.reason);
    MoveToDone(r);
    ++(r.outcome == WatchOutcome::kSkipped ? w_.skipped : w_.checked);
    switch (r.lens.record.verdict) {
      case Verdict::kPass: ++w_.pass; break;
      case Verdict::kFail: ++w_.fail; break;
      case Verdict::kIndeterminate: ++w_.indeterminate; break;
      case Verdict::kError: break;
    }
  }

  // OUT/summary.csv, summary.json and index.html of the lenses this watch has seen, with the
  // lens just done (its latest check replacing an earlier one of the same id), written as batch
  // writes them (WriteBatchOutputs: thumbnails each on its own scale, those made kept). A failure
  // is a warning: the lens's outputs and row are in place, and the next lens writes them again.
  void KeepBatchOutputs(const BatchLensResult& lens) {
    const auto [it, fresh] = batch_index_.emplace(lens.lens_id, batch_.lenses.size());
    if (fresh) batch_.lenses.push_back(lens);
    else batch_.lenses[it->second] = lens;
    try {
      WriteBatchOutputs(batch_, batch_options_, Str("lensqc watch ", o_.dir.filename().string()));
    } catch (const std::exception& e) {
      LogWarning("watch: the summary and index in ", o_.out_dir.string(),
                 " are not current: ", e.what());
    }
  }

  // A checked file goes to the done folder (unless keep_measured), never over another; one that
  // cannot be moved stays where it is, with a warning.
  void MoveToDone(WatchFileResult& r) {
    if (o_.keep_measured) return;
    try {
      r.done_to = MoveWithoutReplacing(o_.dir / r.file_name, o_.DoneDir(), r.file_name);
    } catch (const IoError& e) {
      LogWarning("watch: ", PrintableName(r.file_name), ": left in ", o_.dir.string(), ": ",
                 e.what());
    }
  }

  // A file another station had claimed is tried again every second while it is still in the
  // folder: done or rejected there, it is gone; its station dead, its claim is free (FileClaim).
  // Returns whether one was queued.
  bool RetryClaimedElsewhere() {
    const WallClock::time_point now = WallClock::now();
    if (elsewhere_.empty() || SecondsBetween(elsewhere_since_, now) < 1.0) return false;
    elsewhere_since_ = now;
    bool queued = false;
    for (const std::string& name : elsewhere_) {
      struct stat st{};
      if (::lstat((o_.dir / name).c_str(), &st) != 0) continue;
      queue_.Add(name, now);
      queued = true;
    }
    elsewhere_.clear();
    return queued;
  }

  void Process(const std::string& name, WallClock::time_point arrival) {
    const Timer timer;
    WatchFileResult r;
    r.file_name = name;
    if (name.empty() || name[0] == '.') return;  // hidden: never taken (LensMapper::Map)
    const FileClaim claim(claims_dir_, name);  // held until the file is done or moved aside
    if (!claim.Held()) {
      if (elsewhere_.empty()) elsewhere_since_ = WallClock::now();
      elsewhere_.insert(name);
      return;
    }
    struct stat st{};
    if (::lstat((o_.dir / name).c_str(), &st) != 0) return;  // gone (renamed, removed, or done
                                                              // by another station)
    if (S_ISDIR(st.st_mode)) return;
    const LensMapper::Mapping m = mapper_.Map(name, o_.dir);
    if (m.kind == LensMapper::Kind::kIgnore) return;
    if (!S_ISREG(st.st_mode)) {
      Reject(r, "not a regular file (a link, a pipe or a device is never read)");
    } else if (m.kind == LensMapper::Kind::kReject) {
      Reject(r, m.reason);
    } else if (const auto [it, fresh] = ids_.emplace(AsciiLower(m.entry.lens_id), m.entry.lens_id);
               !fresh && it->second != m.entry.lens_id) {
      Reject(r, Str("lens id '", m.entry.lens_id, "' differs from the lens '", it->second,
                    "' only in case (their folders would collide on some file systems)"));
    } else {
      CheckLens(m.entry, r);
    }
    r.station_s = timer.Seconds();
    r.latency_s = std::max(0.0, SecondsBetween(arrival, WallClock::now()));
    // After the row (latency_s ends there) and before the lens's line: when the line is out, the
    // summaries and the index show the lens, and a stop after it finds the next lens to finish.
    if (!r.lens.lens_id.empty() && r.lens.status != LensStatus::kNotRun) KeepBatchOutputs(r.lens);
    if (on_file_) on_file_(r);
  }

  const WatchOptions& o_;
  const LensMapper& mapper_;
  const std::function<void(const WatchFileResult&)>& on_file_;
  History history_;
  DesignCache designs_;
  std::unique_ptr<render::RenderSession> gfx_;
  const LensCheckRules rules_;
  std::map<std::string, std::string> ids_;
  ArrivalQueue queue_;
  WatchResult w_;
  BatchResult batch_;                          // the lenses seen, for the summaries and index
  std::map<std::string, size_t> batch_index_;  // lens id -> its place in batch_.lenses
  BatchOptions batch_options_;
  WallClock::time_point start_ = WallClock::now();
  const fs::path claims_dir_ = o_.dir / ".lensqc-claims";  // FileClaim
  std::set<std::string> elsewhere_;  // files claimed by another station, tried again
  WallClock::time_point elsewhere_since_{};
  alignas(struct inotify_event) char buffer_[64 * 1024];
};

}  // namespace

WatchResult RunWatch(const WatchOptions& options,
                     const std::function<void(const WatchFileResult&)>& on_file) {
  options.Validate();
  const LensMapper mapper(options.manifest, options.designs);
  std::error_code ec;
  if (!fs::is_directory(options.dir, ec))
    throw IoError(Str(options.dir.string(), ": not a folder"));
  const fs::path db_path =
      options.db_path.empty() ? options.out_dir / "history.sqlite" : options.db_path;
  RefuseOverlaps(options, mapper, db_path);
  EnsureDirectory(options.out_dir);
  EnsureDirectory(options.out_dir / "lenses");
  Station station(options, mapper, db_path, on_file);
  return station.Run();
}

}  // namespace lensqc::qc
