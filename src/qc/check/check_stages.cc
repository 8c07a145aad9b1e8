#include "qc/check/check_stages.h"

#include <algorithm>
#include <cmath>
#include <random>
#include <unordered_map>

#include "core/errors.h"
#include "core/log.h"
#include "core/neighbor_index.h"
#include "core/parallel.h"
#include "core/power.h"
#include "core/statistics.h"
#include "core/text.h"
#include "metrology/jet_curvature.h"
#include "metrology/probe.h"
#include "registration/exact_refinement.h"
#include "registration/thinning.h"

namespace lensqc::qc {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
std::string Percent(double fraction) {
  return Str(std::round(fraction * 1000.0) / 10.0, " %");
}

}  // namespace

// ---- 1. Inputs -------------------------------------------------------------------------------

double DesignApertureMm(const nurbs::Design& design) {
  if (design.face_index < 0 || design.face_index >= static_cast<int>(design.faces.size()))
    return 0.0;
  const Aabb& b = design.faces[static_cast<size_t>(design.face_index)].bounds;
  const double r = std::min({-b.min.x(), b.max.x(), -b.min.y(), b.max.y()});
  return r > 0 ? 2.0 * r : 0.0;
}

CheckInputs ReadCheckInputs(const CheckOptions& options, const PreparedDesign& prepared) {
  CheckInputs in;
  in.design = prepared.design;
  in.design_sha256 = prepared.sha256;
  metrology::PointSetReadOptions pro;
  pro.unit = options.units;
  in.centres = metrology::ReadPointSet(options.measured_path, pro, &in.read_report);
  in.measurement_sha256 = Sha256File(options.measured_path);
  const metrology::PointSetReport& report = in.read_report;
  in.warnings = report.warnings;
  if (!report.duplicate_indices.empty())
    in.warnings.push_back(Str(report.duplicate_indices.size(), " duplicate points (first at line ",
                              report.duplicate_lines.front(), ")"));
  if (!report.far_indices.empty())
    in.warnings.push_back(Str(report.far_indices.size(),
                              " points far from the rest (first at line ",
                              report.far_lines.front(), ")"));
  const std::string& path = options.measured_path.string();
  const size_t n = in.centres.size();
  if (n < static_cast<size_t>(options.jet_k) + 1)
    throw InvalidInputError(Str(path, ": ", n, " points are too few for a check (at least ",
                                options.jet_k + 1, ")"));
  metrology::RequireAreaCoverage(options.measured_path, in.centres.points,
                                 report.duplicate_indices.size(), options.jet_k + 1);
  // A unit read wrongly scales the whole measurement by 1000: compare its extent with the
  // design's. A lens measured over less than a tenth of its design's width, or ten times wider
  // than it, is not the lens in these units.
  const nurbs::FaceInfo& face = in.design->faces.at(static_cast<size_t>(in.design->face_index));
  const double design_extent_mm =
      std::max(face.bounds.max.x() - face.bounds.min.x(), face.bounds.max.y() - face.bounds.min.y());
  const double ratio = report.extent_mm / design_extent_mm;
  if (design_extent_mm > 0 && (ratio >= 10.0 || ratio <= 0.1))
    throw InvalidInputError(Str(
        path, ": its extent of ", report.extent_mm, " mm (read in ", metrology::UnitName(options.units),
        ") is ", ratio >= 10 ? Str(ratio, " times") : Str("1/", 1.0 / ratio, " of"),
        " the design's ", design_extent_mm, " mm, which suggests a unit mix-up: check --units"));
  in.settings = metrology::ReadPointFileSettings(options.measured_path);
  in.source_name = options.measured_path.filename().string();
  if (options.aperture_mm > 0) {
    in.aperture_mm = options.aperture_mm;
    in.aperture_source = "the aperture option";
  } else if (in.settings.aperture_mm) {
    in.aperture_mm = *in.settings.aperture_mm;
    in.aperture_source = in.source_name + "'s aperture_mm comment";
  } else {
    in.aperture_mm = DesignApertureMm(*in.design);
    in.aperture_source = "the design's face";
    if (!(in.aperture_mm > 0))
      throw InvalidInputError(Str(options.design_path.string(),
                                  ": the design origin lies outside its face, so it has no clear "
                                  "aperture about it: give --aperture-mm"));
  }
  LogDebug("clear aperture ", in.aperture_mm, " mm, from ", in.aperture_source);
  if (!options.reference_points_path.empty())
    in.reference_points = ReadReferencePoints(options.reference_points_path);
  if (!options.fixture_path.empty()) in.design_from_machine = ReadFixtureFile(options.fixture_path);
  if (!options.hold.empty()) {
    if (!in.design_from_machine)
      throw InvalidInputError("--hold needs --fixture: the held components are the fixture's");
    in.hold = registration::ParseHeldDofs(options.hold, "--hold");
  }
  if (options.prp_mm.size() != 2)
    throw InvalidInputError(Str("--prp-mm takes two numbers X,Y (mm), got ", options.prp_mm.size()));
  // One PRP (issue 33.7): the reference-point file's, unless --prp-mm names another one, which is
  // an error rather than a silent choice.
  in.prp_mm = Vec2(options.prp_mm[0], options.prp_mm[1]);
  if (in.reference_points && in.reference_points->prp_mm) {
    const Vec2 file = *in.reference_points->prp_mm;
    if (!in.prp_mm.isZero() && (file - in.prp_mm).norm() > 1e-9)
      throw InvalidInputError(Str("--prp-mm ", in.prp_mm.x(), ",", in.prp_mm.y(),
                                  " disagrees with the PRP ", file.x(), ",", file.y(), " of ",
                                  options.reference_points_path.string(),
                                  ": give the PRP in one place"));
    in.prp_mm = file;
  }
  return in;
}

