#include "metrology/deviation_field.h"

#include <algorithm>
#include <stdexcept>
#include <cmath>
#include <limits>
#include <optional>

#include "core/errors.h"
#include "core/log.h"
#include "core/neighbor_index.h"
#include "core/parallel.h"
#include "core/statistics.h"
#include "core/text.h"
#include "core/zernike.h"

namespace lensqc::metrology {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

}  // namespace

double OutlierSigmasFor(double sigmas, size_t count) {
  // Chauvenet: a Gaussian residual beyond t sigmas has the chance erfc(t / sqrt 2); the t at
  // which `count` of them expect half a point, by bisection (erfc falls monotonically).
  if (count < 2) return sigmas;
  const double p = 0.5 / static_cast<double>(count);
  double lo = 0, hi = 40;
  for (int it = 0; it < 100; ++it) {
    const double mid = 0.5 * (lo + hi);
    (std::erfc(mid / std::sqrt(2.0)) > p ? lo : hi) = mid;
  }
  return std::max(sigmas, 0.5 * (lo + hi));
}

std::vector<uint8_t> LocalOutliers(const std::vector<Vec3>& positions,
                                   const std::vector<double>& deviation_um, double sigmas,
                                   double floor_um, OutlierNeighbourhoods* neighbourhoods) {
  constexpr int kNeighbours = 8;
  constexpr size_t kRow = kNeighbours + 1;
  std::vector<size_t> valid;
  for (size_t i = 0; i < positions.size(); ++i)
    if (std::isfinite(deviation_um[i])) valid.push_back(i);
  std::vector<uint8_t> outlier(positions.size(), 0);
  if (valid.size() <= kNeighbours) return outlier;
  OutlierNeighbourhoods own;
  OutlierNeighbourhoods& nb = neighbourhoods ? *neighbourhoods : own;
  // Every point's neighbourhood among them all (the reader's) serves the points on the design
  // whose 8 neighbours all lie on it too (they are then its 8 nearest on the design); a point
  // with a neighbour off the design (at the face's edge) has its ring searched again among the
  // points on the design, alone. A scan always has points beyond the edge, and a second search
  // of its millions of neighbourhoods cost more than the rest of the pass.
  const bool finite_positions = std::all_of(positions.begin(), positions.end(),
                                            [](const Vec3& p) { return p.allFinite(); });
  const bool of_all = finite_positions && nb.table && nb.valid.size() == positions.size() &&
                      nb.table->size() == positions.size() * kRow;
  if (!of_all && (nb.valid != valid || !nb.table || nb.table->size() != valid.size() * kRow)) {
    std::vector<Vec3> pos(valid.size());
    for (size_t v = 0; v < valid.size(); ++v) pos[v] = positions[valid[v]];
    nb.table = std::make_shared<const std::vector<uint32_t>>(
        NeighborIndex(pos).NearestTable(kNeighbours + 1));
    nb.valid = std::move(valid);
  }
  const std::vector<size_t>& on = nb.valid;
  std::vector<double> local(on.size(), kNaN);
  std::vector<uint8_t> again(of_all ? on.size() : 0, 0);  // its ring searched again
  if (of_all && (on.front() != 0 || on.back() + 1 != on.size()))
    throw std::logic_error("LocalOutliers: neighbourhoods of all points are not in index order");
  ParallelFor(on.size(), [&](size_t begin, size_t end) {
    double ring[kNeighbours];
    for (size_t v = begin; v < end; ++v) {
      const double own_um = deviation_um[on[v]];
      if (!std::isfinite(own_um)) continue;  // off the design: never an outlier
      const uint32_t* row = &(*nb.table)[v * kRow];
      int members = 0;
      for (size_t j = 1; j < kRow; ++j)
        if (const double d = deviation_um[on[row[j]]]; std::isfinite(d)) ring[members++] = d;
      // (Its first entry too: an earlier exact copy of it off the design would leave it in its
      // own ring.) On `on`'s identity (of_all), v is the point.
      if (of_all && (members < kNeighbours || !std::isfinite(deviation_um[on[row[0]]])))
        again[v] = 1;
      else if (members > 0) local[v] = own_um - MedianInPlace(ring, ring + members);
    }
  });
  std::vector<uint32_t> edge;
  for (size_t v = 0; v < again.size(); ++v)
    if (again[v]) edge.push_back(static_cast<uint32_t>(v));
  if (!edge.empty()) {
    // The k nearest among all points, in (distance, index) order, until 9 on the design: the
    // row a search among the points on the design alone gives (itself first, its 8 nearest; up
    // to exact ties, which the k-d tree of a small set breaks by its visiting order). A point
    // cut off from the rest by more than 1 024 points off the design is judged on the members
    // found among its 1 024 nearest.
    constexpr size_t kMaxSearch = 1024;
    const NeighborIndex index(positions);
    ParallelFor(edge.size(), [&](size_t begin, size_t end) {
      std::vector<uint32_t> ids;
      std::vector<double> d2;
      double ring[kNeighbours];
      for (size_t e = begin; e < end; ++e) {
        const size_t i = edge[e];
        int found = 0, members = 0;
        for (size_t k = 2 * kRow;; k *= 2) {
          const size_t m = std::min(k, positions.size());
          ids.resize(m), d2.resize(m);
          const size_t got = index.NearestInto(positions[i], static_cast<int>(m), ids.data(), d2.data());
          found = 0, members = 0;
          for (size_t j = 0; j < got && found < static_cast<int>(kRow); ++j)
            if (const double d = deviation_um[ids[j]]; std::isfinite(d) && found++ > 0)
              ring[members++] = d;
          if (found == static_cast<int>(kRow) || m == positions.size() || m >= kMaxSearch) break;
        }
        if (members > 0) local[i] = deviation_um[i] - MedianInPlace(ring, ring + members);
      }
    }, {.min_items_per_thread = 64});
  }
  std::vector<double> finite;
  finite.reserve(local.size());
  for (const double l : local)
    if (std::isfinite(l)) finite.push_back(l);
  if (finite.empty()) return outlier;
  const double med = Median(finite);
  for (double& l : finite) l = std::abs(l - med);
  const double k = OutlierSigmasFor(sigmas, finite.size()), scale_um = kMadToSigma * Median(finite);
  const double limit = std::max(k * scale_um, floor_um);
  size_t flagged = 0;
  for (size_t v = 0; v < local.size(); ++v)
    flagged += outlier[on[v]] = std::abs(local[v] - med) > limit;  // false for NaN
  LogDebug("local outliers: ", flagged, " of ", finite.size(), " beyond ", limit, " um (", k,
           " x the local residuals' robust sigma ", scale_um, " um, floor ", floor_um, " um)");
  return outlier;
}

