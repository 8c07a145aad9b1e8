// TKernel in Debian is built with OCC_CONVERT_SIGNALS: a signal handler installed by
// OSD::SetSignal jumps (longjmp) to the innermost OCC_CATCH_SIGNALS point, where the signal is
// rethrown as a Standard_Failure (OSD_SIGSEGV, ...). The macro must be defined here too for
// OCC_CATCH_SIGNALS to expand to that catch point.
#ifndef OCC_CONVERT_SIGNALS
#define OCC_CONVERT_SIGNALS
#endif
#include "nurbs/occt_guard.h"

#include <pthread.h>

#include <algorithm>
#include <cfenv>
#include <csignal>
#include <exception>
#include <iterator>
#include <mutex>
#include <vector>

#include <OSD.hxx>
#include <OSD_Exception.hxx>
#include <OSD_Signal.hxx>
#include <Standard_ErrorHandler.hxx>
#include <Standard_Failure.hxx>

#include "core/errors.h"
#include "core/log.h"

namespace lensqc::nurbs::internal {
namespace {

// An alternate signal stack for the calling thread while it lives, if the thread has none.
class AlternateStack {
 public:
  AlternateStack() {
    stack_t current{};
    if (sigaltstack(nullptr, &current) != 0 || !(current.ss_flags & SS_DISABLE)) return;
    memory_.resize(kBytes);
    stack_t mine{};
    mine.ss_sp = memory_.data();
    mine.ss_size = memory_.size();
    installed_ = sigaltstack(&mine, nullptr) == 0;
  }
  ~AlternateStack() {
    if (!installed_) return;
    stack_t off{};
    off.ss_flags = SS_DISABLE;
    sigaltstack(&off, nullptr);
  }
  AlternateStack(const AlternateStack&) = delete;
  AlternateStack& operator=(const AlternateStack&) = delete;

 private:
  static constexpr size_t kBytes = 256 * 1024;  // OCCT's handler formats and allocates its error
  std::vector<char> memory_;
  bool installed_ = false;
};

bool IsSignal(const Standard_Failure& e) {
  return e.IsKind(STANDARD_TYPE(OSD_Exception)) || e.IsKind(STANDARD_TYPE(OSD_Signal));
}

// The crash signals are routed through Dispatch: OCCT's handler runs only for the thread inside
// RunContainingCrashes. Another thread (a batch worker rendering) that crashes meanwhile is not
// ours to contain: it gets the process's own action back, as if no read were running (OCCT's
// handler would find no catch point there and exit(1), which reads as "a lens failed").
constexpr int kCrashSignals[] = {SIGSEGV, SIGBUS, SIGILL, SIGFPE};
constexpr int kSignalSlots = 32;  // the classic signals 1..31; real-time ones are not touched
thread_local bool t_guarded = false;
struct sigaction g_occt[kSignalSlots];    // OCCT's actions (OSD::SetSignal), for the guarded thread
struct sigaction g_before[kSignalSlots];  // the process's own actions

void Dispatch(int sig, siginfo_t* info, void* context) {
  if (t_guarded) {
    const struct sigaction& a = g_occt[sig];
    if (a.sa_flags & SA_SIGINFO) {
      a.sa_sigaction(sig, info, context);
      return;
    }
    if (a.sa_handler != SIG_DFL && a.sa_handler != SIG_IGN) {
      a.sa_handler(sig);
      return;
    }
  }
  // Back to the process's own action; a fault re-runs the faulting instruction under it, a sent
  // signal is sent again.
  sigaction(sig, &g_before[sig], nullptr);
  if (info == nullptr || info->si_code <= 0) raise(sig);
}

// Installs OCCT's handlers for the crash signals only, behind Dispatch; every other signal keeps
// the process's action (OSD::SetSignal also takes SIGINT, SIGHUP, SIGQUIT, ...).
void InstallContainment() {
  for (int s = 1; s < kSignalSlots; ++s) sigaction(s, nullptr, &g_before[s]);
  OSD::SetSignal(OSD_SignalMode_Set, Standard_False);  // no FP traps: OCCT uses inf and NaN
  for (int s = 1; s < kSignalSlots; ++s) {
    const bool crash = std::find(std::begin(kCrashSignals), std::end(kCrashSignals), s) !=
                       std::end(kCrashSignals);
    if (!crash) {
      sigaction(s, &g_before[s], nullptr);
      continue;
    }
    sigaction(s, nullptr, &g_occt[s]);
    struct sigaction routed = g_occt[s];  // OCCT's mask and flags (it longjmps out of them)
    routed.sa_sigaction = Dispatch;
    routed.sa_flags |= SA_SIGINFO | SA_ONSTACK;  // a stack overflow needs the alternate stack
    sigaction(s, &routed, nullptr);
  }
}

// One read's containment: installed when made; when destroyed every signal action and the
// floating-point environment are as they were before.
class Containment {
 public:
  Containment() {
    fegetenv(&fenv_);
    InstallContainment();
  }
  ~Containment() {
    for (int s = 1; s < kSignalSlots; ++s) sigaction(s, &g_before[s], nullptr);
    fesetenv(&fenv_);
  }
  Containment(const Containment&) = delete;
  Containment& operator=(const Containment&) = delete;

