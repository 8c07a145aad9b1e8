#include "registration/exact_refinement.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <iterator>
#include <limits>
#include <sstream>

#include "core/errors.h"
#include "core/log.h"
#include "core/parallel.h"
#include "core/statistics.h"
#include "core/timer.h"

namespace lensqc::registration {
namespace {

double RobustWeight(RobustKernel kernel, double r, double scale, const ExactRefinementOptions& o) {
  const double a = std::abs(r);
  switch (kernel) {
    case RobustKernel::kNone:
      return 1.0;
    case RobustKernel::kHuber: {
      const double k = o.huber_k_sigmas * scale;
      return a <= k ? 1.0 : k / a;
    }
    case RobustKernel::kTukey: {
      const double c = o.tukey_c_sigmas * scale;
      if (a >= c) return 0.0;
      const double u = 1.0 - (r / c) * (r / c);
      return u * u;
    }
  }
  return 1.0;
}

std::string Fmt(const Vec3& v, int precision) {
  std::ostringstream out;
  out.setf(std::ios::fixed);
  out.precision(precision);
  out << "(" << v.x() << ", " << v.y() << ", " << v.z() << ")";
  return out.str();
}

UndeterminedDirection DescribeDirection(const Vec6& v_scaled, double length_mm, double rel) {
  UndeterminedDirection d;
  d.direction_scaled = v_scaled;
  d.relative_eigenvalue = rel;
  const Vec3 omega = v_scaled.head<3>() / length_mm;  // rad per unit of the direction
  const Vec3 t = v_scaled.tail<3>();                  // mm per unit
  // A rotation's share of the motion of a point at distance L is |omega| L = |v.head|.
  if (v_scaled.head<3>().norm() < 1e-6) {
    d.is_rotation = false;
    d.axis_direction = t.normalized();
    d.description = Str("translation along ", Fmt(d.axis_direction, 4));
    return d;
  }
  // delta x = omega x (x - c) + pitch * omega: t = c x omega + pitch * omega, c perpendicular to
  // omega; so c = (omega x t) / |omega|^2 and pitch = omega . t / |omega|^2.
  const double w2 = omega.squaredNorm();
  d.axis_direction = omega / std::sqrt(w2);
  d.axis_point_mm = omega.cross(t) / w2;
  d.pitch_mm_per_rad = omega.dot(t) / w2;
  d.description = Str("rotation about an axis through ", Fmt(d.axis_point_mm, 3), " mm, direction ",
                      Fmt(d.axis_direction, 4));
  if (std::abs(d.pitch_mm_per_rad) > 1e-6)
    d.description += Str(", with ", d.pitch_mm_per_rad, " mm/rad translation along it");
  return d;
}

// The undetermined directions in words. An eigen-basis of a null space of dimension > 1 is
// arbitrary; for three independent rotations (a sphere) the basis is changed to the rotations about
// axes parallel to x, y and z, and axes that share a point (the sphere's centre) report that point.
std::vector<UndeterminedDirection> DescribeNullSpace(std::vector<Vec6> basis,
                                                     const Mat6& h,
                                                     double lambda_max,
                                                     double length_mm) {
  if (basis.size() == 3) {
    Eigen::Matrix<double, 6, 3> n;
    for (int k = 0; k < 3; ++k) n.col(k) = basis[k];
    const Mat3 a = n.topRows<3>();
    if (std::abs(a.determinant()) > 1e-6) {
      const Eigen::Matrix<double, 6, 3> aligned = n * a.inverse();
      for (int k = 0; k < 3; ++k) basis[k] = aligned.col(k).normalized();
    }
  }
  std::vector<UndeterminedDirection> out;
  for (const Vec6& v : basis)
    out.push_back(DescribeDirection(v, length_mm, v.dot(h * v) / lambda_max));
  bool all_rotations = out.size() >= 2;
  for (const UndeterminedDirection& d : out)
    all_rotations = all_rotations && d.is_rotation && std::abs(d.pitch_mm_per_rad) < 1e-6;
  if (!all_rotations) return out;
  // Least-squares common point of the axes: sum (I - d d^T) (c - p) = 0.
  Mat3 m = Mat3::Zero();
  Vec3 b = Vec3::Zero();
  for (const UndeterminedDirection& d : out) {
    const Mat3 p = Mat3::Identity() - d.axis_direction * d.axis_direction.transpose();
    m += p;
    b += p * d.axis_point_mm;
  }
  const Vec3 c = m.ldlt().solve(b);
  bool common = c.allFinite();
  for (const UndeterminedDirection& d : out) {
    const Vec3 off = c - d.axis_point_mm;
    common =
        common && (off - off.dot(d.axis_direction) * d.axis_direction).norm() < 1e-6 * length_mm;
  }
  if (!common) return out;
  for (UndeterminedDirection& d : out) {
    d.axis_point_mm = c;
    d.description = Str("rotation about an axis through ", Fmt(c, 3), " mm, direction ",
                        Fmt(d.axis_direction, 4), " (all undetermined axes meet there)");
  }
  return out;
}

// Everything one Gauss-Newton iteration needs at a pose.
struct Linearisation {
  Mat6 h = Mat6::Zero();  // scaled normal matrix
  Vec6 g = Vec6::Zero();  // scaled gradient J^T W r
  double weighted_sq = 0, weight_sum = 0;
  double rms_um = 0, max_abs_um = 0, scale_um = 0;
  // Over every valid point, whatever its weight; +inf where none is valid (as RMS figures of no
  // point are reported: null, not a perfect 0).
  double rms_unweighted_um = std::numeric_limits<double>::infinity();
  int used = 0, outside = 0, not_converged = 0, zero_weight = 0;
};

// The per-iteration linearisation at a pose, with the foot-point seeds carried between
// iterations (each starts from the previous iteration's foot points).
class Lineariser {
 public:
  Lineariser(const ExactSurface& design, const std::vector<Vec3>& points, double length_mm,
             const ExactRefinementOptions& options, const std::vector<Vec2>* seeds_uv)
      : design_(design), points_(points), length_(length_mm), options_(options),
        seeds_(points.size(), Vec2::Zero()), have_seed_(points.size(), 0), queries_(points.size()),
        normals_(points.size()), distances_(points.size()), state_(points.size()),
        plane_offsets_(points.size()) {
    valid_.reserve(points.size());
    residuals_.reserve(points.size());
    if (!seeds_uv || seeds_uv->size() != points.size()) return;
    for (size_t i = 0; i < points.size(); ++i)
      if ((*seeds_uv)[i].allFinite()) seeds_[i] = (*seeds_uv)[i], have_seed_[i] = 1;
  }

