// Automatic initial guess of design_from_measurement for a lens: no manual pre-alignment (the paper
// needed one; it names automating it as future work).
//
// 1. A lens frame for the measured points and for the design (sampled within its face): origin at
//    the vertex of a fitted paraboloid h = a + b u + c v + d (u^2 + v^2), axes from the principal
//    axes of the point set, the smallest-variance axis being the optical axis. The measured axis is
//    oriented so that its paraboloid curvature d has the sign of the design's (the design is
//    measured from +z); nearly plane surfaces, whose sign says nothing, are tried both ways.
// 2. A scan over the rotation about the optical axis (coarse steps, then finer around the best),
//    each candidate scored by the RMS foot-point distance of a few points (the scan points).
// 3. The best few distinct candidates are refined with a few exact Gauss-Newton steps on a larger
//    subsample of the points (the scan points are a part of it) and judged by its RMS; the lowest
//    wins and alone takes the rest of its steps (a candidate far from its minimum walks there in
//    capped steps: eight for pal's 20 degrees off, three for the one that wins).
// A cost that does not change over the scan marks a rotationally symmetric design.
#pragma once

#include <string>
#include <vector>

#include "core/exact_surface.h"
#include "core/rigid3.h"

namespace lensqc::registration {

struct InitialGuessOptions {
  int coarse_angle_steps = 36;  // rotations about the optical axis in the coarse scan (360 deg)
  double fine_angle_range_deg = 10.0;  // the fine scan covers +- this around the best coarse angle
  double fine_angle_step_deg = 1.0;    // fine scan step, deg
  int subsample_points = 200;  // points used for refining and judging the picked candidates
  int scan_points = 64;  // of those, points each scan candidate is scored on (at most all of them)
  int refine_candidates = 3;           // distinct best candidates refined by Gauss-Newton
  int refine_iterations = 8;           // Gauss-Newton steps of the winning candidate, at most
  int race_iterations = 3;  // steps every picked candidate takes before the cheapest goes on alone
  double min_candidate_separation_deg = 15.0;  // refined candidates differ at least this much
  double symmetry_tolerance_um = 0.5;  // coarse-scan cost range below this: rotationally symmetric
  double plane_sag_mm = 0.02;  // paraboloid sag over the aperture below this: try both sides
  int design_samples_per_axis =
      61;           // design sampled on this grid over its domain (inside the face)
  int threads = 0;  // foot-point threads; 0 = hardware concurrency

  // Throws InvalidInputError naming the field.
  void Validate() const;
};

// One scored candidate of the scan.
struct InitialGuessCandidate {
  double angle_deg = 0.0;  // rotation of the measured lens frame about its optical axis
  bool flipped = false;    // the measured optical axis taken the other way round
  double cost_um = 0.0;    // RMS foot-point distance of the scan points (inf if they miss the face)
};

struct InitialGuessResult {
  Rigid3d design_from_measurement;  // the best candidate after its Gauss-Newton steps
  double best_cost_um = 0.0;        // its RMS foot-point distance on the subsample, um
  int candidates_tried = 0;         // scan candidates scored
  int candidates_refined = 0;       // of those, refined by Gauss-Newton
  std::vector<InitialGuessCandidate> candidates;  // every scan candidate, in scan order
  bool rotationally_symmetric = false;            // the scan cost was flat over the angle
  double angle_cost_range_um = 0.0;      // max - min cost of the coarse scan (one orientation)
  double best_angle_deg = 0.0;           // angle of the winning candidate before refinement
  bool orientation_ambiguous = false;    // both orientations were tried (nearly plane surface)
  Vec3 measured_axis = Vec3::UnitZ();    // optical axis found in the measurement frame (unit)
  Vec3 measured_apex_mm = Vec3::Zero();  // paraboloid vertex in the measurement frame
  Vec3 design_apex_mm = Vec3::Zero();    // paraboloid vertex of the design samples (design frame)
  std::string message;                   // summary in words
  double seconds = 0.0;
};

// Throws InvalidInputError for invalid options or fewer than 10 points; SolverError if the design
// has no samples inside its face.
InitialGuessResult GuessLensPose(const ExactSurface& design,
                                 const std::vector<Vec3>& points_in_measurement,
                                 const InitialGuessOptions& options);

}  // namespace lensqc::registration
