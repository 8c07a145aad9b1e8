#include "registration/exact_refinement.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <limits>
#include <thread>

#include "core/errors.h"
#include "core/log.h"
#include "core/timer.h"

namespace lensqc::registration {
namespace {

double Median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  const size_t mid = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + mid, v.end());
  double m = v[mid];
  if (v.size() % 2 == 0) m = 0.5 * (m + *std::max_element(v.begin(), v.begin() + mid));
  return m;
}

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
  int used = 0, outside = 0, not_converged = 0, zero_weight = 0;
};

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
}

std::vector<FootPoint> ProjectSeeded(const ExactSurface& design,
                                     const std::vector<Vec3>& queries,
                                     const std::vector<Vec2>& seeds,
                                     const std::vector<char>& have_seed,
                                     int threads) {
  std::vector<FootPoint> out(queries.size());
  const size_t n = queries.size();
  auto work = [&](size_t begin, size_t end) {
    for (size_t i = begin; i < end; ++i)
      out[i] = have_seed[i] ? design.Project(queries[i], &seeds[i]) : design.Project(queries[i]);
  };
  size_t workers =
      threads > 0 ? size_t(threads) : std::max(1u, std::thread::hardware_concurrency());
  workers = std::min(workers, std::max<size_t>(1, n / 256));  // not worth a thread below that
  if (workers <= 1) {
    work(0, n);
    return out;
  }
  std::vector<std::thread> pool;
  const size_t chunk = (n + workers - 1) / workers;
  for (size_t w = 1; w < workers; ++w)
    pool.emplace_back(work, std::min(n, w * chunk), std::min(n, (w + 1) * chunk));
  work(0, std::min(n, chunk));
  for (std::thread& t : pool) t.join();
  return out;
}

