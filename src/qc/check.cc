#include "qc/check.h"

#include <openssl/evp.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <future>
#include <nlohmann/json.hpp>
#include <numeric>
#include <unordered_map>

#include "core/errors.h"
#include "core/input_file.h"
#include "core/log.h"
#include "core/power.h"
#include "core/timer.h"
#include "metrology/jet_curvature.h"
#include "metrology/neighbors.h"
#include "metrology/probe.h"
#include "qc/json_io.h"
#include "qc/options.h"
#include "registration/exact_refinement.h"
#include "render/depth_renderer.h"
#include "render/egl_context.h"

namespace lensqc::qc {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

double Median(std::vector<double> v) {
  if (v.empty()) return kNaN;
  const size_t m = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + m, v.end());
  return v[m];
}

bool LimitSet(double limit) { return std::isfinite(limit); }

// Sorted copy's value at quantile q in [0, 1] (nearest rank).
double Quantile(std::vector<double> v, double q) {
  if (v.empty()) return kNaN;
  std::sort(v.begin(), v.end());
  const size_t i = std::min(v.size() - 1, static_cast<size_t>(std::ceil(q * v.size())) - (q > 0));
  return v[i];
}

// Local noise: each value against the mean of its k nearest neighbours (by position), robustly.
// A smooth form error (tilt, sphere, a bump wider than the spacing) cancels in the difference.
double LocalNoise(const std::vector<Vec3>& positions, const std::vector<double>& values, int k) {
  if (positions.size() < static_cast<size_t>(k + 1)) return kNaN;
  metrology::NeighborIndex index(positions);
  std::vector<double> diffs(positions.size());
  metrology::ParallelFor(positions.size(), [&](size_t begin, size_t end) {
    for (size_t i = begin; i < end; ++i) {
      const auto nn = index.Nearest(positions[i], k + 1);
      double sum = 0;
      for (size_t j = 1; j < nn.size(); ++j) sum += values[nn[j]];
      diffs[i] = values[i] - sum / (nn.size() - 1);
    }
  });
  const double med = Median(diffs);
  std::vector<double> dev(diffs.size());
  for (size_t i = 0; i < diffs.size(); ++i) dev[i] = std::abs(diffs[i] - med);
  return 1.4826 * Median(dev) / std::sqrt(1.0 + 1.0 / k);
}

// Gross outliers are points that disagree with their own neighbourhood: a probe spike, dust, a
// scratch, not a smooth form error. Each deviation is compared with the median of its 8 nearest
// neighbours; a point is an outlier where that local residual exceeds `sigmas` robust standard
// deviations of all local residuals and `floor_um`. A smooth bump wider than the point spacing
// stays in (its local residual is its curvature times the spacing squared, a fraction of a um);
// a cluster of outliers larger than half a neighbourhood is not caught by this rule.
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
  metrology::NeighborIndex index(pos);
  std::vector<double> local(valid.size());
  metrology::ParallelFor(valid.size(), [&](size_t begin, size_t end) {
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
  const double limit = std::max(sigmas * 1.4826 * Median(absdev), floor_um);
  for (size_t v = 0; v < local.size(); ++v) outlier[valid[v]] = std::abs(local[v] - med) > limit;
  return outlier;
}

LensPlacement PlacementOf(const Rigid3d& design_from_measurement) {
  const Rigid3d m = design_from_measurement.Inverse();  // measurement_from_design
  LensPlacement p;
  p.decentration_mm = m.translation.head<2>();
  p.decentration_norm_mm = p.decentration_mm.norm();
  const Vec3 axis = m.rotation * Vec3::UnitZ();
  p.tilt_arcmin = std::acos(std::clamp(axis.z(), -1.0, 1.0)) * 180.0 / M_PI * 60.0;
  // Swing-twist decomposition: the twist about z is the quaternion's (w, z) part.
  const Eigen::Quaterniond q = m.rotation.normalized();
  double twist = 2.0 * std::atan2(q.z(), q.w()) * 180.0 / M_PI;
  while (twist > 180.0) twist -= 360.0;
  while (twist <= -180.0) twist += 360.0;
  p.rotation_about_axis_deg = twist;
  return p;
}

Criterion Judge(const std::string& name, double value, double limit, double u) {
  Criterion c{name, value, limit, u, Verdict::kPass};
  if (value > limit + u) c.verdict = Verdict::kFail;
  else if (value > limit - u) c.verdict = Verdict::kIndeterminate;
  return c;
}

// State of one deviation pass at a pose.
struct Pass {
  std::vector<Vec3> surface_design;     // compensated points in the design frame
  std::vector<FootPoint> feet;          // of the compensated points
  std::vector<double> deviation_um;     // NaN off the design
};

}  // namespace

