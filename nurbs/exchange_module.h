// The STEP and IGES translators as a module of their own (liblensqc_exchange.so), loaded by
// dlopen on the first design read from (or written to) a STEP or IGES file rather than linked:
// OpenCASCADE's translator libraries (TKSTEP, TKSTEPBase, TKSTEPAttr, TKSTEP209, TKIGES,
// TKXSBase and what they need) took 25 ms of every lensqc process's start to load and relocate,
// while a station's checks read their designs from the design cache (nurbs/design_io.cc) and
// never translate. Internal to lensqc_nurbs (OpenCASCADE types): the module and the loader are
// built from one tree, and the loader refuses a module of another layout (kExchangeAbi, sizes)
// or another lensqc version.
//
// Nothing of lensqc's own libraries is in the module (their static state and exception types
// would be a second copy): it reports in plain fields, and OpenCASCADE's own exceptions
// (Standard_Failure, from the one shared TKernel) reach the caller as they are.
#pragma once

#include <TopoDS_Shape.hxx>

#include <cstddef>
#include <string>

namespace lensqc::nurbs::internal {

constexpr int kExchangeAbi = 1;

// What a read found; the caller turns it into lensqc's errors and warnings.
struct ExchangeRead {
  std::string refused_setting;   // a translator setting OpenCASCADE refused ("" if none)
  bool readable = false;         // the file parsed into a model with entities
  std::string read_failures;     // failed entities of an unreadable file ("" if none known)
  int entities = 0;              // of the model
  std::string declared_unit;     // the file's length unit, "unknown" if it declares none
  std::string load_failures;     // entities that failed to load ("" if none)
  std::string transfer_failures; // entities that failed to transfer ("" if none)
  TopoDS_Shape shape;            // the transferred roots, null if none
};

struct ExchangeApi {
  int abi = kExchangeAbi;
  size_t api_size = sizeof(ExchangeApi);
  size_t read_size = sizeof(ExchangeRead);
  const char* version = nullptr;  // the module's LENSQC_VERSION
  // Reads `path` (STEP if `step`, else IGES) into `out`, lengths in millimetres.
  void (*read)(const char* path, bool step, ExchangeRead* out) = nullptr;
  // Writes `face` to `path` (STEP if `step`, else IGES) in millimetres; false if OpenCASCADE
  // could not.
  bool (*write)(const TopoDS_Shape& face, const char* path, bool step) = nullptr;
};

}  // namespace lensqc::nurbs::internal

// The module's one entry point.
extern "C" const lensqc::nurbs::internal::ExchangeApi* lensqc_exchange_api();