ExactRefinementResult RefineExact(const ExactSurface& design,
                                  const std::vector<Vec3>& points_in_measurement,
                                  const Rigid3d& design_from_measurement_initial,
                                  const ExactRefinementOptions& options) {
  options.Validate();
  if (points_in_measurement.empty()) throw InvalidInputError("RefineExact: no points");
  for (size_t i = 0; i < points_in_measurement.size(); ++i)
    if (!points_in_measurement[i].allFinite())
      throw InvalidInputError(Str("RefineExact: point ", i, " is not finite"));
  Timer timer;
  const size_t n = points_in_measurement.size();
  ExactRefinementResult result;
  result.points_total = int(n);
  Rigid3d pose = design_from_measurement_initial;

  double length = options.characteristic_length_mm;
  if (length == 0.0) {
    double sum = 0;
    for (const Vec3& p : points_in_measurement) sum += (pose * p).squaredNorm();
    length = std::sqrt(sum / double(n));
    if (!(length > 1e-6)) length = 1.0;
  }
  result.characteristic_length_mm = length;

  std::vector<Vec2> seeds(n, Vec2::Zero());
  std::vector<char> have_seed(n, 0);
  std::vector<Vec3> queries(n);
  std::vector<double> residuals;

  auto linearise = [&](const Rigid3d& t) {
    for (size_t i = 0; i < n; ++i) queries[i] = t * points_in_measurement[i];
    const std::vector<FootPoint> feet =
        ProjectSeeded(design, queries, seeds, have_seed, options.threads);
    Linearisation lin;
    std::vector<size_t> valid;
    valid.reserve(n);
    residuals.clear();
    for (size_t i = 0; i < n; ++i) {
      const FootPoint& f = feet[i];
      if (!f.converged) {
        ++lin.not_converged;
        have_seed[i] = 0;  // search afresh next time
        continue;
      }
      seeds[i] = f.uv;
      have_seed[i] = 1;
      if (!f.inside) {
        ++lin.outside;
        if (options.exclude_outside_face) continue;
      }
      valid.push_back(i);
      residuals.push_back(f.signed_distance_mm);
    }
    if (valid.empty()) return lin;
    const double med = Median(residuals);
    std::vector<double> dev(residuals.size());
    for (size_t k = 0; k < residuals.size(); ++k) dev[k] = std::abs(residuals[k] - med);
    lin.scale_um = std::max(options.min_robust_scale_um, 1.4826 * Median(dev) * 1e3);
    const double scale_mm = lin.scale_um * 1e-3;
    double sq = 0;
    for (size_t k = 0; k < valid.size(); ++k) {
      const size_t i = valid[k];
      const double r = residuals[k];
      const double w = RobustWeight(options.robust_kernel, r, scale_mm, options);
      if (w <= 0) {
        ++lin.zero_weight;
        continue;
      }
      const Vec3& q = queries[i];
      const Vec3& nrm = feet[i].normal;
      Vec6 j;
      j.head<3>() = q.cross(nrm) / length;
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
    return lin;
  };

  Linearisation lin;
  Eigen::SelfAdjointEigenSolver<Mat6> eig;
  bool last_step_small = false;
  double threshold = 0;
  for (int iter = 0;; ++iter) {
    lin = linearise(pose);
    if (lin.used < 6) {
      result.message = Str("only ", lin.used, " usable points (", lin.outside,
                           " outside the face, ", lin.not_converged, " without foot point)");
      break;
    }
    eig.compute(lin.h);
    const Vec6 lambda = eig.eigenvalues();
    threshold = options.undetermined_relative_eigenvalue * std::max(lambda[5], 0.0);
    if (last_step_small) {
      result.converged = true;
      result.message = Str("converged after ", result.iterations, " steps");
      break;
    }
    if (iter == options.max_iterations) {
      result.message = Str("stopped at max_iterations (", options.max_iterations, ")");
      break;
    }
    // Minimum-norm Gauss-Newton step in the well-determined subspace.
    Vec6 step = Vec6::Zero();
    for (int k = 0; k < 6; ++k)
      if (lambda[k] > threshold) {
        const Vec6 v = eig.eigenvectors().col(k);
        step -= (v.dot(lin.g) / lambda[k]) * v;
      }
    Vec3 omega = step.head<3>() / length;
    Vec3 t = step.tail<3>();
    const double shrink = std::max({1.0, omega.norm() / options.max_step_rotation_rad,
                                    t.norm() / options.max_step_translation_mm});
    omega /= shrink;
    t /= shrink;
    const double angle = omega.norm();
    const Eigen::Quaterniond dq = angle > 0
                                      ? Eigen::Quaterniond(Eigen::AngleAxisd(angle, omega / angle))
                                      : Eigen::Quaterniond::Identity();
    pose = Rigid3d(dq, t) * pose;
    ++result.iterations;
    last_step_small = shrink == 1.0 && t.norm() * 1e3 < options.translation_tolerance_um &&
                      angle * 1e6 < options.rotation_tolerance_urad;
    LogDebug("exact refinement step ", result.iterations, ": rms ", lin.rms_um, " um, ", lin.used,
             " points, step ", t.norm() * 1e3, " um / ", angle * 1e6, " urad");
  }

  result.design_from_measurement = pose;
  result.residual_rms_um = lin.rms_um;
  result.residual_max_abs_um = lin.max_abs_um;
  result.robust_scale_um = lin.scale_um;
  result.cost = lin.weight_sum > 0 ? lin.weighted_sq / lin.weight_sum : 0.0;
  result.points_used = lin.used;
  result.points_outside = lin.outside;
  result.points_not_converged = lin.not_converged;
  result.points_zero_weight = lin.zero_weight;
  if (lin.used >= 6) {
    result.eigenvalues = eig.eigenvalues();
    result.eigenvectors = eig.eigenvectors();
    const double lmax = std::max(result.eigenvalues[5], std::numeric_limits<double>::min());
    // sigma^2 from the weighted residuals, with the determined DOFs as the fitted parameters.
    Mat6 h_pinv = Mat6::Zero();
    int rank = 0;
    std::vector<Vec6> null_space;
    for (int k = 0; k < 6; ++k) {
      const Vec6 v = result.eigenvectors.col(k);
      if (result.eigenvalues[k] > threshold) {
        h_pinv += v * v.transpose() / result.eigenvalues[k];
        ++rank;
      } else {
        null_space.push_back(v);
      }
    }
    result.undetermined = DescribeNullSpace(null_space, lin.h, lmax, length);
    const double dof = std::max(1.0, double(lin.used - rank));
    const double sigma2 = lin.weighted_sq / dof;
    Mat6 unscale = Mat6::Identity();
    unscale.topLeftCorner<3, 3>() /= length;
    result.covariance = sigma2 * unscale * h_pinv * unscale;
    for (int i = 0; i < 6; ++i) {
      bool involved = false;
      for (const UndeterminedDirection& d : result.undetermined)
        involved = involved || std::abs(d.direction_scaled[i]) > 1e-3;
      const double sd = std::sqrt(std::max(0.0, result.covariance(i, i)));
      result.standard_uncertainty[i] =
          involved ? std::numeric_limits<double>::infinity() : sd * (i < 3 ? 1e6 : 1e3);
    }
  }
  result.seconds = timer.Seconds();
  LogDebug("exact refinement: ", result.message, ", rms ", result.residual_rms_um, " um, ",
           result.points_used, " of ", n, " points, ", result.undetermined.size(),
           " undetermined directions");
  return result;
}

}  // namespace lensqc::registration