// ---- 2. Probe compensation -------------------------------------------------------------------

std::string DefaultLensId(const std::filesystem::path& measured_path) {
  // Names that say what the file is rather than which lens it is.
  static const char* const kGeneric[] = {
      "measured", "measurement", "measure", "points", "point", "pointcloud", "cloud", "scan",
      "data", "lens", "surface", "probe", "centres", "centers", "xyz", "back", "front",
      "result", "output", "out", "file", "export", "sample"};
  const std::string stem = measured_path.stem().string();
  const std::string lower = AsciiLower(stem);
  const bool generic =
      std::find(std::begin(kGeneric), std::end(kGeneric), lower) != std::end(kGeneric);
  if (!generic) return stem;
  const std::string folder = std::filesystem::absolute(measured_path).parent_path().filename().string();
  return folder.empty() ? stem : folder;
}

ResolvedOptions ResolvePointFileOptions(const CheckOptions& given,
                                        const metrology::PointFileSettings& settings,
                                        const std::string& file_name) {
  metrology::PointFileValues values = metrology::ResolvePointFileValues(
      given.probe_radius_mm, given.refractive_index, settings, file_name);
  ResolvedOptions r{given, std::move(values.probe_radius_source),
                    std::move(values.refractive_index_source)};
  r.options.probe_radius_mm = values.probe_radius_mm;
  r.options.refractive_index = values.refractive_index;
  LogInfo("probe radius ", r.options.probe_radius_mm, " mm (from ", r.probe_radius_source,
          "), refractive index ", r.options.refractive_index, " (from ", r.refractive_index_source, ")");
  return r;
}

PointSet CompensateWithJetNormals(const PointSet& centres,
                                  double probe_radius_mm,
                                  int jet_k,
                                  size_t max_points) {
  metrology::JetOptions jo;
  jo.k = jet_k;
  size_t stride = 1;
  PointSet thinned;
  thinned.points = registration::ThinByStride(centres.points, max_points, &stride);
  if (stride == 1) return metrology::CompensateProbeWithJetNormals(centres, probe_radius_mm, jo);
  thinned.source_path = centres.source_path;
  for (size_t i = 0; i < centres.size(); i += stride) {
    if (!centres.source_lines.empty()) thinned.source_lines.push_back(centres.source_lines[i]);
    if (!centres.normals.empty()) thinned.normals.push_back(centres.normals[i]);
  }
  LogDebug("probe compensation for the registration: one centre in ", stride, " of ",
           centres.size(), ", ", thinned.size(), " in all");
  return metrology::CompensateProbeWithJetNormals(thinned, probe_radius_mm, jo);
}

// ---- 3. Registration against a fixture ------------------------------------------------------

// True when most of the measured points (a subsample of at most 400), carried into the design
// frame by the fixture, lie over the design's face and within 2 mm of it.
bool FixtureOverlapsDesign(const ExactSurface& design, const std::vector<Vec3>& points,
                           const Rigid3d& design_from_machine) {
  if (points.empty()) return false;
  const size_t stride = std::max<size_t>(1, points.size() / 400);
  std::vector<Vec3> queries;
  for (size_t i = 0; i < points.size(); i += stride) queries.push_back(design_from_machine * points[i]);
  const std::vector<FootPoint> feet = design.ProjectAll(queries);
  size_t near = 0;
  for (const FootPoint& f : feet)
    if (f.converged && f.inside && std::abs(f.signed_distance_mm) < 2.0) ++near;
  return 2 * near > feet.size();
}

// Of the poses a half-turn-symmetric design cannot tell apart (D and Rz(pi) D), the one whose
// placement against the fixture turns least about z: the made lens's pose.
Rigid3d NearestToFixture(const Rigid3d& design_from_measurement, const Rigid3d& design_from_machine) {
  const Rigid3d half_turn = Rigid3d::FromAxisAngle(Vec3::UnitZ(), M_PI, Vec3::Zero());
  const Rigid3d flipped = half_turn * design_from_measurement;
  auto twist = [&](const Rigid3d& d) {
    return std::abs(TwistAboutZRad(design_from_machine * d.Inverse()));
  };
  return twist(flipped) < twist(design_from_measurement) ? flipped : design_from_measurement;
}

// ---- 4. Deviation rounds ---------------------------------------------------------------------

