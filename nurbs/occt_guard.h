// Containment of crashes inside OpenCASCADE. Its STEP and IGES readers were not written for
// hostile input: a malformed file can make them dereference a bad pointer. lensqc reads files
// from machines and people it does not control, so a crash there must become a reported error
// naming the file, not take the process (and a whole batch) down silently.
//
// Internal to lensqc_nurbs (no OpenCASCADE type here); tested in tests/nurbs/occt_guard_test.cc.
#pragma once
#include <functional>
#include <string>

namespace lensqc::nurbs::internal {

// Runs `work` with OpenCASCADE's signal conversion switched on (OSD::SetSignal, OCC_CATCH_SIGNALS;
// Debian's OCCT is built with OCC_CONVERT_SIGNALS): a SIGSEGV, SIGBUS, SIGILL or SIGFPE raised
// inside it is turned into an InvalidInputError "<where>: OpenCASCADE crashed reading it (...)".
// Standard_Failure exceptions become InvalidInputError "<where>: OpenCASCADE failed reading it: ..."
// too; lensqc exceptions pass through unchanged. The process's own signal actions and
// floating-point environment are saved before and restored after, so code outside keeps its
// handlers (a crash elsewhere still crashes loudly). Only the crash signals are taken over, and
// only for the calling thread: another thread that crashes meanwhile gets the process's own
// action, as if no read were running. One call at a time (serialised here).
//
// After a contained crash the memory OpenCASCADE held in the crashed frames is leaked and its
// state may be inconsistent: the error says so, and a long-running batch reports that design as
// failed and goes on.
void RunContainingCrashes(const std::string& where, const std::function<void()>& work);

}  // namespace lensqc::nurbs::internal
