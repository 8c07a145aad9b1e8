#include "registration/initial_guess.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <limits>

#include "core/errors.h"
#include "core/log.h"
#include "core/parallel.h"
#include "core/timer.h"
#include "registration/exact_refinement.h"

namespace lensqc::registration {
namespace {

constexpr double kDeg = M_PI / 180.0;

// A lens frame: z along the optical axis, origin at the paraboloid's vertex.
struct LensFrame {
  Rigid3d world_from_frame;
  double curvature = 0;  // d of h = a + b u + c v + d (u^2 + v^2) in the frame, 1/mm
  double radius_mm = 0;  // largest distance of a point from the axis
  double sag_mm = 0;     // |d| radius^2: how far from a plane the points are
};

// Principal axes of `points` (columns: largest, middle, smallest variance).
Mat3 PrincipalAxes(const std::vector<Vec3>& points, Vec3* centroid) {
  Vec3 c = Vec3::Zero();
  for (const Vec3& p : points) c += p;
  c /= double(points.size());
  Mat3 cov = Mat3::Zero();
  for (const Vec3& p : points) cov.noalias() += (p - c) * (p - c).transpose();
  Eigen::SelfAdjointEigenSolver<Mat3> eig(cov);
  Mat3 axes;
  axes.col(0) = eig.eigenvectors().col(2);
  axes.col(1) = eig.eigenvectors().col(1);
  axes.col(2) = eig.eigenvectors().col(0);
  *centroid = c;
  return axes;
}

// Fits the paraboloid in the frame (rotation `r`, origin `c`) and returns the lens frame with the
// same axes and the paraboloid's vertex as origin.
LensFrame FitParaboloidFrame(const std::vector<Vec3>& points, const Mat3& r, const Vec3& c) {
  Eigen::Matrix4d ata = Eigen::Matrix4d::Zero();
  Eigen::Vector4d atb = Eigen::Vector4d::Zero();
  double radius = 0;
  for (const Vec3& p : points) {
    const Vec3 l = r.transpose() * (p - c);
    const double s = l.x() * l.x() + l.y() * l.y();
    const Eigen::Vector4d row(1, l.x(), l.y(), s);
    ata.noalias() += row * row.transpose();
    atb += row * l.z();
    radius = std::max(radius, std::sqrt(s));
  }
  const Eigen::Vector4d coef = ata.ldlt().solve(atb);
  LensFrame f;
  f.curvature = coef[3];
  f.radius_mm = radius;
  f.sag_mm = std::abs(coef[3]) * radius * radius;
  Vec3 vertex(0, 0, coef[0]);
  if (std::abs(coef[3]) * radius > 1e-9) {
    const double u0 = -coef[1] / (2 * coef[3]);
    const double v0 = -coef[2] / (2 * coef[3]);
    if (std::hypot(u0, v0) < 2 * radius)  // a vertex far outside the data is meaningless
      vertex = Vec3(u0, v0, coef[0] - (coef[1] * coef[1] + coef[2] * coef[2]) / (4 * coef[3]));
  }
  f.world_from_frame = Rigid3d(Eigen::Quaterniond(r), c + r * vertex);
  return f;
}

// Rotation by 180 deg about the frame's x axis: the optical axis the other way round.
Mat3 Flipped(const Mat3& r) {
  Mat3 out = r;
  out.col(1) = -r.col(1);
  out.col(2) = -r.col(2);
  return out;
}

// Right-handed axes with column 2 as the optical axis.
Mat3 RightHanded(Mat3 r) {
  r.col(1) = r.col(2).cross(r.col(0));
  return r;
}

struct Scorer {
  const ExactSurface* design;
  const std::vector<Vec3>* subsample;
  int threads;
  double Score(const Rigid3d& design_from_measurement) const {
    const size_t n = subsample->size();
    std::vector<Vec3> q(n);
    for (size_t i = 0; i < n; ++i) q[i] = design_from_measurement * (*subsample)[i];
    const std::vector<FootPoint> feet =
        ProjectSeeded(*design, q, std::vector<Vec2>(n), std::vector<char>(n, 0), threads);
    double sq = 0;
    int inside = 0;
    for (const FootPoint& f : feet)
      if (f.converged && f.inside) {
        sq += f.signed_distance_mm * f.signed_distance_mm;
        ++inside;
      }
    if (inside < 6) return std::numeric_limits<double>::infinity();
    const double fraction = double(inside) / double(n);
    return std::sqrt(sq / inside) * 1e3 / fraction;
  }
};

}  // namespace

void InitialGuessOptions::Validate() const {
  auto fail = [](const char* name, double v, const char* rule) {
    throw InvalidInputError(Str("InitialGuessOptions.", name, " must be ", rule, " (got ", v, ")"));
  };
  if (coarse_angle_steps < 1) fail("coarse_angle_steps", coarse_angle_steps, ">= 1");
  if (!(fine_angle_range_deg >= 0) || !std::isfinite(fine_angle_range_deg))
    fail("fine_angle_range_deg", fine_angle_range_deg, ">= 0");
  if (!(fine_angle_step_deg > 0) || !std::isfinite(fine_angle_step_deg))
    fail("fine_angle_step_deg", fine_angle_step_deg, "positive");
  if (subsample_points < 10) fail("subsample_points", subsample_points, ">= 10");
  if (scan_points < 10) fail("scan_points", scan_points, ">= 10");
  if (refine_candidates < 1) fail("refine_candidates", refine_candidates, ">= 1");
  if (refine_iterations < 0) fail("refine_iterations", refine_iterations, ">= 0");
  if (race_iterations < 1) fail("race_iterations", race_iterations, ">= 1");
  if (!(min_candidate_separation_deg >= 0))
    fail("min_candidate_separation_deg", min_candidate_separation_deg, ">= 0");
  if (!(symmetry_tolerance_um > 0))
    fail("symmetry_tolerance_um", symmetry_tolerance_um, "positive");
  if (!(plane_sag_mm >= 0)) fail("plane_sag_mm", plane_sag_mm, ">= 0");
  if (design_samples_per_axis < 5) fail("design_samples_per_axis", design_samples_per_axis, ">= 5");
  if (threads < 0) fail("threads", threads, ">= 0");
}

namespace {

void RequireGuessable(const std::vector<Vec3>& points) {
  if (points.size() < 10)
    throw InvalidInputError(
        Str("GuessLensPose: need at least 10 points (got ", points.size(), ")"));
  for (size_t i = 0; i < points.size(); ++i)
    if (!points[i].allFinite())
      throw InvalidInputError(Str("GuessLensPose: point ", i, " is not finite"));
}

// Design samples on a uv grid, those within the face.
std::vector<Vec3> DesignSamples(const ExactSurface& design, int per_axis) {
  std::vector<Vec3> samples;
  const UvBox dom = design.Domain();
  for (int j = 0; j < per_axis; ++j)
    for (int i = 0; i < per_axis; ++i) {
      const Vec2 uv = dom.min + Vec2((dom.max.x() - dom.min.x()) * i / (per_axis - 1),
                                     (dom.max.y() - dom.min.y()) * j / (per_axis - 1));
      if (design.Contains(uv)) samples.push_back(design.Evaluate(uv).position);
    }
  if (samples.size() < 10)
    throw SolverError(Str("GuessLensPose: only ", samples.size(),
                          " design samples inside the face of ", design.Describe()));
  return samples;
}

// The design's lens frame (the design is measured from +z), fitted to the samples within the
// measured radius around the vertex so that both fits see the same region of the lens.
LensFrame DesignFrame(const std::vector<Vec3>& samples, double measured_radius_mm) {
  auto fit = [](const std::vector<Vec3>& points) {
    Vec3 centroid;
    Mat3 axes = RightHanded(PrincipalAxes(points, &centroid));
    if (axes.col(2).z() < 0) axes = Flipped(axes);
    return FitParaboloidFrame(points, axes, centroid);
  };
  const LensFrame whole = fit(samples);
  std::vector<Vec3> near;
  const Rigid3d frame_from_design = whole.world_from_frame.Inverse();
  for (const Vec3& s : samples) {
    const Vec3 l = frame_from_design * s;
    if (std::hypot(l.x(), l.y()) <= measured_radius_mm) near.push_back(s);
  }
  return near.size() >= 10 ? fit(near) : whole;
}

// Candidate poses: the measured frame (or its flipped twin) spun about the axis by an angle and
// laid onto the design frame; each scored candidate is recorded in the result. The scan's many
// candidates are scored on a few points (`scorer`: the scan points), the few picked ones refined
// and judged on the whole subsample (`judge`).
struct CandidatePoses {
  const LensFrame& designed;
  const LensFrame& measured;
  const LensFrame& measured_flipped;
  const Scorer& scorer;
  const Scorer& judge;