std::vector<uint8_t> LocalOutliers(const std::vector<Vec3>& positions,
                                   const std::vector<double>& deviation_um, double sigmas,
                                   double floor_um) {
  constexpr int kNeighbours = 8;
  std::vector<size_t> valid;
  std::vector<Vec3> pos;
  for (size_t i = 0; i < positions.size(); ++i)
    if (std::isfinite(deviation_um[i])) {
      valid.push_back(i);
      pos.push_back(positions[i]);
    }
  std::vector<uint8_t> outlier(positions.size(), 0);
  if (valid.size() <= kNeighbours) return outlier;
  NeighborIndex index(pos);
  std::vector<double> local(valid.size());
  ParallelFor(valid.size(), [&](size_t begin, size_t end) {
    std::vector<double> ring;
    for (size_t v = begin; v < end; ++v) {
      const auto nn = index.Nearest(pos[v], kNeighbours + 1);
      ring.clear();
      for (size_t j = 1; j < nn.size(); ++j) ring.push_back(deviation_um[valid[nn[j]]]);
      local[v] = deviation_um[valid[v]] - Median(ring);
    }
  });
  const double med = Median(local);
  std::vector<double> absdev(local.size());
  for (size_t v = 0; v < local.size(); ++v) absdev[v] = std::abs(local[v] - med);
  const double limit = std::max(sigmas * kMadToSigma * Median(absdev), floor_um);
  for (size_t v = 0; v < local.size(); ++v) outlier[valid[v]] = std::abs(local[v] - med) > limit;
  return outlier;
}

bool DeviationField::Used(size_t i) const {
  return std::isfinite(deviation_um[i]) && in_aperture[i] && !is_outlier[i];
}

double DeviationField::OnDesignFraction() const {
  if (deviation_um.empty()) return 0.0;
  size_t on = 0;
  for (double d : deviation_um) on += std::isfinite(d);
  return static_cast<double>(on) / static_cast<double>(deviation_um.size());
}

DeviationField DeviationAtPose(const ExactSurface& design, const std::vector<Vec3>& centres,
                               const Rigid3d& design_from_measurement,
                               const DeviationOptions& options) {
  const size_t n = centres.size();
  DeviationField f;
  f.design_from_measurement = design_from_measurement;
  std::vector<Vec3> centres_design(n);
  for (size_t i = 0; i < n; ++i) centres_design[i] = design_from_measurement * centres[i];
  f.feet = design.ProjectAll(centres_design);
  f.surface_design.resize(n);
  f.deviation_um.assign(n, kNaN);
  f.is_outlier.assign(n, 0);
  f.in_aperture.assign(n, 0);
  const double radius = options.probe_radius_mm;
  // A raster laid out on the aperture puts points on its edge; 10 um of slack keeps them inside
  // whatever the last micrometres of the fitted pose.
  constexpr double kEdgeSlackMm = 0.01;
  const double aperture_r = 0.5 * options.aperture_diameter_mm + kEdgeSlackMm;
  for (size_t i = 0; i < n; ++i) {
    const FootPoint& foot = f.feet[i];
    // The touched point lies one ball radius below the centre along the design normal at the
    // centre's foot point; its distance to the design is the centre's minus the radius.
    f.surface_design[i] = centres_design[i] - radius * foot.normal;
    if (foot.converged && foot.inside) f.deviation_um[i] = (foot.signed_distance_mm - radius) * 1e3;
    f.in_aperture[i] = options.aperture_diameter_mm <= 0 ||
                       f.surface_design[i].head<2>().norm() <= aperture_r;
  }
  return f;
}

DeviationField RunDeviationRounds(const ExactSurface& design, const std::vector<Vec3>& centres,
                                  const Rigid3d& start, const DeviationOptions& options,
                                  const std::string& path) {
  registration::ExactRefinementOptions lsq = options.fit;
  lsq.robust_kernel = registration::RobustKernel::kNone;  // the ideal fit of the good points
  DeviationField field = DeviationAtPose(design, centres, start, options);
  std::vector<uint8_t> outliers;
  registration::ExactRefinementResult fit;
  int rounds = 0;
  for (int round = 0; round < options.max_rounds; ++round) {
    if (field.OnDesignFraction() < 0.5)
      throw InvalidInputError(Str(path, ": only ", Percent(field.OnDesignFraction()),
                                  " of the points lie on the design after registration: the "
                                  "measurement does not match this design"));
    const std::vector<uint8_t> now = LocalOutliers(field.surface_design, field.deviation_um,
                                                   options.outlier_sigmas, options.outlier_floor_um);
    if (round > 0 && now == outliers) break;
    outliers = now;
    field.is_outlier = outliers;
    std::vector<Vec3> fit_points;
    const Rigid3d measurement_from_design = field.design_from_measurement.Inverse();
    for (size_t i = 0; i < field.size(); ++i)
      if (field.Used(i)) fit_points.push_back(measurement_from_design * field.surface_design[i]);
    fit = registration::RefineExact(design, fit_points, field.design_from_measurement, lsq);
    ++rounds;
    field = DeviationAtPose(design, centres, fit.design_from_measurement, options);
  }
  field.is_outlier = outliers;
  field.fit = fit;
  field.rounds = rounds;
  return field;
}

// ---- 5. Coverage and plausibility ------------------------------------------------------------