const char* ToString(Verdict v) {
  switch (v) {
    case Verdict::kPass: return "pass";
    case Verdict::kFail: return "fail";
    case Verdict::kIndeterminate: return "indeterminate";
    case Verdict::kError: return "error";
  }
  return "error";
}

registration::LensRegistrationOptions DefaultCheckRegistration() {
  registration::LensRegistrationOptions o;
  o.depth_buffer.chords_mm = {0.05, 0.01, 0.002};
  o.depth_buffer.pixels = {128, 256, 512};
  return o;
}

void Tolerances::Validate() const {
  // The table checks whole options; the other fields keep their (valid) defaults.
  CheckOptions o;
  o.tolerances = *this;
  ValidateOptionTable(o);
}

void CheckOptions::Validate() const {
  if (design_path.empty()) throw InvalidInputError("check: no design file given");
  if (measured_path.empty()) throw InvalidInputError("check: no measurement file given");
  ValidateOptionTable(*this);
  registration.Validate();  // rules between fields (a bobyqa box larger than its first step)
}

ToleranceFile ReadToleranceFile(const std::filesystem::path& path, const Tolerances& defaults) {
  CheckOptions o;
  o.tolerances = defaults;
  ApplyToleranceFile(path, o);
  return ToleranceFile{o.tolerances, o.uncertainty_um, o.power_uncertainty_dpt};
}

namespace {
// Lower-case hex of a digest.
std::string HexDigest(const unsigned char* digest, unsigned int len) {
  static const char* hex = "0123456789abcdef";
  std::string out;
  for (unsigned int i = 0; i < len; ++i) {
    out += hex[digest[i] >> 4];
    out += hex[digest[i] & 15];
  }
  return out;
}
}  // namespace

std::string Sha256File(const std::filesystem::path& path) {
  std::ifstream in = OpenForReading(path);
  std::unique_ptr<EVP_MD_CTX, decltype(&EVP_MD_CTX_free)> ctx(EVP_MD_CTX_new(), EVP_MD_CTX_free);
  if (!ctx || EVP_DigestInit_ex(ctx.get(), EVP_sha256(), nullptr) != 1)
    throw IoError("SHA-256 is not available");
  std::vector<char> buffer(1 << 16);
  while (in) {
    in.read(buffer.data(), static_cast<std::streamsize>(buffer.size()));
    if (in.gcount() > 0) EVP_DigestUpdate(ctx.get(), buffer.data(), static_cast<size_t>(in.gcount()));
  }
  if (in.bad()) throw IoError(path.string() + ": read error");
  unsigned char digest[EVP_MAX_MD_SIZE];
  unsigned int len = 0;
  EVP_DigestFinal_ex(ctx.get(), digest, &len);
  return HexDigest(digest, len);
}

int ExitCode(const CheckResult& r) {
  switch (r.verdict) {
    case Verdict::kPass: return 0;
    case Verdict::kFail:
    case Verdict::kIndeterminate: return 1;
    case Verdict::kError: return 2;
  }
  return 2;
}

std::string Sha256Hex(std::string_view bytes) {
  unsigned char digest[EVP_MAX_MD_SIZE];
  unsigned int len = 0;
  if (EVP_Digest(bytes.data(), bytes.size(), digest, &len, EVP_sha256(), nullptr) != 1)
    throw IoError("SHA-256 is not available");
  return HexDigest(digest, len);
}