OutlierNeighbourhoods NeighbourhoodsOfAll(
    const std::shared_ptr<const std::vector<uint32_t>>& rows, size_t row, size_t n) {
  constexpr size_t kRow = 9;
  OutlierNeighbourhoods nb;
  if (!rows || row < kRow || rows->size() != n * row) return nb;
  nb.valid.resize(n);
  for (size_t i = 0; i < n; ++i) nb.valid[i] = i;
  if (row == kRow) {
    nb.table = rows;
    return nb;
  }
  auto table = std::make_shared<std::vector<uint32_t>>(n * kRow);
  for (size_t i = 0; i < n; ++i)
    std::copy_n(rows->begin() + static_cast<std::ptrdiff_t>(i * row), kRow,
                table->begin() + static_cast<std::ptrdiff_t>(i * kRow));
  nb.table = std::move(table);
  return nb;
}

std::vector<Vec2> SeedsOf(const std::vector<FootPoint>& feet) {
  std::vector<Vec2> seeds(feet.size());
  for (size_t i = 0; i < feet.size(); ++i)
    seeds[i] = feet[i].converged ? feet[i].uv : Vec2::Constant(kNaN);
  return seeds;
}

bool DeviationField::Good(size_t i) const {
  return std::isfinite(deviation_um[i]) && !is_outlier[i];
}

bool DeviationField::Used(size_t i) const { return Good(i) && in_aperture[i]; }

double DeviationField::OnDesignFraction() const {
  if (deviation_um.empty()) return 0.0;
  size_t on = 0;
  for (double d : deviation_um) on += std::isfinite(d);
  return static_cast<double>(on) / static_cast<double>(deviation_um.size());
}