Coverage ComputeCoverage(const std::vector<Vec2>& xy_mm, const CoverageOptions& options) {
  Coverage c;
  c.aperture_mm = options.aperture_mm;
  c.min_fraction = options.min_fraction;
  const double r = 0.5 * options.aperture_mm;
  c.aperture_area_mm2 = M_PI * r * r;
  if (!(r > 0) || xy_mm.size() < 5) return c;
  std::vector<Vec3> points;
  points.reserve(xy_mm.size());
  for (const Vec2& p : xy_mm) points.emplace_back(p.x(), p.y(), 0.0);
  NeighborIndex index(points);
  c.spacing_mm = options.spacing_mm;
  if (!(c.spacing_mm > 0)) {
    // The point spacing: the median distance to the 4th nearest neighbour. On a raster or a hex
    // pattern that is the step; on a spiral the distance across its arms (when they are less than
    // twice the step along them apart); on random points it covers 97 % of a uniformly sampled
    // area (a plain nearest-neighbour distance would cover half of it).
    std::vector<double> fourth(points.size());
    ParallelFor(points.size(), [&](size_t begin, size_t end) {
      std::vector<double> d2;
      for (size_t i = begin; i < end; ++i) {
        index.Nearest(points[i], 5, &d2);
        fourth[i] = std::sqrt(d2.back());
      }
    });
    c.spacing_mm = Median(fourth);
  }
  // Samples on a regular grid over the disk; each is covered when a point lies within the
  // spacing. The grid is at least 200 samples across and finer than half the spacing (up to 600
  // across, 0.28 M samples), so the fraction is good to a fraction of a per cent.
  const int across = std::clamp(static_cast<int>(std::ceil(2.0 * r / (0.5 * c.spacing_mm))),
                                200, 600);
  const double step = 2.0 * r / across;
  const double reach2 = c.spacing_mm * c.spacing_mm;
  std::vector<size_t> inside(static_cast<size_t>(across), 0), covered(static_cast<size_t>(across), 0);
  ParallelFor(static_cast<size_t>(across), [&](size_t begin, size_t end) {
    std::vector<double> d2;
    for (size_t row = begin; row < end; ++row) {
      const double y = -r + (static_cast<double>(row) + 0.5) * step;
      for (int col = 0; col < across; ++col) {
        const double x = -r + (col + 0.5) * step;
        if (x * x + y * y > r * r) continue;
        ++inside[row];
        index.Nearest(Vec3(x, y, 0.0), 1, &d2);
        if (!d2.empty() && d2[0] <= reach2) ++covered[row];
      }
    }
  });
  size_t n_inside = 0, n_covered = 0;
  for (size_t row = 0; row < inside.size(); ++row) n_inside += inside[row], n_covered += covered[row];
  c.fraction = n_inside ? static_cast<double>(n_covered) / static_cast<double>(n_inside) : 0.0;
  c.covered_area_mm2 = c.fraction * c.aperture_area_mm2;
  c.sufficient = c.fraction >= options.min_fraction;
  return c;
}

double SymmetryRadiusMm(const CheckInputs& in) { return 0.4 * in.aperture_mm; }

PlacementOptions PlacementOptionsFor(const CheckOptions& o, const CheckInputs& in) {
  PlacementOptions p;
  p.prp_mm = in.prp_mm;
  p.symmetry_radius_mm = SymmetryRadiusMm(in);
  p.refractive_index = o.refractive_index;
  if (!(o.axis_deg == 0.0)) p.axis_limit_deg = o.axis_deg;  // NaN: off; 0: the ANSI table
  p.prism_limit_dpt = o.prism_dpt;
  p.decentration_limit_mm = o.decentration_mm;
  p.thickness_limit_mm = o.thickness_mm;
  return p;
}

Plausibility CheckPlausibility(const DeviationField& field, double aperture_mm,
                               bool check_origin) {
  Plausibility p;
  p.on_design_fraction = field.OnDesignFraction();
  p.origin_limit_mm = 0.25 * 0.5 * aperture_mm;
  Vec2 sum = Vec2::Zero();
  size_t count = 0;
  for (size_t i = 0; i < field.size(); ++i)
    if (std::isfinite(field.deviation_um[i])) sum += field.surface_design[i].head<2>(), ++count;
  p.origin_offset_mm = count ? (sum / static_cast<double>(count)).norm() : kNaN;
  std::vector<std::string> why;
  if (p.on_design_fraction < kMinOnDesignFraction)
    why.push_back(Str("the fit leaves ", Percent(1.0 - p.on_design_fraction),
                      " of the points off the design (at most ",
                      Percent(1.0 - kMinOnDesignFraction), " for a lens on a measuring machine)"));
  if (check_origin && !(p.origin_offset_mm <= p.origin_limit_mm))
    why.push_back(Str("the design origin lies ", std::round(p.origin_offset_mm * 100) / 100,
                      " mm from the centre of the measured points (more than a quarter of the ",
                      0.5 * aperture_mm, " mm aperture radius)"));
  p.plausible = why.empty();
  for (size_t i = 0; i < why.size(); ++i) p.reason += (i ? "; " : "") + why[i];
  return p;
}

