// TKernel in Debian is built with OCC_CONVERT_SIGNALS: a signal handler installed by
// OSD::SetSignal jumps (longjmp) to the innermost OCC_CATCH_SIGNALS point, where the signal is
// rethrown as a Standard_Failure (OSD_SIGSEGV, ...). The macro must be defined here too for
// OCC_CATCH_SIGNALS to expand to that catch point.
#ifndef OCC_CONVERT_SIGNALS
#define OCC_CONVERT_SIGNALS
#endif
#include "nurbs/occt_guard.h"

#include <csignal>
#include <cfenv>
#include <mutex>

#include <OSD.hxx>
#include <OSD_Exception.hxx>
#include <OSD_Signal.hxx>
#include <Standard_ErrorHandler.hxx>
#include <Standard_Failure.hxx>

#include "core/errors.h"
#include "core/log.h"

namespace lensqc::nurbs::internal {
namespace {

// Saves every catchable signal's action and the floating-point environment; restores them when
// destroyed. OSD::SetSignal installs handlers for SIGFPE, SIGSEGV, SIGBUS, SIGILL and also SIGINT,
// SIGHUP, SIGQUIT, SIGSYS: all of them go back to what they were.
class SavedSignals {
 public:
  SavedSignals() {
    for (int s = 1; s < kCount; ++s) saved_[s] = sigaction(s, nullptr, &actions_[s]) == 0;
    fegetenv(&fenv_);
  }
  ~SavedSignals() {
    for (int s = 1; s < kCount; ++s)
      if (saved_[s]) sigaction(s, &actions_[s], nullptr);
    fesetenv(&fenv_);
  }
  SavedSignals(const SavedSignals&) = delete;
  SavedSignals& operator=(const SavedSignals&) = delete;

 private:
  static constexpr int kCount = 32;  // the classic signals; real-time ones are not touched
  struct sigaction actions_[kCount] = {};
  bool saved_[kCount] = {};
  fenv_t fenv_{};
};

bool IsSignal(const Standard_Failure& e) {
  return e.IsKind(STANDARD_TYPE(OSD_Exception)) || e.IsKind(STANDARD_TYPE(OSD_Signal));
}

}  // namespace

void RunContainingCrashes(const std::string& where, const std::function<void()>& work) {
  static std::mutex mutex;
  std::lock_guard<std::mutex> lock(mutex);
  SavedSignals saved;
  // Without floating-point traps: OCCT computes with inf and NaN on purpose in places.
  OSD::SetSignal(OSD_SignalMode_Set, Standard_False);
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

}  // namespace lensqc::nurbs::internal