DeviationField DeviationAtPose(const ExactSurface& design, const std::vector<Vec3>& centres,
                               const Rigid3d& design_from_measurement,
                               const DeviationOptions& options,
                               const std::vector<Vec2>* seeds_uv) {
  const size_t n = centres.size();
  DeviationField f;
  f.design_from_measurement = design_from_measurement;
  // Each search starts from the seed given, else from the previous point's foot where that
  // point lies within 0.5 mm (a scanner's raster order: a neighbour's foot is a far better start
  // than the design's sampled nearest), else from the design's own search. In chunks of 1024
  // whatever the thread count, so the starts, and the feet, are the same on any machine. Each
  // centre is carried into the design frame where it is used (not into an array of them all: a
  // scanner's ten million are 240 MB more to fault in).
  constexpr double kNeighbourSeedMm = 0.5;
  const bool seeded = seeds_uv && seeds_uv->size() == n;
  f.feet.resize(n);
  f.surface_design.resize(n);
  f.deviation_um.assign(n, kNaN);
  f.is_outlier.assign(n, 0);
  f.in_aperture.assign(n, 0);
  const double radius = options.probe_radius_mm;
  // A raster laid out on the aperture puts points on its edge; 10 um of slack keeps them inside
  // whatever the last micrometres of the fitted pose.
  constexpr double kEdgeSlackMm = 0.01;
  const double aperture_r = 0.5 * options.aperture_diameter_mm + kEdgeSlackMm;
  ParallelFor(n, [&](size_t begin, size_t end) {
    Vec3 previous = Vec3::Zero();  // the centre before, in the design frame
    for (size_t i = begin; i < end; ++i) {
      const Vec3 q = design_from_measurement * centres[i];
      const Vec2* from = seeded ? &(*seeds_uv)[i]
                         : i > begin && f.feet[i - 1].converged &&
                                 (q - previous).norm() < kNeighbourSeedMm
                             ? &f.feet[i - 1].uv
                             : nullptr;
      previous = q;
      const FootPoint& foot = f.feet[i] =
          from && from->allFinite() ? design.Project(q, from) : design.Project(q);
      // The touched point lies one ball radius below the centre along the design normal at the
      // centre's foot point; its distance to the design is the centre's minus the radius.
      f.surface_design[i] = q - radius * foot.normal;
      if (foot.converged && foot.inside)
        f.deviation_um[i] = (foot.signed_distance_mm - radius) * 1e3;
      f.in_aperture[i] =
          !options.judged_outline_mm.empty()
              ? InsidePolygon(options.judged_outline_mm, f.surface_design[i].head<2>())
              : options.aperture_diameter_mm <= 0 ||
                    f.surface_design[i].head<2>().norm() <= aperture_r;
    }
  }, {.chunk = 1024});
  return f;
}

DeviationField RunDeviationRounds(const ExactSurface& design, const std::vector<Vec3>& centres,
                                  const Rigid3d& start, const DeviationOptions& options,
                                  const PoseFit& fit, const std::string& path,
                                  OutlierNeighbourhoods neighbourhoods) {
  DeviationField field = DeviationAtPose(design, centres, start, options);
  std::vector<uint8_t> outliers;
  int rounds = 0;
  for (int round = 0; round < options.max_rounds; ++round) {
    if (field.OnDesignFraction() < 0.5)
      throw InvalidInputError(Str(path, ": only ", Percent(field.OnDesignFraction()),
                                  " of the points lie on the design after registration: the "
                                  "measurement does not match this design"));
    const std::vector<uint8_t> now =
        LocalOutliers(field.surface_design, field.deviation_um, options.outlier_sigmas,
                      options.outlier_floor_um, &neighbourhoods);
    if (round > 0 && now == outliers) break;
    outliers = now;
    field.is_outlier = outliers;
    std::vector<Vec3> fit_points;
    std::vector<Vec2> fit_seeds;  // a touched point's foot point is its centre's
    const Rigid3d measurement_from_design = field.design_from_measurement.Inverse();
    size_t used = 0;
    for (size_t i = 0; i < field.size(); ++i) used += field.Used(i);
    fit_points.reserve(used);  // a scanner's millions, not copied through every doubling
    fit_seeds.reserve(used);
    for (size_t i = 0; i < field.size(); ++i)
      if (field.Used(i)) {
        fit_points.push_back(measurement_from_design * field.surface_design[i]);
        fit_seeds.push_back(field.feet[i].uv);
      }
    // The pass is let go before the fit: only its pose and its (u, v) seeds are needed on (a
    // scanner's million foot points are 80 MB, held beside the fit's own otherwise).
    const Rigid3d from = field.design_from_measurement;
    const std::vector<Vec2> seeds = SeedsOf(field.feet);
    field = DeviationField();
    const Rigid3d fitted = fit(fit_points, fit_seeds, from);
    ++rounds;
    fit_points = {}, fit_seeds = {};
    field = DeviationAtPose(design, centres, fitted, options, &seeds);
  }
  field.is_outlier = outliers;
  field.rounds = rounds;
  field.neighbourhoods = std::make_shared<const OutlierNeighbourhoods>(std::move(neighbourhoods));
  return field;
}