LensPlacement MachinePlacement(const Rigid3d& design_from_measurement) {
  const Rigid3d m = design_from_measurement.Inverse();  // measurement_from_design
  LensPlacement p;
  p.decentration_mm = m.translation.head<2>();
  p.decentration_norm_mm = p.decentration_mm.norm();
  const Vec3 axis = m.rotation * Vec3::UnitZ();
  p.tilt_arcmin = std::acos(std::clamp(axis.z(), -1.0, 1.0)) * 180.0 / M_PI * 60.0;
  p.rotation_about_axis_deg = TwistAboutZRad(m) * 180.0 / M_PI;
  return p;
}

// ---- 6. Statistics and form ------------------------------------------------------------------

OutsideJudgedArea OutsideJudgedAreaOf(const DeviationField& field, double pv_limit_um,
                                      double aperture_mm, const std::string& aperture_source) {
  OutsideJudgedArea out;
  double lo = kNaN, hi = kNaN, outside_max = kNaN;
  for (size_t i = 0; i < field.size(); ++i) {
    const double d = field.deviation_um[i];
    if (!std::isfinite(d) || field.is_outlier[i]) continue;
    lo = std::isnan(lo) ? d : std::min(lo, d);
    hi = std::isnan(hi) ? d : std::max(hi, d);
    if (field.in_aperture[i]) continue;
    ++out.count;
    outside_max = std::isnan(outside_max) ? std::abs(d) : std::max(outside_max, std::abs(d));
  }
  out.max_abs_deviation_um = outside_max;
  out.pv_all_um = hi - lo;
  if (out.count > 0 && std::isfinite(pv_limit_um) && out.pv_all_um > pv_limit_um)
    out.warning = Str(out.count, " measured points lie outside the judged ", aperture_mm,
                      " mm aperture (from ", aperture_source, ") and reach ",
                      Fixed(outside_max, 2), " um; over every point the PV is ",
                      Fixed(out.pv_all_um, 2), " um, above the ", pv_limit_um,
                      " um PV limit: check that the aperture is the one the QC plan judges");
  return out;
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
  Eigen::MatrixXd a(n, 4);
  Eigen::VectorXd b(n);
  double r_max = 0;
  for (size_t i = 0; i < n; ++i) {
    const double x = positions[i].x(), y = positions[i].y();
    a.row(static_cast<Eigen::Index>(i)) << 1.0, x, y, x * x + y * y;
    b(static_cast<Eigen::Index>(i)) = deviation_um[i];
    r_max = std::max(r_max, positions[i].head<2>().norm());
  }
  const Eigen::Vector4d c = a.colPivHouseholderQr().solve(b);
  const Eigen::VectorXd rest = b - a * c;
  form.aperture_radius_mm = r_max;
  form.sagitta_error_um = c(3) * r_max * r_max;
  form.irregularity_pv_um = rest.maxCoeff() - rest.minCoeff();
  form.irregularity_rms_um = std::sqrt(rest.squaredNorm() / static_cast<double>(rest.size()));
  return form;
}

FormLanguage ComputeFormLanguage(const std::vector<Vec3>& positions,
                                 const std::vector<double>& deviation_um, double radius_mm,
                                 int zernike_order) {
  FormLanguage f;
  std::vector<Vec2> xy;
  xy.reserve(positions.size());
  for (const Vec3& p : positions) xy.push_back(p.head<2>());
  try {
    ZernikeFitOptions zo;
    zo.order = zernike_order;
    zo.radius_mm = radius_mm;
    f.zernike = FitZernike(xy, deviation_um, zo);
    Iso10110Options io;
    io.radius_mm = f.zernike->radius_mm;
    f.iso10110 = ComputeIso10110Figures(xy, deviation_um, io);
  } catch (const InvalidInputError& e) {
    f.note = e.what();
  }
  return f;
}

// ---- 7. Surface power ------------------------------------------------------------------------

PowerSites BinPowerSites(const std::vector<Vec3>& points, double cell_mm) {
  PowerSites out;
  out.site_of.resize(points.size());
  std::unordered_map<int64_t, uint32_t> best;  // cell -> point nearest its centre
  std::vector<int64_t> key(points.size());
  for (uint32_t g = 0; g < points.size(); ++g) {
    const int64_t cx = static_cast<int64_t>(std::floor(points[g].x() / cell_mm));
    const int64_t cy = static_cast<int64_t>(std::floor(points[g].y() / cell_mm));
    key[g] = (cx << 32) ^ (cy & 0xffffffff);
    const Vec2 centre((static_cast<double>(cx) + 0.5) * cell_mm,
                      (static_cast<double>(cy) + 0.5) * cell_mm);
    auto [it, inserted] = best.try_emplace(key[g], g);
    if (!inserted && (points[g].head<2>() - centre).squaredNorm() <
                         (points[it->second].head<2>() - centre).squaredNorm())
      it->second = g;
  }
  for (const auto& [cell, g] : best) out.sites.push_back(g);
  std::sort(out.sites.begin(), out.sites.end());  // index order: independent of the hash map
  for (uint32_t q = 0; q < out.sites.size(); ++q) best[key[out.sites[q]]] = q;  // cell -> site
  for (uint32_t g = 0; g < points.size(); ++g) out.site_of[g] = best.at(key[g]);
  return out;
}