  Linearisation At(const Rigid3d& pose) {
    const size_t n = points_.size();
    for (size_t i = 0; i < n; ++i) queries_[i] = pose * points_[i];
    // Each foot point leaves only what the step needs (its normal, its signed distance, whether
    // it converged inside the face), in arrays kept across iterations: 33 bytes a point, not a
    // FootPoint's 80 (a million points' projections are held at once), and 20 more for the steps
    // on the tangent planes (OnPlanes: the plane's offset, the valid list, the residuals).
    ParallelOptions parallel;
    parallel.max_threads = options_.threads > 0 ? size_t(options_.threads) : 0;
    parallel.min_items_per_thread = 256;
    ParallelFor(n, [&](size_t begin, size_t end) {
      for (size_t i = begin; i < end; ++i) {
        const FootPoint f =
            have_seed_[i] ? design_.Project(queries_[i], &seeds_[i]) : design_.Project(queries_[i]);
        state_[i] = !f.converged ? kNotConverged : f.inside ? kInside : kOutside;
        normals_[i] = f.normal;
        distances_[i] = f.signed_distance_mm;
        if (f.converged) seeds_[i] = f.uv;
        have_seed_[i] = f.converged;  // else searched afresh next time
      }
    }, parallel);
    Linearisation lin;
    valid_.clear();
    residuals_.clear();
    for (size_t i = 0; i < n; ++i) {
      if (state_[i] == kNotConverged) {
        ++lin.not_converged;
        continue;
      }
      if (state_[i] == kOutside) {
        ++lin.outside;
        if (options_.exclude_outside_face) continue;
      }
      valid_.push_back(static_cast<uint32_t>(i));
      residuals_.push_back(distances_[i]);
      // The foot point's tangent plane: n . x = n . q - r.
      plane_offsets_[i] = normals_[i].dot(queries_[i]) - distances_[i];
    }
    outside_ = lin.outside;
    not_converged_ = lin.not_converged;
    Weigh(lin);
    return lin;
  }