namespace {

// The covering points as 3D points (z = 0) for a NeighborIndex.
std::vector<Vec3> PlanarPoints(const std::vector<Vec2>& xy_mm) {
  std::vector<Vec3> points;
  points.reserve(xy_mm.size());
  for (const Vec2& p : xy_mm) points.emplace_back(p.x(), p.y(), 0.0);
  return points;
}

// The point spacing: the median distance to the 4th nearest neighbour. On a raster or a hex
// pattern that is the step; on a spiral the distance across its arms (when they are less than
// twice the step along them apart); on random points it covers 97 % of a uniformly sampled
// area (a plain nearest-neighbour distance would cover half of it).
// A scanner's hundreds of thousands of points give it from an even stride of 20 000 of them.
double PointSpacing(const NeighborIndex& index, const std::vector<Vec3>& points) {
  constexpr size_t kMaxQueries = 20000;
  const size_t stride = std::max<size_t>(1, (points.size() + kMaxQueries - 1) / kMaxQueries);
  std::vector<double> fourth((points.size() + stride - 1) / stride);
  ParallelFor(fourth.size(), [&](size_t begin, size_t end) {
    uint32_t nn[5];
    double d2[5];
    for (size_t q = begin; q < end; ++q) {
      const size_t m = index.NearestInto(points[q * stride], 5, nn, d2);
      fourth[q] = std::sqrt(d2[m - 1]);
    }
  });
  return Median(fourth);
}

// Samples along an extent: at least 200 and finer than half the spacing, up to 600 (0.36 M
// samples over a square), so the fraction is good to a fraction of a per cent.
int SamplesAcross(double extent_mm, double spacing_mm) {
  return std::clamp(static_cast<int>(std::ceil(extent_mm / (0.5 * spacing_mm))), 200, 600);
}

// A regular grid of cols x rows samples at the centres of cells of `step` from `lo`: the
// fraction of those inside(row, x, y) that lie within `reach` of a point.
template <typename Inside>
double SampledFraction(const NeighborIndex& index, double reach, const Vec2& lo, double step,
                       int cols, int rows, const Inside& inside) {
  std::vector<size_t> in(static_cast<size_t>(rows), 0), covered(static_cast<size_t>(rows), 0);
  ParallelFor(static_cast<size_t>(rows), [&](size_t begin, size_t end) {
    for (size_t row = begin; row < end; ++row) {
      const double y = lo.y() + (static_cast<double>(row) + 0.5) * step;
      for (int col = 0; col < cols; ++col) {
        const double x = lo.x() + (col + 0.5) * step;
        if (!inside(row, x, y)) continue;
        ++in[row];
        covered[row] += index.AnyWithin(Vec3(x, y, 0.0), reach);
      }
    }
  });
  size_t n_inside = 0, n_covered = 0;
  for (size_t row = 0; row < in.size(); ++row) n_inside += in[row], n_covered += covered[row];
  return n_inside ? static_cast<double>(n_covered) / static_cast<double>(n_inside) : 0.0;
}

// Samples each place of the area whose points `xy_mm` cover (Coverage's spacing, fraction and
// verdict filled in); `sample(index, spacing)` returns the covered fraction.
template <typename Sample>
void Cover(const std::vector<Vec2>& xy_mm, const CoverageOptions& options, Coverage& c,
           const Sample& sample) {
  c.min_fraction = options.min_fraction;
  if (xy_mm.size() < 5) return;
  const std::vector<Vec3> points = PlanarPoints(xy_mm);
  NeighborIndex index(points);
  c.spacing_mm = options.spacing_mm > 0 ? options.spacing_mm : PointSpacing(index, points);
  c.fraction = sample(index, c.spacing_mm);
  c.covered_area_mm2 = c.fraction * c.aperture_area_mm2;
  c.sufficient = c.fraction >= options.min_fraction;
}

// Where each row of samples at y = lo_y + (row + 0.5) step crosses the polygon's edges, sorted:
// a sample is inside when an odd number of crossings lies left of it.
std::vector<std::vector<double>> RowCrossings(const std::vector<Vec2>& polygon, double lo_y,
                                              double step, int rows) {
  std::vector<std::vector<double>> crossings(static_cast<size_t>(rows));
  ParallelFor(static_cast<size_t>(rows), [&](size_t begin, size_t end) {
    for (size_t row = begin; row < end; ++row) {
      const double y = lo_y + (static_cast<double>(row) + 0.5) * step;
      for (size_t i = 0, j = polygon.size() - 1; i < polygon.size(); j = i++) {
        const Vec2& a = polygon[j];
        const Vec2& b = polygon[i];
        if ((a.y() > y) != (b.y() > y))
          crossings[row].push_back(a.x() + (y - a.y()) * (b.x() - a.x()) / (b.y() - a.y()));
      }
      std::sort(crossings[row].begin(), crossings[row].end());
    }
  });
  return crossings;
}

}  // namespace