 private:
  fenv_t fenv_{};
};

// The guarded call itself, on whichever thread runs it.
void RunGuarded(const std::string& where, const std::function<void()>& work) {
  // A stack overflow raises SIGSEGV with no stack left to run a handler on: the thread gets an
  // alternate signal stack unless it has one (ASan and libFuzzer install their own).
  AlternateStack alternate;
  struct Guarded {  // this thread only, also when work() throws
    Guarded() { t_guarded = true; }
    ~Guarded() { t_guarded = false; }
  } guarded;
  try {
    OCC_CATCH_SIGNALS
    work();
  } catch (const Standard_Failure& e) {
    const char* message = e.GetMessageString();
    const std::string what = message && *message ? message : e.DynamicType()->Name();
    if (IsSignal(e))
      throw InvalidInputError(where + ": OpenCASCADE crashed reading it (" + what +
                              "); the crash was contained, the file is not usable");
    throw InvalidInputError(where + ": OpenCASCADE failed reading it: " + what);
  }
}

// OCCT's STEP reader and shape transfer recurse over nesting and entity references; a thread's
// default 8 MB stack overflows at some 10^5 levels, and recovering from an overflow in a signal
// handler is unreliable (it can strike inside malloc, whose lock the handler then needs). The read
// runs on its own thread with a 1 GiB stack instead: address space only, pages are committed as
// they are touched.
constexpr size_t kReaderStackBytes = size_t(1) << 30;

struct ReaderCall {
  const std::string* where;
  const std::function<void()>* work;
  std::exception_ptr error;
};

void* ReaderThread(void* arg) {
  ReaderCall* call = static_cast<ReaderCall*>(arg);
  try {
    RunGuarded(*call->where, *call->work);
  } catch (...) {
    call->error = std::current_exception();
  }
  return nullptr;
}

}  // namespace

void RunContainingCrashes(const std::string& where, const std::function<void()>& work) {
  static std::mutex mutex;
  std::lock_guard<std::mutex> lock(mutex);
  Containment containment;
  ReaderCall call{&where, &work, nullptr};
  pthread_attr_t attr;
  pthread_t thread;
  bool started = pthread_attr_init(&attr) == 0;
  started = started && pthread_attr_setstacksize(&attr, kReaderStackBytes) == 0 &&
            pthread_create(&thread, &attr, ReaderThread, &call) == 0;
  pthread_attr_destroy(&attr);
  if (started) {
    pthread_join(thread, nullptr);
  } else {
    LogDebug("RunContainingCrashes: no large-stack thread, reading on the caller's stack");
    ReaderThread(&call);
  }
  if (call.error) std::rethrow_exception(call.error);
}

}  // namespace lensqc::nurbs::internal
