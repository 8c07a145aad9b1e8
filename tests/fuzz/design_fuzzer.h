// Shared by the STEP and IGES design harnesses: read the bytes as a design through OpenCASCADE
// (crashes inside it are contained by nurbs and come back as InvalidInputError), and when a
// surface comes out, evaluate it once at the middle of its domain with its curvature.
#pragma once
#include "fuzz_input.h"
#include "nurbs/design.h"

namespace lensqc::fuzz {

inline void ReadDesignBytes(const uint8_t* data, size_t size, const std::string& ext) {
  const auto path = WriteInput(data, size, ext);
  ExpectCleanOutcome([&] {
    nurbs::Design design = nurbs::ReadDesign(path);
    const UvBox box = design.surface->Domain();
    const Vec2 mid = box.Center();
    (void)design.surface->Evaluate(mid);
    (void)design.surface->Curvature(mid);
  });
}

}  // namespace lensqc::fuzz