Coverage ComputeCoverage(const std::vector<Vec2>& xy_mm, const CoverageOptions& options) {
  Coverage c;
  c.aperture_mm = options.aperture_mm;
  const double r = 0.5 * options.aperture_mm;
  c.aperture_area_mm2 = M_PI * r * r;
  c.min_fraction = options.min_fraction;
  if (!(r > 0)) return c;
  // Samples on a regular grid over the disk; each is covered when a point lies within the
  // spacing.
  Cover(xy_mm, options, c, [&](const NeighborIndex& index, double spacing) {
    const int across = SamplesAcross(2.0 * r, spacing);
    const double step = 2.0 * r / across;
    return SampledFraction(index, spacing, Vec2(-r, -r), step, across, across,
                           [&](size_t, double x, double y) { return x * x + y * y <= r * r; });
  });
  return c;
}

Coverage ComputeOutlineCoverage(const std::vector<Vec2>& xy_mm, const std::vector<Vec2>& outline_mm,
                                const CoverageOptions& options) {
  Coverage c;
  c.aperture_area_mm2 = PolygonArea(outline_mm);
  c.min_fraction = options.min_fraction;
  if (outline_mm.size() < 3 || !(c.aperture_area_mm2 > 0)) return c;
  Vec2 lo = outline_mm[0], hi = outline_mm[0];
  for (const Vec2& p : outline_mm) lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
  const Vec2 size = hi - lo;
  Cover(xy_mm, options, c, [&](const NeighborIndex& index, double spacing) {
    const double extent = size.maxCoeff();
    const double step = extent / SamplesAcross(extent, spacing);
    // The grid's last cell may reach past the box (its samples are outside the polygon).
    const int cols = std::max(1, static_cast<int>(std::ceil(size.x() / step - 1e-9)));
    const int rows = std::max(1, static_cast<int>(std::ceil(size.y() / step - 1e-9)));
    const auto crossings = RowCrossings(outline_mm, lo.y(), step, rows);
    return SampledFraction(index, spacing, lo, step, cols, rows,
                           [&](size_t row, double x, double) {
                             const auto& xs = crossings[row];
                             return (std::upper_bound(xs.begin(), xs.end(), x) - xs.begin()) % 2 == 1;
                           });
  });
  return c;
}

double PolygonArea(const std::vector<Vec2>& polygon) {
  if (polygon.size() < 3) return 0.0;
  double twice = 0;
  for (size_t i = 0, j = polygon.size() - 1; i < polygon.size(); j = i++)
    twice += polygon[j].x() * polygon[i].y() - polygon[i].x() * polygon[j].y();
  return 0.5 * std::abs(twice);
}