PreparedDesign PrepareDesign(const CheckOptions& options) {
  PreparedDesign p;
  nurbs::DesignReadOptions dro;
  dro.face = options.face;
  p.design = std::make_shared<const nurbs::Design>(nurbs::ReadDesign(options.design_path, dro));
  p.sha256 = Sha256File(options.design_path);
  if (options.registration.depth_buffer_stage)
    p.depth_levels = std::make_shared<const registration::DesignLevels>(
        registration::TessellateDesignLevels(*p.design->surface,
                                             options.registration.depth_buffer));
  return p;
}

CheckResult RunCheck(const CheckOptions& options, const PreparedDesign* prepared,
                     render::DepthRenderer* renderer) {
  CheckResult r;
  r.options = options;
  const Timer total;
  Timer stage;
  auto lap = [&](const char* name) {
    r.stage_seconds.emplace_back(name, stage.Seconds());
    stage.Restart();
  };
  try {
    options.Validate();
    r.lens_id = options.lens_id.empty() ? options.measured_path.stem().string() : options.lens_id;

    // 1. Inputs.
    // The design: read here, or shared by a batch (then read, hashed and tessellated once).
    PreparedDesign own;
    if (!prepared) {
      nurbs::DesignReadOptions dro;
      dro.face = options.face;
      own.design = std::make_shared<const nurbs::Design>(nurbs::ReadDesign(options.design_path, dro));
      own.sha256 = Sha256File(options.design_path);
      prepared = &own;
    }
    const std::shared_ptr<const nurbs::Design>& design = prepared->design;
    r.face_index = design->face_index;
    r.design_sha256 = prepared->sha256;
    // Without a batch's shared levels, tessellate the depth-buffer levels on a second thread while
    // the measurement is read, compensated and the GL context opened (they need none of it).
    std::future<registration::DesignLevels> levels_future;
    if (!prepared->depth_levels && options.registration.depth_buffer_stage)
      levels_future = std::async(std::launch::async, [&options, surface = design->surface] {
        return registration::TessellateDesignLevels(*surface, options.registration.depth_buffer);
      });
    lap("read design");
    metrology::PointSetReadOptions pro;
    pro.unit = options.units;
    metrology::PointSetReport report;
    const PointSet centres = metrology::ReadPointSet(options.measured_path, pro, &report);
    r.measurement_sha256 = Sha256File(options.measured_path);
    r.warnings = report.warnings;
    if (!report.duplicate_indices.empty())
      r.warnings.push_back(Str(report.duplicate_indices.size(), " duplicate points (first at line ",
                               report.duplicate_lines.front(), ")"));
    if (!report.far_indices.empty())
      r.warnings.push_back(Str(report.far_indices.size(),
                               " points far from the rest (first at line ",
                               report.far_lines.front(), ")"));
    r.points_read = centres.size();
    r.centres_measurement = centres.points;
    r.source_lines = centres.source_lines;
    const size_t n = centres.size();
    if (n < static_cast<size_t>(options.jet_k) + 1)
      throw InvalidInputError(Str(options.measured_path.string(), ": ", n,
                                  " points are too few for a check (at least ", options.jet_k + 1,
                                  ")"));
    metrology::RequireAreaCoverage(options.measured_path, centres.points, report.duplicate_indices.size(),
                        options.jet_k + 1);
    lap("read measurement");

    // 2. Probe compensation before registration, with normals from the points themselves
    //    (jet normals of the ball centres; the offset surface shares the surface's normals).
    metrology::JetOptions jo;
    jo.k = options.jet_k;
    PointSet surface_guess = centres;
    if (options.probe_radius_mm > 0) {
      std::vector<Vec3> normals;
      metrology::JetCurvature(centres.points, jo, &normals);
      surface_guess = metrology::CompensateProbe(centres, options.probe_radius_mm, normals);
    }
    lap("probe compensation");

    // 3. Registration: initial guess -> depth buffer -> exact refinement.
    std::unique_ptr<render::EglContext> own_context;
    std::unique_ptr<render::DepthRenderer> own_renderer;
    if (options.registration.depth_buffer_stage && !renderer) {
      try {
        own_context = std::make_unique<render::EglContext>();
        own_renderer = std::make_unique<render::DepthRenderer>(*own_context);
        renderer = own_renderer.get();
      } catch (const RenderError& e) {
        r.warnings.push_back(std::string("depth-buffer stage skipped: ") + e.what());
        LogWarning(r.warnings.back());
      }
    }
    registration::LensRegistrationOptions ro = options.registration;
    ro.depth_buffer_stage = options.registration.depth_buffer_stage && renderer;
    std::optional<registration::DesignLevels> own_levels;
    if (levels_future.valid()) own_levels = levels_future.get();
    const registration::DesignLevels* levels =
        prepared->depth_levels ? prepared->depth_levels.get() : (own_levels ? &*own_levels : nullptr);
    r.registration = registration::RegisterLens(*design->surface, surface_guess.points, ro,
                                                ro.depth_buffer_stage ? renderer : nullptr, levels);
    lap("registration");

    // 4. Deviation passes: compensate with the design normals at the current pose, find outliers,
    //    then least squares on the good points in the aperture, until the outlier set settles.
    const ExactSurface& surface = *design->surface;
    Rigid3d pose = r.registration.design_from_measurement;
    const double radius = options.probe_radius_mm;
    auto deviation_pass = [&](const Rigid3d& t) {
      Pass p;
      std::vector<Vec3> centres_design(n);
      for (size_t i = 0; i < n; ++i) centres_design[i] = t * centres.points[i];
      p.feet = surface.ProjectAll(centres_design);
      p.surface_design.resize(n);
      p.deviation_um.assign(n, kNaN);
      for (size_t i = 0; i < n; ++i) {
        const FootPoint& f = p.feet[i];
        // The touched point lies one ball radius below the centre along the design normal at the
        // centre's foot point; its distance to the design is the centre's minus the radius.
        p.surface_design[i] = centres_design[i] - radius * f.normal;
        if (f.converged && f.inside) p.deviation_um[i] = (f.signed_distance_mm - radius) * 1e3;
      }
      return p;
    };
    const double aperture_r = 0.5 * options.aperture_mm;
    std::vector<uint8_t> outlier(n, 0), in_aperture(n, 0);
    Pass pass;
    registration::ExactRefinementResult last_fit;
    registration::ExactRefinementOptions lsq = options.registration.exact;
    lsq.robust_kernel = registration::RobustKernel::kNone;  // the ideal fit of the good points
    for (int round = 0; round < 4; ++round) {
      pass = deviation_pass(pose);
      std::vector<double> good;
      for (size_t i = 0; i < n; ++i) {
        in_aperture[i] = aperture_r <= 0 || pass.surface_design[i].head<2>().norm() <= aperture_r;
        if (in_aperture[i] && std::isfinite(pass.deviation_um[i])) good.push_back(pass.deviation_um[i]);
      }
      if (good.size() < 0.5 * n)
        throw InvalidInputError(Str(
            options.measured_path.string(), ": only ", good.size(), " of ", n,
            " points lie on the design after registration: the measurement does not match this "
            "design",
            report.unit_suspect ? Str(" (its extent of ", report.extent_mm,
                                      " mm suggests a unit mix-up: check --units)")
                                : std::string()));
      const std::vector<uint8_t> now = LocalOutliers(pass.surface_design, pass.deviation_um,
                                                     options.outlier_sigmas,
                                                     options.outlier_floor_um);
      if (round > 0 && now == outlier) break;
      outlier = now;
      std::vector<Vec3> fit_points;
      const Rigid3d measurement_from_design = pose.Inverse();
      for (size_t i = 0; i < n; ++i)
        if (in_aperture[i] && !outlier[i] && std::isfinite(pass.deviation_um[i]))
          fit_points.push_back(measurement_from_design * pass.surface_design[i]);
      last_fit = registration::RefineExact(surface, fit_points, pose, lsq);
      const registration::ExactRefinementResult& refined = last_fit;
      pose = refined.design_from_measurement;
      r.registration.design_from_measurement = pose;
      r.registration.residual_rms_um = refined.residual_rms_um;
      r.registration.residual_max_abs_um = refined.residual_max_abs_um;
      r.registration.converged = r.registration.converged && refined.converged;
      if (refined.converged) {
        // The final ideal fit's covariance describes the reported pose.
        r.registration.standard_uncertainty = refined.standard_uncertainty;
        r.registration.undetermined = refined.undetermined;
      }
      if (round == 3) pass = deviation_pass(pose);
    }
    lap("deviation");

    // 5. Statistics over the aperture without outliers.
    r.surface_design = pass.surface_design;
    r.deviation_um = pass.deviation_um;
    r.is_outlier = outlier;
    r.in_aperture = in_aperture;
    std::vector<double> used;
    std::vector<Vec3> used_pos;
    double r_max = 0;
    for (size_t i = 0; i < n; ++i) {
      if (!std::isfinite(r.deviation_um[i])) {
        ++r.off_design;
        continue;
      }
      if (!in_aperture[i]) {
        ++r.outside_aperture;
        continue;
      }
      if (outlier[i]) {
        ++r.outliers;
        continue;
      }
      used.push_back(r.deviation_um[i]);
      used_pos.push_back(r.surface_design[i]);
      r_max = std::max(r_max, r.surface_design[i].head<2>().norm());
    }
    r.points_used = used.size();
    DeviationStats& s = r.deviation;
    s.count = used.size();
    double sum = 0, sum2 = 0;
    s.min_um = *std::min_element(used.begin(), used.end());
    s.max_um = *std::max_element(used.begin(), used.end());
    for (double d : used) sum += d, sum2 += d * d;
    s.mean_um = sum / used.size();
    s.rms_um = std::sqrt(sum2 / used.size());
    s.std_um = std::sqrt(std::max(0.0, sum2 / used.size() - s.mean_um * s.mean_um));
    s.pv_um = s.max_um - s.min_um;
    std::vector<double> absd;
    for (double d : used) absd.push_back(std::abs(d));
    s.p95_abs_um = Quantile(absd, 0.95);

    // Form: remove piston, tilt and a sphere term (x^2 + y^2) by least squares.
    {
      Eigen::MatrixXd a(used.size(), 4);
      Eigen::VectorXd b(used.size());
      for (size_t i = 0; i < used.size(); ++i) {
        const double x = used_pos[i].x(), y = used_pos[i].y();
        a.row(i) << 1.0, x, y, x * x + y * y;
        b(i) = used[i];
      }
      const Eigen::Vector4d c = a.colPivHouseholderQr().solve(b);
      const Eigen::VectorXd rest = b - a * c;
      r.form.aperture_radius_mm = r_max;
      r.form.sagitta_error_um = c(3) * r_max * r_max;
      r.form.irregularity_pv_um = rest.maxCoeff() - rest.minCoeff();
      r.form.irregularity_rms_um = std::sqrt(rest.squaredNorm() / rest.size());
    }
    lap("statistics");

    // 6. Surface power: measured by jet fitting over the good points in the design frame,
    //    design analytic at each point's foot point; statistics over the inner 90 % radius.
    r.design_mean_sphere_dpt.assign(n, kNaN);
    r.design_cylinder_dpt.assign(n, kNaN);
    r.measured_mean_sphere_dpt.assign(n, kNaN);
    r.measured_cylinder_dpt.assign(n, kNaN);
    r.in_power_zone.assign(n, 0);
    r.mean_sphere_deviation_dpt.assign(n, kNaN);
    r.cylinder_deviation_dpt.assign(n, kNaN);
    std::vector<size_t> good_index;
    std::vector<Vec3> good_points;
    for (size_t i = 0; i < n; ++i)
      if (std::isfinite(r.deviation_um[i]) && !outlier[i]) {
        good_index.push_back(i);
        good_points.push_back(r.surface_design[i]);
      }
    // Power deviation compares like with like: the same jet operator (same neighbourhoods, same
    // smoothing) on the measured points and on the exact design points under them, so the fit's
    // own smoothing of a fast-varying design (a progressive corridor's flanks) cancels and what
    // remains is the surface's error. The design map itself shows the analytic power.
    jo.towards = Vec3::UnitZ();
    jo.radius_mm = options.power_radius_mm;
    jo.max_points = std::max(jo.k, 150);
    // Power sites: the fits run at most once per power_site_mm cell (dense scans), at the point
    // nearest the cell's centre; every other point of the cell carries that site's values. A
    // tactile raster sparser than the cell keeps every point as a site.
    std::vector<uint32_t> sites;          // indices into good_points
    std::vector<uint32_t> site_of(good_points.size());  // position in `sites` of each point's cell
    {
      const double c = options.power_site_mm;
      std::unordered_map<int64_t, uint32_t> best;  // cell -> good point nearest its centre
      std::vector<int64_t> key(good_points.size());  // each good point's cell
      for (uint32_t g = 0; g < good_points.size(); ++g) {
        const int64_t cx = static_cast<int64_t>(std::floor(good_points[g].x() / c));
        const int64_t cy = static_cast<int64_t>(std::floor(good_points[g].y() / c));
        key[g] = (cx << 32) ^ (cy & 0xffffffff);
        const Vec2 centre((cx + 0.5) * c, (cy + 0.5) * c);
        auto [it, inserted] = best.try_emplace(key[g], g);
        if (!inserted && (good_points[g].head<2>() - centre).squaredNorm() <
                             (good_points[it->second].head<2>() - centre).squaredNorm())
          it->second = g;
      }
      for (const auto& [cell, g] : best) sites.push_back(g);
      std::sort(sites.begin(), sites.end());  // index order: independent of the hash map
      for (uint32_t q = 0; q < sites.size(); ++q) best[key[sites[q]]] = q;  // now: cell -> site
      for (uint32_t g = 0; g < good_points.size(); ++g) site_of[g] = best.at(key[g]);
    }
    r.power_sites = sites.size();
    const std::vector<SurfaceCurvature> measured_curv =
        metrology::JetCurvatureAt(good_points, sites, jo);
    std::vector<Vec3> design_under;
    for (size_t i : good_index) design_under.push_back(pass.feet[i].position);
    const std::vector<SurfaceCurvature> design_jet =
        metrology::JetCurvatureAt(design_under, sites, jo);
    std::vector<double> ds, dc;
    std::vector<Vec3> zone_pos;
    for (size_t g = 0; g < good_index.size(); ++g) {
      const size_t i = good_index[g];
      const uint32_t q = site_of[g];
      const SurfacePower pd =
          PowerFromCurvature(surface.Curvature(pass.feet[i].uv), options.refractive_index);
      const SurfacePower pm = PowerFromCurvature(measured_curv[q], options.refractive_index);
      r.design_mean_sphere_dpt[i] = pd.mean_sphere_dpt;
      r.design_cylinder_dpt[i] = pd.cylinder_dpt;
      r.measured_mean_sphere_dpt[i] = pm.mean_sphere_dpt;
      r.measured_cylinder_dpt[i] = pm.cylinder_dpt;
      const SurfacePower pj = PowerFromCurvature(design_jet[q], options.refractive_index);
      r.mean_sphere_deviation_dpt[i] = pm.mean_sphere_dpt - pj.mean_sphere_dpt;
      r.cylinder_deviation_dpt[i] = pm.cylinder_dpt - pj.cylinder_dpt;
      if (sites[q] == g && in_aperture[i] && r.surface_design[i].head<2>().norm() <= 0.9 * r_max &&
          std::isfinite(r.mean_sphere_deviation_dpt[i]) &&
          std::isfinite(r.cylinder_deviation_dpt[i])) {  // NaN: no jet fit (degenerate patch)
        r.in_power_zone[i] = 1;
        ds.push_back(r.mean_sphere_deviation_dpt[i]);
        dc.push_back(r.cylinder_deviation_dpt[i]);
        zone_pos.push_back(r.surface_design[i]);
      }
    }
    PowerStats& ps = r.power;
    ps.count = ds.size();
    auto stats = [](const std::vector<double>& v, double& max_abs, double& rms, double& mean) {
      max_abs = rms = mean = 0;
      for (double x : v) max_abs = std::max(max_abs, std::abs(x)), rms += x * x, mean += x;
      if (!v.empty()) rms = std::sqrt(rms / v.size()), mean /= v.size();
    };
    stats(ds, ps.mean_sphere_max_abs_dpt, ps.mean_sphere_rms_dpt, ps.mean_sphere_mean_dpt);
    stats(dc, ps.cylinder_max_abs_dpt, ps.cylinder_rms_dpt, ps.cylinder_mean_dpt);
    auto p95 = [](const std::vector<double>& v) {
      std::vector<double> a;
      for (double x : v) a.push_back(std::abs(x));
      return a.empty() ? 0.0 : Quantile(a, 0.95);
    };
    ps.mean_sphere_p95_abs_dpt = p95(ds);
    ps.cylinder_p95_abs_dpt = p95(dc);
    lap("surface power");

    // 7. Uncertainty and verdict (ISO 14253-1: conformance proven below limit - U, nonconformance
    //    above limit + U, indeterminate between).
    r.noise_um = LocalNoise(used_pos, used, 8);
    {
      // Effect of the pose uncertainty on each deviation: d = n . (omega x p + t).
      double var = 0;
      size_t count = 0;
      for (size_t i = 0; i < n; ++i) {
        if (!(in_aperture[i] && !outlier[i] && std::isfinite(r.deviation_um[i]))) continue;
        const Vec3& p = r.surface_design[i];
        const Vec3& nn = pass.feet[i].normal;
        Eigen::Matrix<double, 6, 1> j;
        j << p.cross(nn), nn;
        var += j.dot(last_fit.covariance * j);
        ++count;
      }
      r.registration_u_um = count ? std::sqrt(var / count) * 1e3 : 0.0;
    }
    r.uncertainty_um = std::isnan(options.uncertainty_um)
                           ? 2.0 * std::hypot(r.noise_um, r.registration_u_um)
                           : options.uncertainty_um;
    r.power_uncertainty_dpt = std::isnan(options.power_uncertainty_dpt)
                                  ? 2.0 * LocalNoise(zone_pos, ds, 8)
                                  : options.power_uncertainty_dpt;
    if (!std::isfinite(r.power_uncertainty_dpt)) r.power_uncertainty_dpt = 0;
    const Tolerances& tol = options.tolerances;
    if (LimitSet(tol.pv_um)) r.criteria.push_back(Judge("pv_um", s.pv_um, tol.pv_um, r.uncertainty_um));
    if (LimitSet(tol.rms_um))
      r.criteria.push_back(Judge("rms_um", s.rms_um, tol.rms_um, r.uncertainty_um));
    if (LimitSet(tol.mean_sphere_dpt))
      r.criteria.push_back(Judge("mean_sphere_dpt", ps.mean_sphere_p95_abs_dpt, tol.mean_sphere_dpt,
                                 r.power_uncertainty_dpt));
    if (LimitSet(tol.cylinder_dpt))
      r.criteria.push_back(Judge("cylinder_dpt", ps.cylinder_p95_abs_dpt, tol.cylinder_dpt,
                                 r.power_uncertainty_dpt));
    r.verdict = Verdict::kPass;
    for (const Criterion& c : r.criteria) {
      if (c.verdict == Verdict::kFail) r.verdict = Verdict::kFail;
      else if (c.verdict == Verdict::kIndeterminate && r.verdict == Verdict::kPass)
        r.verdict = Verdict::kIndeterminate;
    }
    std::vector<std::string> why;
    for (const Criterion& c : r.criteria)
      if (c.verdict != Verdict::kPass)
        why.push_back(Str(c.name, " ", c.value, (c.verdict == Verdict::kFail ? " > " : " ~ "),
                          c.limit, " (U ", c.uncertainty, ")"));
    if (!r.registration.converged) {
      if (r.verdict == Verdict::kPass) r.verdict = Verdict::kIndeterminate;
      why.push_back("registration did not converge: " + r.registration.termination);
    }
    for (size_t i = 0; i < why.size(); ++i) r.reason += (i ? "; " : "") + why[i];
    if (r.reason.empty()) r.reason = "all criteria met outside their guard bands";
    r.placement = PlacementOf(pose);
    lap("verdict");
  } catch (const Error& e) {
    r.verdict = Verdict::kError;
    r.reason = e.what();
  } catch (const std::exception& e) {
    r.verdict = Verdict::kError;
    r.reason = std::string("internal error: ") + e.what();
  }
  r.seconds = total.Seconds();
  return r;
}

}  // namespace lensqc::qc