PowerField ComputePowerDeviation(const ExactSurface& design, const DeviationField& field,
                                 const PowerOptions& options) {
  const size_t n = field.size();
  PowerField p;
  for (auto* v : {&p.design_mean_sphere_dpt, &p.design_cylinder_dpt,
                  &p.design_fitted_mean_sphere_dpt, &p.design_fitted_cylinder_dpt,
                  &p.measured_mean_sphere_dpt,
                  &p.measured_cylinder_dpt, &p.mean_sphere_deviation_dpt,
                  &p.cylinder_deviation_dpt, &p.j0_deviation_dpt, &p.j45_deviation_dpt})
    v->assign(n, kNaN);
  p.in_power_zone.assign(n, 0);
  // The fits use every good point (on the design, not an outlier), in or out of the aperture.
  std::vector<size_t> good_index;
  std::vector<Vec3> good_points, design_under;
  double r_max = 0;
  for (size_t i = 0; i < n; ++i) {
    if (!std::isfinite(field.deviation_um[i]) || field.is_outlier[i]) continue;
    good_index.push_back(i);
    good_points.push_back(field.surface_design[i]);
    design_under.push_back(field.feet[i].position);
    if (field.in_aperture[i]) r_max = std::max(r_max, field.surface_design[i].head<2>().norm());
  }
  if (good_points.empty()) return p;
  // Power deviation compares like with like: the same jet operator (same neighbourhoods, same
  // smoothing) on the measured points and on the exact design points under them, so the fit's
  // own smoothing of a fast-varying design (a progressive corridor's flanks) cancels and what
  // remains is the surface's error. The design map itself shows the analytic power.
  metrology::JetOptions jo;
  jo.k = options.jet_k;
  jo.towards = Vec3::UnitZ();
  jo.radius_mm = options.radius_mm;
  jo.max_points = std::max(jo.k, 150);
  const PowerSites sites = BinPowerSites(good_points, options.site_mm);
  p.sites = sites.sites.size();
  // One neighbourhood per site, chosen on the measured points, for both fits.
  metrology::PairedJets jets =
      metrology::JetCurvatureAtPaired(good_points, design_under, sites.sites, jo);
  const std::vector<SurfaceCurvature> measured = std::move(jets.first);
  const std::vector<SurfaceCurvature> design_jet = std::move(jets.second);
  // Per point (the design's exact curvature under each is an evaluation of the surface: in
  // parallel, each index written by one thread), then the zone in index order.
  ParallelFor(good_index.size(), [&](size_t begin, size_t end) {
    for (size_t g = begin; g < end; ++g) {
      const size_t i = good_index[g];
      const uint32_t q = sites.site_of[g];
      const double index = options.refractive_index;
      const SurfacePower pd = PowerFromCurvature(design.Curvature(field.feet[i].uv), index);
      const SurfacePower pm = PowerFromCurvature(measured[q], index);
      const SurfacePower pj = PowerFromCurvature(design_jet[q], index);
      p.design_mean_sphere_dpt[i] = pd.mean_sphere_dpt;
      p.design_cylinder_dpt[i] = pd.cylinder_dpt;
      p.design_fitted_mean_sphere_dpt[i] = pj.mean_sphere_dpt;
      p.design_fitted_cylinder_dpt[i] = pj.cylinder_dpt;
      p.measured_mean_sphere_dpt[i] = pm.mean_sphere_dpt;
      p.measured_cylinder_dpt[i] = pm.cylinder_dpt;
      p.mean_sphere_deviation_dpt[i] = pm.mean_sphere_dpt - pj.mean_sphere_dpt;
      const PowerError e = VectorDifference(ToPowerVector(pm), ToPowerVector(pj));
      p.j0_deviation_dpt[i] = e.delta.j0_dpt;
      p.j45_deviation_dpt[i] = e.delta.j45_dpt;
      p.cylinder_deviation_dpt[i] = e.cylinder_error_dpt;
    }
  });
  std::vector<double> ds, dc;
  for (size_t g = 0; g < good_index.size(); ++g) {
    const size_t i = good_index[g];
    if (sites.sites[sites.site_of[g]] == g && field.in_aperture[i] &&
        field.surface_design[i].head<2>().norm() <= options.zone_fraction * r_max &&
        std::isfinite(p.mean_sphere_deviation_dpt[i]) &&
        std::isfinite(p.cylinder_deviation_dpt[i])) {  // NaN: no jet fit (degenerate patch)
      p.in_power_zone[i] = 1;
      ds.push_back(p.mean_sphere_deviation_dpt[i]);
      dc.push_back(p.cylinder_deviation_dpt[i]);
      p.zone_positions.push_back(field.surface_design[i]);
    }
  }
  p.zone_mean_sphere_dpt = ds;
  PowerStats& ps = p.stats;
  ps.count = ds.size();
  auto summarise = [](const std::vector<double>& v, double& max_abs, double& rms, double& mean,
                      double& p95) {
    if (v.empty()) return;
    max_abs = rms = mean = 0;
    std::vector<double> a;
    for (double x : v) max_abs = std::max(max_abs, std::abs(x)), rms += x * x, mean += x,
                       a.push_back(std::abs(x));
    rms = std::sqrt(rms / static_cast<double>(v.size()));
    mean /= static_cast<double>(v.size());
    p95 = Quantile(a, 0.95);
  };
  summarise(ds, ps.mean_sphere_max_abs_dpt, ps.mean_sphere_rms_dpt, ps.mean_sphere_mean_dpt,
            ps.mean_sphere_p95_abs_dpt);
  summarise(dc, ps.cylinder_max_abs_dpt, ps.cylinder_rms_dpt, ps.cylinder_mean_dpt,
            ps.cylinder_p95_abs_dpt);
  return p;
}