bool InsidePolygon(const std::vector<Vec2>& polygon, const Vec2& p) {
  bool inside = false;
  for (size_t i = 0, j = polygon.size() - 1; i < polygon.size(); j = i++) {
    const Vec2& a = polygon[j];
    const Vec2& b = polygon[i];
    if ((a.y() > p.y()) != (b.y() > p.y()) &&
        p.x() < a.x() + (p.y() - a.y()) * (b.x() - a.x()) / (b.y() - a.y()))
      inside = !inside;
  }
  return inside;
}

DeviationStats ComputeDeviationStats(const std::vector<double>& used) {
  DeviationStats s;
  s.count = used.size();
  if (used.empty()) return s;
  double sum = 0, sum2 = 0;
  for (double d : used) sum += d, sum2 += d * d;
  const double n = static_cast<double>(used.size());
  s.min_um = *std::min_element(used.begin(), used.end());
  s.max_um = *std::max_element(used.begin(), used.end());
  s.mean_um = sum / n;
  s.rms_um = std::sqrt(sum2 / n);
  s.std_um = std::sqrt(std::max(0.0, sum2 / n - s.mean_um * s.mean_um));
  s.pv_um = s.max_um - s.min_um;
  std::vector<double> absd;
  absd.reserve(used.size());
  for (double d : used) absd.push_back(std::abs(d));
  s.p95_abs_um = Quantile(absd, 0.95);
  return s;
}

FormStats ComputeForm(const std::vector<Vec3>& positions, const std::vector<double>& deviation_um) {
  FormStats form;
  const size_t n = positions.size();
  if (n < 4) return form;
  // Rows 1, x, y, x^2 + y^2 made as the fit asks for them (SolveTallLeastSquares: a scanner's
  // million points through the Gram matrix, no matrix of them all).
  const auto row = [&](size_t i, double* a) {
    const double x = positions[i].x(), y = positions[i].y();
    a[0] = 1.0, a[1] = x, a[2] = y, a[3] = x * x + y * y;
    return deviation_um[i];
  };
  // Rank below 4 (a line profile, one ring): the pivoted QR's basic solution, as ever.
  const std::optional<Eigen::VectorXd> c =
      SolveTallLeastSquares(n, 4, row, TallFallback::kBasicSolution);
  double r_max = 0, lo = std::numeric_limits<double>::infinity(), hi = -lo, sum2 = 0;
  for (size_t i = 0; i < n; ++i) {
    double a[4];
    const double rest = row(i, a) - (a[0] * (*c)(0) + a[1] * (*c)(1) + a[2] * (*c)(2) + a[3] * (*c)(3));
    lo = std::min(lo, rest), hi = std::max(hi, rest), sum2 += rest * rest;
    r_max = std::max(r_max, positions[i].head<2>().norm());
  }
  form.aperture_radius_mm = r_max;
  form.sagitta_error_um = (*c)(3) * r_max * r_max;
  form.irregularity_pv_um = hi - lo;
  form.irregularity_rms_um = std::sqrt(sum2 / static_cast<double>(n));
  return form;
}

namespace {

// LocalNoise's figure from each row's difference against its neighbours' mean (NaN: no row).
double NoiseOfDifferences(std::vector<double> diffs, int k) {
  diffs.erase(std::remove_if(diffs.begin(), diffs.end(), [](double d) { return std::isnan(d); }),
              diffs.end());
  if (diffs.empty()) return kNaN;
  const double med = Median(diffs);
  std::vector<double> dev(diffs.size());
  for (size_t i = 0; i < diffs.size(); ++i) dev[i] = std::abs(diffs[i] - med);
  return kMadToSigma * Median(dev) / std::sqrt(1.0 + 1.0 / k);
}

// A value against the mean of its m of k neighbours (sum over m): a row with m < k has its
// difference scaled to the full rows' variance, sigma^2 (1 + 1/k) against sigma^2 (1 + 1/m);
// one with none counts not (NaN).
double RowDifference(double value, double sum, size_t m, int k) {
  if (m == 0) return kNaN;
  double d = value - sum / static_cast<double>(m);
  if (m < static_cast<size_t>(k)) d *= std::sqrt((1.0 + 1.0 / k) / (1.0 + 1.0 / static_cast<double>(m)));
  return d;
}

}  // namespace