  // The linearisation at `pose` with every point's residual its distance from the tangent plane
  // at its foot point of the last At(): no projection. Where the pose has moved by d from that
  // of At(), a plane residual differs from the true distance by about d^2 times the surface's
  // curvature (1 nm for 10 um on a 50 mm radius), so steps on the planes go most of the way to
  // the fit; the next At() corrects the rest.
  Linearisation OnPlanes(const Rigid3d& pose) {
    Linearisation lin;
    lin.outside = outside_;
    lin.not_converged = not_converged_;
    for (size_t k = 0; k < valid_.size(); ++k) {
      const uint32_t i = valid_[k];
      queries_[i] = pose * points_[i];
      residuals_[k] = normals_[i].dot(queries_[i]) - plane_offsets_[i];
    }
    Weigh(lin);
    return lin;
  }

 private:
  enum : uint8_t { kNotConverged, kOutside, kInside };

  // The unweighted RMS, the robust scale and the normal equations of the valid points' residuals.
  void Weigh(Linearisation& lin) const {
    if (valid_.empty()) return;
    double sq = 0;
    for (double r : residuals_) sq += r * r;
    lin.rms_unweighted_um = std::sqrt(sq / static_cast<double>(residuals_.size())) * 1e3;
    lin.scale_um = std::max(options_.min_robust_scale_um, MadSigma(residuals_) * 1e3);
    Accumulate(valid_, residuals_, lin);
  }

  // Weighted normal equations of the point-to-plane residuals.
  void Accumulate(const std::vector<uint32_t>& valid, const std::vector<double>& residuals,
                  Linearisation& lin) const {
    const double scale_mm = lin.scale_um * 1e-3;
    double sq = 0;
    for (size_t k = 0; k < valid.size(); ++k) {
      const size_t i = valid[k];
      const double r = residuals[k];
      const double w = RobustWeight(options_.robust_kernel, r, scale_mm, options_);
      if (w <= 0) {
        ++lin.zero_weight;
        continue;
      }
      const Vec3& q = queries_[i];
      const Vec3& nrm = normals_[i];
      Vec6 j;
      j.head<3>() = q.cross(nrm) / length_;
      j.tail<3>() = nrm;
      lin.h.noalias() += w * j * j.transpose();
      lin.g.noalias() += w * r * j;
      lin.weighted_sq += w * r * r;
      lin.weight_sum += w;
      sq += r * r;
      lin.max_abs_um = std::max(lin.max_abs_um, std::abs(r) * 1e3);
      ++lin.used;
    }
    lin.rms_um = lin.used > 0 ? std::sqrt(sq / lin.used) * 1e3 : 0.0;
  }