  Rigid3d Pose(double angle_deg, bool flipped) const {
    const LensFrame& m = flipped ? measured_flipped : measured;
    const Rigid3d spin = Rigid3d::FromAxisAngle(Vec3::UnitZ(), angle_deg * kDeg, Vec3::Zero());
    return designed.world_from_frame * spin * m.world_from_frame.Inverse();
  }
  // Scores the candidates and appends them to the result's list in their order. Each candidate
  // is scored on one thread (its subsample is too small to split), several in parallel.
  void ScoreAll(std::vector<InitialGuessCandidate> candidates, int threads,
                InitialGuessResult& result) const {
    ParallelFor(candidates.size(), [&](size_t begin, size_t end) {
      for (size_t i = begin; i < end; ++i)
        candidates[i].cost_um = scorer.Score(Pose(candidates[i].angle_deg, candidates[i].flipped));
    }, {.max_threads = static_cast<size_t>(threads), .min_items_per_thread = 1});
    result.candidates.insert(result.candidates.end(), candidates.begin(), candidates.end());
  }
};

bool ByCost(const InitialGuessCandidate& a, const InitialGuessCandidate& b) {
  return a.cost_um < b.cost_um;
}

// The coarse scan of rotation about the axis (both orientations when ambiguous), which also
// decides whether the design is rotationally symmetric, then the fine scan around the best.
void ScanAngles(const CandidatePoses& poses, const InitialGuessOptions& options,
                InitialGuessResult& result) {
  std::vector<bool> orientations = {false};
  if (result.orientation_ambiguous) orientations.push_back(true);
  std::vector<InitialGuessCandidate> coarse;
  for (bool flipped : orientations)
    for (int k = 0; k < options.coarse_angle_steps; ++k)
      coarse.push_back({360.0 * k / options.coarse_angle_steps, flipped, 0.0});
  poses.ScoreAll(coarse, options.threads, result);
  double min_primary = std::numeric_limits<double>::infinity(), max_primary = 0;
  for (const InitialGuessCandidate& c : result.candidates)
    if (!c.flipped) {
      min_primary = std::min(min_primary, c.cost_um);
      max_primary = std::max(max_primary, c.cost_um);
    }
  result.angle_cost_range_um = max_primary - min_primary;
  result.rotationally_symmetric = std::isfinite(result.angle_cost_range_um) &&
                                  result.angle_cost_range_um < options.symmetry_tolerance_um;
  if (!result.rotationally_symmetric && options.fine_angle_range_deg > 0) {
    const InitialGuessCandidate best =
        *std::min_element(result.candidates.begin(), result.candidates.end(), ByCost);
    const int m = int(std::floor(options.fine_angle_range_deg / options.fine_angle_step_deg));
    std::vector<InitialGuessCandidate> fine;
    for (int k = -m; k <= m; ++k)
      if (k != 0)
        fine.push_back({best.angle_deg + k * options.fine_angle_step_deg, best.flipped, 0.0});
    poses.ScoreAll(fine, options.threads, result);
  }
  result.candidates_tried = int(result.candidates.size());
}

// The distinct best candidates (one for a rotationally symmetric design).
std::vector<InitialGuessCandidate> DistinctBest(const InitialGuessResult& result,
                                                const InitialGuessOptions& options) {
  std::vector<InitialGuessCandidate> sorted = result.candidates;
  std::sort(sorted.begin(), sorted.end(), ByCost);
  std::vector<InitialGuessCandidate> picked;
  const int wanted = result.rotationally_symmetric ? 1 : options.refine_candidates;
  for (const InitialGuessCandidate& c : sorted) {
    if (int(picked.size()) >= wanted || !std::isfinite(c.cost_um)) break;
    bool distinct = true;
    for (const InitialGuessCandidate& p : picked) {
      double diff = std::fmod(std::abs(c.angle_deg - p.angle_deg), 360.0);
      diff = std::min(diff, 360.0 - diff);
      distinct =
          distinct && (p.flipped != c.flipped || diff >= options.min_candidate_separation_deg);
    }
    if (distinct) picked.push_back(c);
  }
  return picked;
}

// Each picked candidate refined by race_iterations Gauss-Newton steps on the subsample and judged
// on it; the cheapest wins and, unless it has converged, takes the rest of refine_iterations
// alone.
void RefinePicked(const ExactSurface& design, const std::vector<Vec3>& sub,
                  const std::vector<InitialGuessCandidate>& picked, const CandidatePoses& poses,
                  const InitialGuessOptions& options, InitialGuessResult& result) {
  ExactRefinementOptions refine;
  refine.max_iterations = std::min(options.refine_iterations, options.race_iterations);
  refine.threads = options.threads;
  // The candidates are refined in parallel, then compared in their order (the same winner on
  // any number of threads).
  std::vector<Rigid3d> pose(picked.size());
  std::vector<double> cost(picked.size());
  std::vector<char> converged(picked.size(), 0);
  ParallelFor(picked.size(), [&](size_t begin, size_t end) {
    for (size_t i = begin; i < end; ++i) {
      pose[i] = poses.Pose(picked[i].angle_deg, picked[i].flipped);
      if (refine.max_iterations > 0) {
        const ExactRefinementResult r = RefineExact(design, sub, pose[i], refine);
        if (r.points_used >= 6) {
          pose[i] = r.design_from_measurement;
          converged[i] = r.converged;
        }
      }
      cost[i] = poses.judge.Score(pose[i]);
    }
  }, {.max_threads = static_cast<size_t>(options.threads), .min_items_per_thread = 1});
  result.best_cost_um = std::numeric_limits<double>::infinity();
  size_t best = 0;
  for (size_t i = 0; i < picked.size(); ++i) {
    const InitialGuessCandidate& c = picked[i];
    ++result.candidates_refined;
    LogDebug("initial guess candidate ", c.angle_deg, " deg", c.flipped ? " (flipped)" : "", ": ",
             c.cost_um, " um -> ", cost[i], " um");
    if (cost[i] < result.best_cost_um) {
      result.best_cost_um = cost[i];
      result.design_from_measurement = pose[i];
      result.best_angle_deg = c.angle_deg;
      best = i;
    }
  }
  const int rest = options.refine_iterations - refine.max_iterations;
  if (rest <= 0 || converged[best] || !std::isfinite(result.best_cost_um)) return;
  refine.max_iterations = rest;
  const ExactRefinementResult r = RefineExact(design, sub, pose[best], refine);
  if (r.points_used < 6) return;
  const double further = poses.judge.Score(r.design_from_measurement);
  LogDebug("initial guess winner at ", result.best_angle_deg, " deg, ", rest, " more steps: ",
           result.best_cost_um, " um -> ", further, " um");
  if (further < result.best_cost_um) {
    result.best_cost_um = further;
    result.design_from_measurement = r.design_from_measurement;
  }
}

}  // namespace

InitialGuessResult GuessLensPose(const ExactSurface& design,
                                 const std::vector<Vec3>& points_in_measurement,
                                 const InitialGuessOptions& options) {
  options.Validate();
  RequireGuessable(points_in_measurement);
  Timer timer;
  InitialGuessResult result;

  // Measured lens frame (orientation of its axis decided below) and the design's.
  Vec3 m_centroid;
  const Mat3 m_axes = RightHanded(PrincipalAxes(points_in_measurement, &m_centroid));
  LensFrame measured = FitParaboloidFrame(points_in_measurement, m_axes, m_centroid);
  const LensFrame designed =
      DesignFrame(DesignSamples(design, options.design_samples_per_axis), measured.radius_mm);

  // Orient the measured axis so that its curvature has the design's sign.
  LensFrame measured_flipped =
      FitParaboloidFrame(points_in_measurement, Flipped(m_axes), m_centroid);
  if ((measured.curvature > 0) != (designed.curvature > 0)) std::swap(measured, measured_flipped);
  result.orientation_ambiguous =
      measured.sag_mm < options.plane_sag_mm || designed.sag_mm < options.plane_sag_mm;
  result.measured_axis = measured.world_from_frame.rotation * Vec3::UnitZ();
  result.measured_apex_mm = measured.world_from_frame.translation;
  result.design_apex_mm = designed.world_from_frame.translation;

  // The subsample: every k-th point; the scan points: every k-th of those. The scan's ranking
  // needs only the big differences between wrong and right angles (tens of micrometres on a
  // freeform lens), which a few points show as well as many, at a third of the projections.
  const auto every = [](const std::vector<Vec3>& from, int wanted) {
    std::vector<Vec3> out;
    const size_t stride = std::max<size_t>(1, from.size() / size_t(wanted));
    for (size_t i = 0; i < from.size(); i += stride) out.push_back(from[i]);
    return out;
  };
  const std::vector<Vec3> sub = every(points_in_measurement, options.subsample_points);
  const std::vector<Vec3> scan = every(sub, options.scan_points);
  const Scorer scorer{&design, &scan, options.threads};
  const Scorer judge{&design, &sub, options.threads};
  const CandidatePoses poses{designed, measured, measured_flipped, scorer, judge};


  ScanAngles(poses, options, result);
  const std::vector<InitialGuessCandidate> picked = DistinctBest(result, options);
  if (picked.empty()) {
    result.design_from_measurement = poses.Pose(0.0, false);
    result.best_cost_um = std::numeric_limits<double>::infinity();
    result.message = "no candidate pose put the points onto the design's face";
    result.seconds = timer.Seconds();
    return result;
  }
  RefinePicked(design, sub, picked, poses, options, result);
  result.message =
      Str(result.candidates_tried, " candidates scored, ", result.candidates_refined,
          " refined; best ", result.best_cost_um, " um RMS at ", result.best_angle_deg, " deg",
          result.rotationally_symmetric ? "; design rotationally symmetric" : "");
  result.seconds = timer.Seconds();
  LogDebug("initial guess: ", result.message);
  return result;
}

}  // namespace lensqc::registration
