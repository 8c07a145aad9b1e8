// The STEP and the IGES translator as modules of their own (liblensqc_exchange_step.so,
// liblensqc_exchange_iges.so), each loaded by dlopen on the first design read from (or written
// to) a file of its format rather than linked: OpenCASCADE's translator libraries (TKSTEP,
// TKSTEPBase, TKSTEPAttr, TKSTEP209, TKIGES, TKXSBase and what they need) took 25 ms of every
// lensqc process's start to load and relocate, while a station's checks read their designs from
// the design cache (nurbs/design_io.cc) and never translate. One module a format, because a
// STEP design's first read loads and relocates the STEP libraries only: TKIGES with the TKBool,
// TKBO and TKPrim it needs are 25 000 of the 64 000 relocations the two formats' libraries
// make. Internal to lensqc_nurbs (OpenCASCADE types): the modules and the loader are built from
// one tree, and the loader refuses a module of another layout (kExchangeAbi, sizes), another
// lensqc version or the other format.
//
// Nothing of lensqc's own libraries is in the module (their static state and exception types
// would be a second copy): it reports in plain fields, and OpenCASCADE's own exceptions
// (Standard_Failure, from the one shared TKernel) reach the caller as they are.
#pragma once

#include <TopoDS_Shape.hxx>

#include <cstddef>
#include <string>

namespace lensqc::nurbs::internal {

constexpr int kExchangeAbi = 2;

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
  const char* format = nullptr;   // "STEP" or "IGES": the one format the module translates
  // Reads `path`, a file of the module's format, into `out`, lengths in millimetres.
  void (*read)(const char* path, ExchangeRead* out) = nullptr;
  // Writes `face` to `path` in the module's format, in millimetres; false if OpenCASCADE could
  // not.
  bool (*write)(const TopoDS_Shape& face, const char* path) = nullptr;
};

}  // namespace lensqc::nurbs::internal

// The module's one entry point.
extern "C" const lensqc::nurbs::internal::ExchangeApi* lensqc_exchange_api();