  const ExactSurface& design_;
  const std::vector<Vec3>& points_;
  double length_;
  const ExactRefinementOptions& options_;
  std::vector<Vec2> seeds_;
  std::vector<char> have_seed_;
  std::vector<Vec3> queries_;
  std::vector<Vec3> normals_;       // the last projection's, per point
  std::vector<double> distances_;  // its signed distances, mm
  std::vector<uint8_t> state_;     // kNotConverged, kOutside, kInside
  std::vector<double> plane_offsets_;  // n . foot point, per point, of the last At()
  std::vector<uint32_t> valid_;        // the points the last At() found valid
  std::vector<double> residuals_;      // their residuals (At's distances, or OnPlanes')
  int outside_ = 0, not_converged_ = 0;  // the last At()'s counts
};

Eigen::Quaterniond RotationFromVector(const Vec3& r) {
  const double angle = r.norm();
  return angle > 0 ? Eigen::Quaterniond(Eigen::AngleAxisd(angle, r / angle))
                   : Eigen::Quaterniond::Identity();
}

Vec3 RotationVector(const Eigen::Quaterniond& q) {
  const Eigen::AngleAxisd aa(q.normalized());
  return aa.angle() * aa.axis();
}

// The coordinates the Gauss-Newton steps move in. Free: the left increment (L omega, t) of the
// pose in the design frame, as always. Held: the free components theta of E = R * pose^-1 (its
// rotation vector and translation, rotations scaled by L), the held ones pinned at zero.
class PoseChart {
 public:
  PoseChart(const ExactRefinementOptions& o, double length_mm, const Rigid3d& initial)
      : hold_(o.hold), reference_(o.hold_reference), length_(length_mm), pose_(initial) {
    if (!hold_.Any()) return;
    const Rigid3d e = reference_ * initial.Inverse();
    theta_ << RotationVector(e.rotation), e.translation;
    for (int i = 0; i < 6; ++i)
      if (hold_.held[i]) theta_[i] = 0.0;
    pose_ = PoseAt(theta_);
  }

  bool Held() const { return hold_.Any(); }
  const Rigid3d& Pose() const { return pose_; }

  // Columns: the scaled design-frame increment per unit scaled chart coordinate (zero for a held
  // component), by central differences of the pose (compositions only, no foot points).
  Mat6 Basis() const {
    Mat6 m = Mat6::Zero();
    if (!Held()) return Mat6::Identity();
    const Rigid3d inverse = pose_.Inverse();
    for (int j = 0; j < 6; ++j) {
      if (hold_.held[j]) continue;
      const double h = 1e-6, unit = j < 3 ? length_ : 1.0;
      Vec6 plus = theta_, minus = theta_;
      plus[j] += h;
      minus[j] -= h;
      const Rigid3d dp = PoseAt(plus) * inverse, dm = PoseAt(minus) * inverse;
      Vec6 d;
      d << length_ * (RotationVector(dp.rotation) - RotationVector(dm.rotation)),
          dp.translation - dm.translation;
      m.col(j) = d / (2 * h) / unit;
    }
    return m;
  }

  // Takes the scaled chart step divided by `shrink`.
  void Apply(const Vec6& step_scaled, double shrink) {
    Vec3 omega = step_scaled.head<3>() / length_ / shrink;
    const Vec3 t = step_scaled.tail<3>() / shrink;
    if (!Held()) {
      pose_ = Rigid3d(RotationFromVector(omega), t) * pose_;
      return;
    }
    theta_.head<3>() += omega;
    theta_.tail<3>() += t;
    for (int i = 0; i < 6; ++i)
      if (hold_.held[i]) theta_[i] = 0.0;  // exactly, not to rounding
    pose_ = PoseAt(theta_);
  }

 private:
  Rigid3d PoseAt(const Vec6& theta) const {
    return Rigid3d(RotationFromVector(theta.head<3>()), theta.tail<3>()).Inverse() * reference_;
  }