PowerStats NoiseOnlyPowerStats(const ExactSurface& design, const DeviationField& field,
                               const PowerOptions& options, double noise_um) {
  if (!(noise_um > 0) || !std::isfinite(noise_um)) return {};
  DeviationField noise = field;
  std::mt19937_64 rng(0x5eed);
  std::normal_distribution<double> gauss(0.0, noise_um);
  for (size_t i = 0; i < noise.size(); ++i) {
    if (!std::isfinite(field.deviation_um[i])) continue;
    const double d = gauss(rng);
    noise.surface_design[i] = field.feet[i].position + d * 1e-3 * field.feet[i].normal;
    noise.deviation_um[i] = d;
  }
  return ComputePowerDeviation(design, noise, options).stats;
}

namespace {

// The zones' sites: the reference-point operator on a `step_mm` grid over the zone discs around
// DRP and NRP (the noise-debiased cylinder error of each, so that a zone's maximum is not the
// noise's).
SiteErrors ZoneSites(const ReferencePoints& points, const PointPowerInput& input,
                     const ReferencePowerOptions& options, double step_mm) {
  std::vector<Vec2> xy;
  const double r = options.zone_radius_mm;
  const int n = static_cast<int>(std::floor(r / step_mm));
  for (const std::optional<Vec2>& centre : {points.drp_mm, points.nrp_mm}) {
    if (!centre) continue;
    for (int i = -n; i <= n; ++i)
      for (int j = -n; j <= n; ++j) {
        const Vec2 d(i * step_mm, j * step_mm);
        if (d.squaredNorm() <= r * r) xy.push_back(*centre + d);
      }
  }
  // Only points within a fit's reach of a zone can enter its fits: the others are left out once
  // here rather than passed over by every fit (a scan has millions).
  const double reach = r + options.point_radius_mm;
  std::vector<Vec3> near_measured, near_feet;
  for (size_t i = 0; i < input.measured->size(); ++i) {
    const Vec2 p = (*input.measured)[i].head<2>();
    for (const std::optional<Vec2>& centre : {points.drp_mm, points.nrp_mm})
      if (centre && (p - *centre).squaredNorm() <= reach * reach) {
        near_measured.push_back((*input.measured)[i]);
        near_feet.push_back((*input.design_feet)[i]);
        break;
      }
  }
  const PointPowerInput near{&near_measured, &near_feet, input.design, input.refractive_index};
  std::vector<PointPower> fits(xy.size());
  ParallelFor(xy.size(), [&](size_t begin, size_t end) {
    for (size_t k = begin; k < end; ++k) fits[k] = PowerAtPoint("site", xy[k], near, options);
  });
  SiteErrors s;
  for (const PointPower& p : fits) {
    if (!p.fitted) continue;
    s.xy_mm.push_back(p.xy_mm);
    s.mean_sphere_error_dpt.push_back(p.error.mean_sphere_error_dpt);
    s.j0_error_dpt.push_back(p.error.delta.j0_dpt);
    s.j45_error_dpt.push_back(p.error.delta.j45_dpt);
    s.cylinder_error_dpt.push_back(p.error.cylinder_error_dpt);
  }
  return s;
}

}  // namespace

ReferencePowerResult ComputeReferencePower(const ReferencePoints& points,
                                           const ExactSurface& design, const DeviationField& field,
                                           double refractive_index,
                                           const ReferencePowerOptions& options,
                                           std::optional<reports::CorridorProfile>* corridor,
                                           double half_span_mm) {
  std::vector<Vec3> good, feet;
  for (size_t i = 0; i < field.size(); ++i)
    if (std::isfinite(field.deviation_um[i]) && !field.is_outlier[i]) {
      good.push_back(field.surface_design[i]);
      feet.push_back(field.feet[i].position);
    }
  const PointPowerInput input{&good, &feet, &design, refractive_index};
  const SiteErrors sites = ZoneSites(points, input, options, 1.0);
  ReferencePowerResult result = EvaluateReferencePoints(points, input, sites, options);
  if (corridor && options.lens_type == LensType::kProgressive && (points.fc_mm || points.drp_mm) &&
      half_span_mm > 0)
    *corridor = CorridorProfileOf(result, input, -half_span_mm, half_span_mm, 0.5);
  return result;
}

// ---- 8. Uncertainty --------------------------------------------------------------------------