double LocalNoise(const std::vector<Vec3>& positions, const std::vector<double>& values, int k,
                  const std::vector<uint32_t>* table) {
  if (positions.size() < static_cast<size_t>(k + 1)) return kNaN;
  const size_t row = static_cast<size_t>(k) + 1;
  std::vector<uint32_t> own;
  if (!table || table->size() != positions.size() * row)
    table = &(own = NeighborIndex(positions).NearestTable(k + 1));
  std::vector<double> diffs(positions.size(), kNaN);
  ParallelFor(positions.size(), [&](size_t begin, size_t end) {
    for (size_t i = begin; i < end; ++i) {
      const uint32_t* nn = &(*table)[i * row];
      double sum = 0;
      size_t m = 0;
      for (size_t j = 1; j < row; ++j)
        if (nn[j] != kNoNeighbour) sum += values[nn[j]], ++m;
      diffs[i] = RowDifference(values[i], sum, m, k);
    }
  });
  return NoiseOfDifferences(std::move(diffs), k);
}

double LocalNoiseAmong(const OutlierNeighbourhoods& all, const std::vector<double>& values,
                       const std::vector<uint8_t>& keep) {
  constexpr int k = 8;
  constexpr size_t kRow = k + 1;
  const size_t n = all.valid.size();
  if (!all.table || all.table->size() != n * kRow) return kNaN;
  size_t kept = 0, kept_anywhere = 0;
  for (size_t v = 0; v < n; ++v) kept += keep[all.valid[v]] != 0;
  for (uint8_t k : keep) kept_anywhere += k != 0;
  // A kept point the neighbourhoods do not hold (they are an earlier pass's): NaN, searched afresh.
  if (kept < kRow || kept != kept_anywhere) return kNaN;
  std::vector<double> diffs(n, kNaN);  // a row per valid point, NaN where it is not kept
  ParallelFor(n, [&](size_t begin, size_t end) {
    for (size_t v = begin; v < end; ++v) {
      const size_t i = all.valid[v];
      if (!keep[i]) continue;
      const uint32_t* nn = &(*all.table)[v * kRow];
      double sum = 0;
      size_t m = 0;
      for (size_t j = 1; j < kRow; ++j)
        if (const size_t u = all.valid[nn[j]]; keep[u]) sum += values[u], ++m;
      diffs[v] = RowDifference(values[i], sum, m, k);
    }
  });
  return NoiseOfDifferences(std::move(diffs), k);
}

double PoseUncertaintyUm(const DeviationField& field,
                         const Eigen::Matrix<double, 6, 6>& pose_covariance) {
  // Effect of the pose uncertainty on each deviation: d = n . (omega x p + t).
  double var = 0;
  size_t count = 0;
  for (size_t i = 0; i < field.size(); ++i) {
    if (!field.Used(i)) continue;
    const Vec3& p = field.surface_design[i];
    const Vec3& nn = field.feet[i].normal;
    Eigen::Matrix<double, 6, 1> j;
    j << p.cross(nn), nn;
    var += j.dot(pose_covariance * j);
    ++count;
  }
  return count ? std::sqrt(var / static_cast<double>(count)) * 1e3 : kNaN;
}

double RmsUncertaintyUm(double rms_um, double sigma_um, size_t count) {
  if (!std::isfinite(rms_um) || !std::isfinite(sigma_um) || count == 0) return kNaN;
  // Standard deviation of an RMS of N values d = s + e (e the noise): var(mean d^2) =
  // (4 s^2 sigma^2 + 2 sigma^4) / N with s^2 ~ RMS^2 - sigma^2, divided by (2 RMS)^2.
  const double s2 = std::max(0.0, rms_um * rms_um - sigma_um * sigma_um);
  const double var_mean_square =
      (4.0 * s2 * sigma_um * sigma_um + 2.0 * std::pow(sigma_um, 4)) / static_cast<double>(count);
  const double spread = rms_um > 0 ? std::sqrt(var_mean_square) / (2.0 * rms_um) : sigma_um;
  const double bias = std::sqrt(rms_um * rms_um + sigma_um * sigma_um) - rms_um;
  return 2.0 * spread + bias;
}

}  // namespace lensqc::metrology