  HeldDofs hold_;
  Rigid3d reference_;
  double length_;
  Rigid3d pose_;
  Vec6 theta_ = Vec6::Zero();
};

// The normal equations in chart coordinates. A held component gets a diagonal entry no larger
// than the largest eigenvalue (so the threshold is that of the free DOFs) and a zero gradient, so
// it never moves and is never reported as undetermined.
void ChartNormalEquations(const Linearisation& lin, const Mat6& basis, const HeldDofs& hold,
                          Mat6* h, Vec6* g) {
  if (!hold.Any()) {
    *h = lin.h;
    *g = lin.g;
    return;
  }
  *h = basis.transpose() * lin.h * basis;
  *g = basis.transpose() * lin.g;
  const double pin = std::max(h->diagonal().maxCoeff(), std::numeric_limits<double>::min());
  for (int i = 0; i < 6; ++i)
    if (hold.held[i]) (*h)(i, i) = pin;
}

// Minimum-norm Gauss-Newton step in the well-determined subspace.
Vec6 MinimumNormStep(const Eigen::SelfAdjointEigenSolver<Mat6>& eig, const Vec6& g,
                     double threshold) {
  Vec6 step = Vec6::Zero();
  for (int k = 0; k < 6; ++k)
    if (eig.eigenvalues()[k] > threshold) {
      const Vec6 v = eig.eigenvectors().col(k);
      step -= (v.dot(g) / eig.eigenvalues()[k]) * v;
    }
  return step;
}

double CharacteristicLength(const std::vector<Vec3>& points, const Rigid3d& pose,
                            const ExactRefinementOptions& options) {
  if (options.characteristic_length_mm != 0.0) return options.characteristic_length_mm;
  double sum = 0;
  for (const Vec3& p : points) sum += (pose * p).squaredNorm();
  const double length = std::sqrt(sum / double(points.size()));
  return length > 1e-6 ? length : 1.0;
}

// Eigen-structure, undetermined directions and covariance at the final pose.
void FinalUncertainty(const Linearisation& lin, const Eigen::SelfAdjointEigenSolver<Mat6>& chart,
                      const Mat6& basis, double threshold, ExactRefinementResult& result) {
  const double length = result.characteristic_length_mm;
  const Eigen::SelfAdjointEigenSolver<Mat6> full(lin.h);
  result.eigenvalues = full.eigenvalues();
  result.eigenvectors = full.eigenvectors();
  const double lmax = std::max(result.eigenvalues[5], std::numeric_limits<double>::min());
  // sigma^2 from the weighted residuals, with the determined free DOFs as the fitted parameters.
  Mat6 h_pinv = Mat6::Zero();
  int rank = -result.held.Count();  // the pinned held components are no parameters
  std::vector<Vec6> null_space;
  for (int k = 0; k < 6; ++k) {
    const Vec6 v = chart.eigenvectors().col(k);
    if (chart.eigenvalues()[k] > threshold) {
      h_pinv += v * v.transpose() / chart.eigenvalues()[k];
      ++rank;
    } else {
      null_space.push_back((basis * v).normalized());
    }
  }
  result.undetermined = DescribeNullSpace(null_space, lin.h, lmax, length);
  const double dof = std::max(1.0, double(lin.used - rank));
  const double sigma2 = lin.weighted_sq / dof;
  Mat6 unscale = Mat6::Identity();
  unscale.topLeftCorner<3, 3>() /= length;
  result.covariance = sigma2 * unscale * basis * h_pinv * basis.transpose() * unscale;
  for (int i = 0; i < 6; ++i) {
    bool involved = false;
    for (const UndeterminedDirection& d : result.undetermined)
      involved = involved || std::abs(d.direction_scaled[i]) > 1e-3;
    const double sd = std::sqrt(std::max(0.0, result.covariance(i, i)));
    result.standard_uncertainty[i] =
        involved ? std::numeric_limits<double>::infinity() : sd * (i < 3 ? 1e6 : 1e3);
  }
}

}  // namespace

const char* ToString(RobustKernel kernel) {
  switch (kernel) {
    case RobustKernel::kNone:
      return "none";
    case RobustKernel::kHuber:
      return "huber";
    case RobustKernel::kTukey:
      return "tukey";
  }
  return "?";
}

RobustKernel ParseRobustKernel(const std::string& text, const std::string& what) {
  for (RobustKernel k : {RobustKernel::kNone, RobustKernel::kHuber, RobustKernel::kTukey})
    if (text == ToString(k)) return k;
  throw InvalidInputError(
      Str(what, ": unknown robust kernel '", text, "' (expected none, huber or tukey)"));
}

namespace {
constexpr const char* kDofNames[6] = {"rx", "ry", "rz", "tx", "ty", "tz"};
}  // namespace

bool HeldDofs::Any() const { return Count() > 0; }

int HeldDofs::Count() const { return int(std::count(held.begin(), held.end(), true)); }

std::string HeldDofs::ToString() const {
  std::string out;
  for (int i = 0; i < 6; ++i)
    if (held[i]) out += (out.empty() ? "" : ",") + std::string(kDofNames[i]);
  return out;
}

HeldDofs ParseHeldDofs(const std::string& text, const std::string& what) {
  HeldDofs out;
  std::stringstream in(text);
  std::string word;
  bool any = false;
  while (std::getline(in, word, ',')) {
    const auto* name = std::find(std::begin(kDofNames), std::end(kDofNames), word);
    if (name == std::end(kDofNames))
      throw InvalidInputError(Str(what, ": unknown degree of freedom '", Excerpt(word),
                                  "' (expected a comma-separated subset of rx,ry,rz,tx,ty,tz)"));
    const size_t i = size_t(name - std::begin(kDofNames));
    if (out.held[i]) throw InvalidInputError(Str(what, ": '", word, "' is given twice"));
    out.held[i] = true;
    any = true;
  }
  if (!any || text.back() == ',')
    throw InvalidInputError(
        Str(what, ": expected a comma-separated subset of rx,ry,rz,tx,ty,tz (got '",
            Excerpt(text), "')"));
  return out;
}

void ExactRefinementOptions::Validate() const {
  auto positive = [](double v, const char* name) {
    if (!(v > 0) || !std::isfinite(v))
      throw InvalidInputError(
          Str("ExactRefinementOptions.", name, " must be positive (got ", v, ")"));
  };
  if (max_iterations < 0)
    throw InvalidInputError(
        Str("ExactRefinementOptions.max_iterations must be >= 0 (got ", max_iterations, ")"));
  positive(translation_tolerance_um, "translation_tolerance_um");
  if (plane_steps < 0)
    throw InvalidInputError(
        Str("ExactRefinementOptions.plane_steps must be >= 0 (got ", plane_steps, ")"));
  positive(rotation_tolerance_urad, "rotation_tolerance_urad");
  positive(huber_k_sigmas, "huber_k_sigmas");
  positive(tukey_c_sigmas, "tukey_c_sigmas");
  positive(min_robust_scale_um, "min_robust_scale_um");
  if (!(undetermined_relative_eigenvalue > 0 && undetermined_relative_eigenvalue < 1))
    throw InvalidInputError(
        Str("ExactRefinementOptions.undetermined_relative_eigenvalue must be in (0, 1) (got ",
            undetermined_relative_eigenvalue, ")"));
  if (!(characteristic_length_mm >= 0) || !std::isfinite(characteristic_length_mm))
    throw InvalidInputError(
        Str("ExactRefinementOptions.characteristic_length_mm must be >= 0 (got ",
            characteristic_length_mm, ")"));
  positive(max_step_rotation_rad, "max_step_rotation_rad");
  positive(max_step_translation_mm, "max_step_translation_mm");
  if (threads < 0)
    throw InvalidInputError(Str("ExactRefinementOptions.threads must be >= 0 (got ", threads, ")"));
  if (hold.Any() &&
      (!hold_reference.translation.allFinite() || !hold_reference.rotation.coeffs().allFinite()))
    throw InvalidInputError("ExactRefinementOptions.hold_reference must be finite");
}

std::vector<FootPoint> ProjectSeeded(const ExactSurface& design,
                                     const std::vector<Vec3>& queries,
                                     const std::vector<Vec2>& seeds,
                                     const std::vector<char>& have_seed,
                                     int threads) {
  std::vector<FootPoint> out(queries.size());
  // ParallelFor rethrows a projection's exception on this thread (a std::thread of its own would
  // terminate the process), with the same rule of at least 256 queries a thread.
  ParallelOptions parallel;
  parallel.max_threads = threads > 0 ? size_t(threads) : 0;
  parallel.min_items_per_thread = 256;
  ParallelFor(
      queries.size(),
      [&](size_t begin, size_t end) {
        for (size_t i = begin; i < end; ++i)
          out[i] = have_seed[i] ? design.Project(queries[i], &seeds[i]) : design.Project(queries[i]);
      },
      parallel);
  return out;
}

namespace {

// The minimum-norm Gauss-Newton step of a linearisation, in the chart's coordinates.
struct ChartStep {
  Mat6 basis = Mat6::Identity();            // the chart's basis at the pose (PoseChart::Basis)
  Eigen::SelfAdjointEigenSolver<Mat6> eig;  // of the normal matrix in chart coordinates
  double threshold = 0;                     // eigenvalues up to this are undetermined directions
  Vec6 step = Vec6::Zero();                 // chart coordinates, scaled
  Vec6 motion = Vec6::Zero();               // the design-frame increment it makes, (L omega, t)
};

void SolveChartStep(const Linearisation& lin, const PoseChart& chart,
                    const ExactRefinementOptions& options, ChartStep& s) {
  s.basis = chart.Basis();
  Mat6 h;
  Vec6 g;
  ChartNormalEquations(lin, s.basis, options.hold, &h, &g);
  s.eig.compute(h);
  s.threshold = options.undetermined_relative_eigenvalue * std::max(s.eig.eigenvalues()[5], 0.0);
  s.step = MinimumNormStep(s.eig, g, s.threshold);
  s.motion = s.basis * s.step;
}

// Whether a motion (ChartStep::motion, taken whole) moves less than the translation tolerance
// and turns less than the rotation tolerance.
bool BelowTolerances(const Vec6& motion, double length, const ExactRefinementOptions& options) {
  return motion.tail<3>().norm() * 1e3 < options.translation_tolerance_um &&
         (motion.head<3>() / length).norm() * 1e6 < options.rotation_tolerance_urad;
}

// Up to options.plane_steps Gauss-Newton steps on the tangent planes of the last projection's
// foot points (Lineariser::OnPlanes), each no longer than the one before it (the first no longer
// than the projection's own step, `last_motion`: the scaled motion's norm) and all together at
// most twice that step, until one is below the tolerances. The planes stand for the surface only
// near where they touch it: where large residuals leave a direction constrained by the surface's
// curvature alone (a toric sliding along itself under a form error), a step on them runs off and
// the contraction test stops it.
// The convergence test is never taken on the planes: the next projection's step decides it, so
// the fit is the one every step projecting would reach, at a fraction of the projections.
// Returns the steps taken.
int StepOnPlanes(Lineariser& linearise, const ExactRefinementOptions& options, double length,
                 double last_motion, PoseChart& chart) {
  ChartStep s;
  const double budget = 2 * last_motion;
  double travelled = 0;
  for (int k = 0; k < options.plane_steps; ++k) {
    const Linearisation lin = linearise.OnPlanes(chart.Pose());
    if (lin.used < 6) return k;
    SolveChartStep(lin, chart, options, s);
    travelled += s.motion.norm();
    if (!(s.motion.norm() <= last_motion) || !(travelled <= budget)) return k;
    last_motion = s.motion.norm();
    chart.Apply(s.step, 1.0);
    if (BelowTolerances(s.motion, length, options)) return k + 1;
  }
  return options.plane_steps;
}

}  // namespace

ExactRefinementResult RefineExact(const ExactSurface& design,
                                  const std::vector<Vec3>& points_in_measurement,
                                  const Rigid3d& design_from_measurement_initial,
                                  const ExactRefinementOptions& options,
                                  const std::vector<Vec2>* seeds_uv) {
  options.Validate();
  if (points_in_measurement.empty()) throw InvalidInputError("RefineExact: no points");
  for (size_t i = 0; i < points_in_measurement.size(); ++i)
    if (!points_in_measurement[i].allFinite())
      throw InvalidInputError(Str("RefineExact: point ", i, " is not finite"));
  Timer timer;
  ExactRefinementResult result;
  result.points_total = int(points_in_measurement.size());
  result.held = options.hold;
  const double length =
      CharacteristicLength(points_in_measurement, design_from_measurement_initial, options);
  result.characteristic_length_mm = length;
  PoseChart chart(options, length, design_from_measurement_initial);
  Lineariser linearise(design, points_in_measurement, length, options, seeds_uv);

  Linearisation lin;
  ChartStep s;
  for (int iter = 0;; ++iter) {
    lin = linearise.At(chart.Pose());
    if (iter == 0) result.initial_rms_um = lin.rms_unweighted_um;
    if (lin.used < 6) {
      result.message = Str("only ", lin.used, " usable points (", lin.outside,
                           " outside the face, ", lin.not_converged, " without foot point)");
      break;
    }
    SolveChartStep(lin, chart, options, s);
    if (iter == options.max_iterations) {
      result.message = Str("stopped at max_iterations (", options.max_iterations, ")");
      break;
    }
    const Vec3 omega = s.motion.head<3>() / length;
    const Vec3 t = s.motion.tail<3>();
    const double shrink = std::max({1.0, omega.norm() / options.max_step_rotation_rad,
                                    t.norm() / options.max_step_translation_mm});
    chart.Apply(s.step, shrink);
    ++result.iterations;
    const double angle_urad = omega.norm() / shrink * 1e6, shift_um = t.norm() / shrink * 1e3;
    LogDebug("exact refinement step ", result.iterations, ": rms ", lin.rms_um, " um, ", lin.used,
             " points, step ", shift_um, " um / ", angle_urad, " urad");
    // A step below both tolerances ends the fit without projecting every point once more: the
    // figures below are the last linearisation's, at a pose less than the tolerances away.
    if (shrink == 1.0 && BelowTolerances(s.motion, length, options)) {
      result.converged = true;
      result.message = Str("converged after ", result.iterations, " steps");
      break;
    }
    // A full step: near the fit, where the foot points' tangent planes stand for the surface
    // (not after the last projection allowed: the pose returned is one a projection measured).
    if (shrink == 1.0 && iter + 1 < options.max_iterations)
      result.plane_steps += StepOnPlanes(linearise, options, length, s.motion.norm(), chart);
  }

  result.design_from_measurement = chart.Pose();
  result.residual_rms_um = lin.rms_um;
  result.residual_max_abs_um = lin.max_abs_um;
  result.robust_scale_um = lin.scale_um;
  result.cost = lin.weight_sum > 0 ? lin.weighted_sq / lin.weight_sum : 0.0;
  result.points_used = lin.used;
  result.points_outside = lin.outside;
  result.points_not_converged = lin.not_converged;
  result.points_zero_weight = lin.zero_weight;
  if (lin.used >= 6) FinalUncertainty(lin, s.eig, s.basis, s.threshold, result);
  result.seconds = timer.Seconds();
  LogDebug("exact refinement: ", result.message, ", rms ", result.residual_rms_um, " um, ",
           result.points_used, " of ", result.points_total, " points, ",
           result.undetermined.size(), " undetermined directions");
  return result;
}

}  // namespace lensqc::registration
