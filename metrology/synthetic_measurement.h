// Synthetic tactile measurements of a design with everything known: the pose of the part on the
// machine, the probe ball, noise, defects and outliers. For `lensqc make-sample` and the tests.
#pragma once

#include <cstdint>
#include <vector>

#include "core/exact_surface.h"
#include "core/point_set.h"
#include "core/rigid3.h"

namespace lensqc::metrology {

enum class ScanPattern {
  kRaster,  // lines along x, stepped in y, alternate lines reversed (meander), on a square grid
  kSpiral,  // Archimedean spiral from the apex outward, equal arc spacing and pitch
};

struct MeasurementSpec {
  ScanPattern pattern = ScanPattern::kRaster;
  double raster_step_mm = 1.0;         // grid spacing of the raster (> 0)
  double spiral_spacing_mm = 1.0;      // point spacing along and between spiral turns (> 0)
  double aperture_diameter_mm = 60.0;  // clear aperture, centred on the design's (x, y) = 0
  double probe_radius_mm = 1.0;        // ball centre = surface point + R * normal (>= 0)
  double noise_sigma_um = 0.0;         // Gaussian noise along the normal (>= 0)
  Rigid3d measurement_from_design;     // pose of the part on the machine (the truth)
  // Local Gaussian bump along the normal: amplitude * exp(-|xy - centre|^2 / (2 sigma^2)).
  double bump_amplitude_um = 0.0;      // 0: no bump
  Vec2 bump_centre_mm = Vec2::Zero();  // design x, y
  double bump_sigma_mm = 3.0;          // (> 0 when a bump is requested)
  // Astigmatic error along the normal: a * r^2 / r_max^2 * cos(2 (theta - axis)), r_max = D/2.
  double astig_amplitude_um = 0.0;     // 0: none
  double astig_axis_deg = 0.0;         // TABO-like angle from +x, counter-clockwise from +z
  int outlier_count = 0;               // gross outliers, at distinct random points (>= 0)
  double outlier_magnitude_um = 50.0;  // their offset along the normal, random sign (> 0)
  uint64_t seed = 1;                   // std::mt19937_64 seed for noise and outliers
  void Validate() const;               // throws InvalidInputError naming the field
};

struct SyntheticMeasurement {
  PointSet centres;                 // probe ball centres, measurement (machine) frame, mm
  Rigid3d design_from_measurement;  // the true pose: inverse of spec.measurement_from_design
  std::vector<Vec2> design_uv;      // parameter of each point's exact design point
  std::vector<Vec3>
      design_points;  // exact design surface point under each probe point, design frame
  std::vector<Vec3> design_normals;       // unit design normal there (measured side), design frame
  std::vector<double> defect_um;          // bump + astigmatism along the normal
  std::vector<double> noise_um;           // the Gaussian noise drawn
  std::vector<double> true_deviation_um;  // everything along the normal: defect + noise + outlier
  std::vector<uint8_t> is_outlier;        // 1 where a gross outlier was added
  size_t skipped_outside_design = 0;      // pattern positions where the design has no surface
  MeasurementSpec spec;                   // the spec it was generated from
};

// Samples the pattern's (x, y) positions inside the aperture on the design (the surface point with
// those design x, y, found by Newton's method on S(u, v).xy seeded from the previous point or a
// projection), offsets it along the normal by the defect, noise and outliers plus the probe
// radius, and moves it into the measurement frame. Throws InvalidInputError for an invalid spec or
// when no pattern position lies on the design.
SyntheticMeasurement GenerateMeasurement(const ExactSurface& design, const MeasurementSpec& spec);

}  // namespace lensqc::metrology