double LocalNoise(const std::vector<Vec3>& positions, const std::vector<double>& values, int k) {
  if (positions.size() < static_cast<size_t>(k + 1)) return kNaN;
  NeighborIndex index(positions);
  std::vector<double> diffs(positions.size());
  ParallelFor(positions.size(), [&](size_t begin, size_t end) {
    for (size_t i = begin; i < end; ++i) {
      const auto nn = index.Nearest(positions[i], k + 1);
      double sum = 0;
      for (size_t j = 1; j < nn.size(); ++j) sum += values[nn[j]];
      diffs[i] = values[i] - sum / static_cast<double>(nn.size() - 1);
    }
  });
  const double med = Median(diffs);
  std::vector<double> dev(diffs.size());
  for (size_t i = 0; i < diffs.size(); ++i) dev[i] = std::abs(diffs[i] - med);
  return kMadToSigma * Median(dev) / std::sqrt(1.0 + 1.0 / k);
}

double RegistrationUncertaintyUm(const DeviationField& field) {
  // Effect of the pose uncertainty on each deviation: d = n . (omega x p + t).
  double var = 0;
  size_t count = 0;
  for (size_t i = 0; i < field.size(); ++i) {
    if (!field.Used(i)) continue;
    const Vec3& p = field.surface_design[i];
    const Vec3& nn = field.feet[i].normal;
    Eigen::Matrix<double, 6, 1> j;
    j << p.cross(nn), nn;
    var += j.dot(field.fit.covariance * j);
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

// ---- 9. Verdict ------------------------------------------------------------------------------

std::vector<Criterion> JudgeTolerances(const Tolerances& tol, const CheckResult& r) {
  std::vector<Criterion> out;
  const size_t points = r.deviation.count, sites = r.power.count;
  if (std::isfinite(tol.pv_um))
    out.push_back(Judge("pv_um", r.deviation.pv_um, tol.pv_um, r.uncertainty_um, points,
                        kMinFormPoints));
  if (std::isfinite(tol.rms_um))
    out.push_back(Judge("rms_um", r.deviation.rms_um, tol.rms_um, r.rms_uncertainty_um, points,
                        kMinFormPoints));
  // A power P95 the noise alone could bring to its limit is not the lens's (issue 33.2).
  auto power = [&](const char* name, double value, double noise_p95, double limit) {
    Criterion c = Judge(name, value, limit, r.power_uncertainty_dpt, sites, kMinPowerSites);
    const double u = r.power_uncertainty_dpt;
    // The part of the P95 beyond the noise's, combined in quadrature (noise and error add as
    // independent vectors): an error that alone exceeds limit + U fails whatever the noise.
    const double beyond_noise = std::sqrt(std::max(0.0, value * value - noise_p95 * noise_p95));
    if (c.verdict == Verdict::kPass || !std::isfinite(noise_p95) || !(noise_p95 >= limit - u) ||
        beyond_noise > limit + u)
      return c;
    c.verdict = Verdict::kIndeterminate;
    c.note = Str("too noisy to judge power: the measurement's noise alone (", Fixed(r.noise_um, 2),
                 " um) gives a P95 of ", Fixed(noise_p95, 3), " D against the ", limit,
                 " D limit; remeasure, or a larger power radius");
    return c;
  };
  if (std::isfinite(tol.mean_sphere_dpt))
    out.push_back(power("mean_sphere_dpt", r.power.mean_sphere_p95_abs_dpt,
                        r.noise_power.mean_sphere_p95_abs_dpt, tol.mean_sphere_dpt));
  if (std::isfinite(tol.cylinder_dpt))
    out.push_back(power("cylinder_dpt", r.power.cylinder_p95_abs_dpt,
                        r.noise_power.cylinder_p95_abs_dpt, tol.cylinder_dpt));
  return out;
}

std::vector<std::string> VerdictGates(const CheckResult& r, const Plausibility& plausibility) {
  std::vector<std::string> gates;
  if (r.criteria.empty()) gates.push_back("no criterion enabled");
  if (!r.coverage.sufficient)
    gates.push_back(Str("the measured points cover ", Percent(r.coverage.fraction), " of the ",
                        r.coverage.aperture_mm, " mm clear aperture (from ",
                        r.coverage.aperture_source, "; a verdict needs ",
                        Percent(r.coverage.min_fraction),
                        "): measure the whole aperture, or give the QC plan's clear aperture "
                        "with --aperture-mm (or the point file's aperture_mm comment)"));
  if (!plausibility.plausible) gates.push_back("implausible registration: " + plausibility.reason);
  if (!r.registration.converged)
    gates.push_back("registration did not converge: " + r.registration.termination);
  return gates;
}

void DecideVerdict(const std::vector<std::string>& gates, CheckResult& r) {
  r.verdict = CombineCriteria(r.criteria);
  std::vector<std::string> why = gates;
  if (!gates.empty()) r.verdict = Verdict::kIndeterminate;
  for (const Criterion& c : r.criteria)
    if (c.verdict != Verdict::kPass) why.push_back(Describe(c));
  r.reason.clear();
  for (size_t i = 0; i < why.size(); ++i) r.reason += (i ? "; " : "") + why[i];
  if (r.reason.empty()) r.reason = "all criteria met outside their guard bands";
}

}  // namespace lensqc::qc
