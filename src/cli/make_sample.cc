// lensqc make-sample: a synthetic lens design (STEP and IGES) and a tactile measurement of it with
// every parameter known (truth.json), reproducibly from a seed.
#include <cctype>
#include <cmath>
#include <optional>
#include <random>

#include "cli/commands.h"
#include "cli/common.h"
#include "core/atomic_file.h"
#include "core/log.h"
#include "metrology/point_set_io.h"
#include "metrology/synthetic_measurement.h"
#include "nurbs/design.h"
#include "nurbs/sample_designs.h"
#include "core/sag_grid.h"
#include "qc/lens/json_io.h"
#include "qc/lens/lens_power.h"
#include "reports/csv.h"

namespace lensqc::cli {
namespace {

// A misplacement of `shift_mm` in a random direction and `tilt_deg` about a random axis, then
// `rotate_z_deg` about the machine's z axis: how a lens lands on a measuring machine's fixture.
Rigid3d RandomMisplacement(uint64_t seed, double shift_mm, double tilt_deg, double rotate_z_deg) {
  std::mt19937_64 rng(seed ^ 0x9e3779b97f4a7c15ULL);
  std::normal_distribution<double> normal(0.0, 1.0);
  Vec3 axis(normal(rng), normal(rng), normal(rng));
  Vec3 dir(normal(rng), normal(rng), normal(rng));
  const Rigid3d tilt = Rigid3d::FromAxisAngle(axis, tilt_deg * M_PI / 180, dir.normalized() * shift_mm);
  return Rigid3d::FromAxisAngle(Vec3::UnitZ(), rotate_z_deg * M_PI / 180, Vec3::Zero()) * tilt;
}

// The measured.xyz header: how it was made, and the settings line of what a measuring machine's
// program knows about its measurement, read back by the check (metrology/point_file_settings.h)
// when no option overrides it.
std::string MeasuredHeader(const nurbs::SampleDesignSpec& design, const metrology::MeasurementSpec& m) {
  std::string settings = Str("aperture_mm=", m.aperture_diameter_mm, " probe_radius_mm=", m.probe_radius_mm);
  if (design.kind == nurbs::SampleDesignKind::kProgressive)
    settings += Str(" refractive_index=", design.refractive_index);
  const std::string side =
      design.side == nurbs::SampleSide::kBack ? " --side back" : "";
  return Str("lensqc make-sample --kind ", nurbs::ToString(design.kind), side, " --seed ", m.seed,
             ": probe ball centres (mm), machine frame\n", settings);
}

// The flag that sets each field the specs' checks name (nurbs::SampleDesignSpec::Validate says
// "sample design: add_dpt must be in [1, 3] D", metrology::MeasurementSpec::Validate
// "MeasurementSpec.noise_sigma_um must be >= 0"), so that an error names what the user typed.
struct FieldFlag {
  const char* field;
  const char* flag;
};
constexpr FieldFlag kFieldFlags[] = {
    {"blank_diameter_mm", "blank-mm"},       {"grid_step_mm", "grid-mm"},
    {"radius_mm", "radius-mm"},              {"radius_x_mm", "rx-mm"},
    {"radius_y_mm", "ry-mm"},                {"axis_deg", "axis-deg"},
    {"conic_constant", "conic"},             {"add_dpt", "add-dpt"},
    {"refractive_index", "refractive-index"}, {"base_dpt", "base-dpt"},
    {"aperture_diameter_mm", "aperture-mm"}, {"raster_step_mm", "step-mm"},
    {"spiral_spacing_mm", "step-mm"},        {"probe_radius_mm", "probe-radius-mm"},
    {"noise_sigma_um", "noise-um"},          {"bump_amplitude_um", "bump"},
    {"bump_sigma_mm", "bump"},               {"bump_centre_mm", "bump"},
    {"astig_amplitude_um", "astig"},         {"astig_axis_deg", "astig"},
    {"outlier_magnitude_um", "outliers"}};

// `text` with every whole-word field name of kFieldFlags replaced by its flag as typed.
std::string FieldsAsFlags(std::string text, const Args& args) {
  auto word_char = [](char c) { return std::isalnum(static_cast<unsigned char>(c)) || c == '_'; };
  for (const FieldFlag& f : kFieldFlags) {
    const std::string field = f.field, flag = args.Typed(f.flag);
    for (size_t at = text.find(field); at != std::string::npos; at = text.find(field, at)) {
      const size_t end = at + field.size();
      if ((at > 0 && word_char(text[at - 1])) || (end < text.size() && word_char(text[end]))) {
        at = end;
        continue;
      }
      text.replace(at, field.size(), flag);
      at += flag.size();
    }
  }
  return text;
}

// Runs a spec's Validate; an error about a field a flag sets is rethrown as a UsageError that
// names the flag and the value given ("option --add-dpt must be in [1, 3] D, got 5").
template <class Validate>
void ValidateAsOptions(const Args& args, Validate validate) {
  try {
    validate();
  } catch (const InvalidInputError& e) {
    const std::string what = e.what();
    for (const std::string prefix : {"sample design: ", "MeasurementSpec."}) {
      if (what.rfind(prefix, 0) != 0) continue;
      const std::string rest = what.substr(prefix.size());
      for (const FieldFlag& f : kFieldFlags) {
        const std::string field = f.field;
        if (rest.rfind(field + " ", 0) != 0) continue;
        // The value where the check states a range of its own ("must ..."), unless it says it.
        const bool says_value = rest.rfind(field + " must", 0) != 0 ||
                                rest.find(", got ") != std::string::npos;
        throw UsageError(Str("option ", FieldsAsFlags(rest, args),
                             says_value ? "" : ", got " + args.Get(f.flag)));
      }
    }
    throw;
  }
}

nlohmann::json DesignJson(const nurbs::SampleDesignSpec& s) {
  nlohmann::json j = {{"kind", nurbs::ToString(s.kind)},
                      {"side", nurbs::ToString(s.side)},
                      {"blank_diameter_mm", s.blank_diameter_mm}};
  switch (s.kind) {
    case nurbs::SampleDesignKind::kSphere: j["radius_mm"] = s.radius_mm; break;
    case nurbs::SampleDesignKind::kToric:
      j["radius_x_mm"] = s.radius_x_mm;
      j["radius_y_mm"] = s.radius_y_mm;
      j["axis_deg"] = s.axis_deg;
      break;
    case nurbs::SampleDesignKind::kAsphere:
      j["radius_mm"] = s.radius_mm;
      j["conic_constant"] = s.conic_constant;
      j["grid_step_mm"] = s.grid_step_mm;
      break;
    case nurbs::SampleDesignKind::kProgressive:
      j["base_dpt"] = s.base_dpt;
      j["add_dpt"] = s.add_dpt;
      j["refractive_index"] = s.refractive_index;
      j["y_fit_mm"] = s.y_fit_mm;
      j["y_near_mm"] = s.y_near_mm;
      j["grid_step_mm"] = s.grid_step_mm;
      break;
  }
  return j;
}

// The made lens's placement error against its fixture (--fixture-error), in the design frame:
// E = translation * tilt * twist, made = E * design.
struct FixtureError {
  double axis_deg = 0.0;       // twist about the design's z, counter-clockwise seen from +z
  double tilt_arcmin = 0.0;    // tilt of the made surface's axis against the design's
  double tilt_base_deg = 0.0;  // TABO direction in which the tilt raises the made surface
  Vec3 translation_mm = Vec3::Zero();  // then a shift: decentration x, y and thickness z

  Rigid3d MadeFromDesign() const {
    const double b = tilt_base_deg * M_PI / 180;
    // Tilting by -theta about y raises the +x side; the axis turned by b raises the side at b.
    const Eigen::Quaterniond tilt(Eigen::AngleAxisd(-tilt_arcmin / 60 * M_PI / 180,
                                                    Vec3(-std::sin(b), std::cos(b), 0.0)));
    const Eigen::Quaterniond twist(Eigen::AngleAxisd(axis_deg * M_PI / 180, Vec3::UnitZ()));
    return Rigid3d(tilt * twist, translation_mm);
  }
};

nurbs::SampleDesignSpec ParseDesignSpec(const Args& args) {
  nurbs::SampleDesignSpec design;
  design.kind = nurbs::ParseSampleDesignKind(args.Get("kind") == "pal" ? "progressive" : args.Get("kind"));
  const std::string side = args.Get("side");
  if (side != "front" && side != "back")
    throw UsageError("option --side: expected front or back, got '" + side + "'");
  design.side = nurbs::ParseSampleSide(side);
  design.radius_mm = args.GetDouble("radius-mm");
  design.radius_x_mm = args.GetDouble("rx-mm");
  design.radius_y_mm = args.GetDouble("ry-mm");
  design.axis_deg = args.GetDouble("axis-deg");
  design.conic_constant = args.GetDouble("conic");
  design.base_dpt = args.GetDouble("base-dpt");
  design.add_dpt = args.GetDouble("add-dpt");
  design.refractive_index = args.GetDouble("refractive-index");
  design.blank_diameter_mm = args.GetDouble("blank-mm");
  design.grid_step_mm = args.GetDouble("grid-mm");
  ValidateAsOptions(args, [&] { design.Validate(); });
  return design;
}

// The progressive the lens was made as: the design with its addition off by --made-add-error-dpt.
nurbs::SampleDesignSpec MadeSpec(const Args& args, const nurbs::SampleDesignSpec& design) {
  nurbs::SampleDesignSpec made = design;
  if (!args.Has("made-add-error-dpt")) return made;
  if (design.kind != nurbs::SampleDesignKind::kProgressive)
    throw UsageError("option --made-add-error-dpt needs --kind progressive");
  made.add_dpt = design.add_dpt + args.GetDouble("made-add-error-dpt");
  if (!(made.add_dpt >= 1.0 && made.add_dpt <= 3.0))
    throw UsageError(Str("option --made-add-error-dpt: the made addition --add-dpt + error must be "
                         "in [1, 3] D, got ", made.add_dpt));
  made.Validate();
  return made;
}

std::optional<FixtureError> ParseFixtureError(const Args& args) {
  if (!args.Has("fixture-error")) {
    if (args.Has("fixture-tilt-base-deg"))
      throw UsageError("option --fixture-tilt-base-deg needs --fixture-error");
    return std::nullopt;
  }
  const auto f = ParseNumberList("fixture-error", args.Get("fixture-error"), 5);
  FixtureError e;
  e.axis_deg = f[0];
  e.tilt_arcmin = f[1];
  e.translation_mm = Vec3(f[2], f[3], f[4]);
  e.tilt_base_deg = args.GetDouble("fixture-tilt-base-deg");
  if (!std::isfinite(e.tilt_base_deg))
    throw UsageError("option --fixture-tilt-base-deg must be finite");
  return e;
}

metrology::MeasurementSpec ParseMeasurementSpec(const Args& args) {
  metrology::MeasurementSpec m;
  const std::string pattern = args.Get("pattern");
  if (pattern != "raster" && pattern != "spiral")
    throw UsageError("option --pattern: expected raster or spiral, got '" + pattern + "'");
  m.pattern = pattern == "raster" ? metrology::ScanPattern::kRaster : metrology::ScanPattern::kSpiral;
  m.raster_step_mm = m.spiral_spacing_mm = args.GetDouble("step-mm");
  m.aperture_diameter_mm = args.GetDouble("aperture-mm");
  m.probe_radius_mm = args.GetDouble("probe-radius-mm");
  m.noise_sigma_um = args.GetDouble("noise-um");
  m.seed = static_cast<uint64_t>(args.GetInt("seed"));
  m.measurement_from_design = RandomMisplacement(m.seed, args.GetDouble("shift-mm"),
                                                 args.GetDouble("tilt-deg"),
                                                 args.GetDouble("rotate-z-deg"));
  if (args.Has("bump")) {
    const auto b = ParseNumberList("bump", args.Get("bump"), 4);
    m.bump_centre_mm = Vec2(b[0], b[1]);
    m.bump_amplitude_um = b[2];
    m.bump_sigma_mm = b[3];
  }
  if (args.Has("astig")) {
    const auto a = ParseNumberList("astig", args.Get("astig"), 2);
    m.astig_amplitude_um = a[0];
    m.astig_axis_deg = a[1];
  }
  if (args.Has("outliers")) {
    const auto o = ParseNumberList("outliers", args.Get("outliers"), 2);
    if (o[0] < 0 || o[0] != std::floor(o[0])) throw UsageError("option --outliers: COUNT must be a whole number");
    m.outlier_count = static_cast<int>(o[0]);
    m.outlier_magnitude_um = o[1];
  }
  ValidateAsOptions(args, [&] { m.Validate(); });
  return m;
}

nlohmann::json TruthJson(const Args& args, const nurbs::SampleDesignSpec& design,
                         const nurbs::SampleDesignSpec& made,
                         const metrology::SyntheticMeasurement& sm) {
  const metrology::MeasurementSpec& m = sm.spec;
  double sum2 = 0, sum2_clean = 0, lo = INFINITY, hi = -INFINITY;
  size_t outliers = 0;
  std::vector<size_t> outlier_indices;
  for (size_t i = 0; i < sm.true_deviation_um.size(); ++i) {
    sum2 += sm.true_deviation_um[i] * sm.true_deviation_um[i];
    if (sm.is_outlier[i]) {
      ++outliers;
      outlier_indices.push_back(i);
      continue;
    }
    sum2_clean += sm.true_deviation_um[i] * sm.true_deviation_um[i];
    lo = std::min(lo, sm.true_deviation_um[i]);
    hi = std::max(hi, sm.true_deviation_um[i]);
  }
  const size_t n = sm.true_deviation_um.size();
  nlohmann::json truth = {
      {"lensqc_version", LENSQC_VERSION},
      {"generator", "lensqc make-sample"},
      {"design", DesignJson(design)},
      {"design_files", args.GetFlag("no-iges") ? nlohmann::json{"design.step"}
                                               : nlohmann::json{"design.step", "design.iges"}},
      {"measurement",
       {{"file", "measured.xyz"},
        {"points", n},
        {"pattern", args.Get("pattern")},
        {"step_mm", m.raster_step_mm},
        {"aperture_diameter_mm", m.aperture_diameter_mm},
        {"probe_radius_mm", m.probe_radius_mm},
        {"noise_sigma_um", m.noise_sigma_um},
        {"seed", m.seed},
        {"bump", {{"centre_mm", {m.bump_centre_mm.x(), m.bump_centre_mm.y()}},
                  {"amplitude_um", m.bump_amplitude_um}, {"sigma_mm", m.bump_sigma_mm}}},
        {"astigmatism", {{"amplitude_um", m.astig_amplitude_um}, {"axis_deg", m.astig_axis_deg}}},
        {"outliers", {{"count", outliers}, {"magnitude_um", m.outlier_magnitude_um},
                      {"indices", outlier_indices}}}}},
      {"design_from_measurement", qc::RigidJson(sm.design_from_measurement)},
      {"true_deviation",
       {{"rms_um_all", n ? std::sqrt(sum2 / n) : 0.0},
        {"rms_um_without_outliers", n > outliers ? std::sqrt(sum2_clean / (n - outliers)) : 0.0},
        {"min_um_without_outliers", lo},
        {"max_um_without_outliers", hi}}},
  };
  if (made.add_dpt != design.add_dpt)
    truth["made"] = {{"add_dpt", made.add_dpt},
                     {"add_error_dpt", made.add_dpt - design.add_dpt},
                     {"note", "measured.xyz is of the progressive made with add_dpt; design.step "
                              "is the nominal one; true_deviation is against the made surface"}};
  return truth;
}

// fixture.json and truth.json's `fixture`: design_from_machine = E * D, D the true
// design_from_measurement, so that a check's E = design_from_machine * D^-1 is the error given.
void AddFixture(const FixtureError& e, const Rigid3d& design_from_measurement,
                const std::filesystem::path& out, nlohmann::json* truth) {
  const Rigid3d made_from_design = e.MadeFromDesign();
  const Rigid3d design_from_machine = made_from_design * design_from_measurement;
  WriteJson({{"design_from_machine", qc::RigidJson(design_from_machine)}}, out / "fixture.json");
  (*truth)["fixture"] = {{"file", "fixture.json"},
                         {"axis_error_deg", e.axis_deg},
                         {"tilt_arcmin", e.tilt_arcmin},
                         {"tilt_base_deg", e.tilt_base_deg},
                         {"translation_mm", {e.translation_mm.x(), e.translation_mm.y(),
                                             e.translation_mm.z()}},
                         {"made_from_design", qc::RigidJson(made_from_design)},
                         {"design_from_machine", qc::RigidJson(design_from_machine)}};
}

// --lens-front-radius-mm R --lens-thickness-mm T (with --side back): the lens's other surface, a
// sphere convex seen from the front (R > 0), T mm below the back's apex in the design's own
// coordinates (the back's make-sample --side back frame), as a DCS sag grid other.sdf on 1 mm
// nodes over the aperture plus 5 mm; reference_points.json (DRP and PRP at the apex) where the
// kind has none; truth.json's `lens` with the design lens's on-axis back vertex power (the thick-
// lens formula on the back's apex curvature, qc/lens/lens_power.h).
void AddOtherSurface(const Args& args, const nurbs::SampleDesignSpec& design,
                     const metrology::MeasurementSpec& m, const std::filesystem::path& out,
                     nlohmann::json* truth) {
  if (!args.Has("lens-front-radius-mm") && !args.Has("lens-thickness-mm")) return;
  if (!args.Has("lens-front-radius-mm") || !args.Has("lens-thickness-mm"))
    throw UsageError("options --lens-front-radius-mm and --lens-thickness-mm go together");
  if (design.side != nurbs::SampleSide::kBack)
    throw UsageError("option --lens-front-radius-mm needs --side back (the design is the back)");
  const double r = args.GetDouble("lens-front-radius-mm"), t = args.GetDouble("lens-thickness-mm");
  const double half = std::ceil(0.5 * m.aperture_diameter_mm) + 5.0;
  if (!(r >= half + 1.0) || !(t > 0 && t <= 30))
    throw UsageError(Str("option --lens-front-radius-mm must exceed the aperture's radius + 6 mm (",
                         half + 1.0, ") and --lens-thickness-mm be in (0, 30], got ", r, ", ", t));
  SagGrid g;
  g.columns = g.rows = static_cast<int>(2 * half) + 1;
  g.width_mm = g.height_mm = 2 * half;
  g.surface = "F";
  g.z_mm.resize(static_cast<size_t>(g.columns) * static_cast<size_t>(g.rows));
  for (int row = 0; row < g.rows; ++row)
    for (int c = 0; c < g.columns; ++c) {
      const double r2 = g.X(c) * g.X(c) + g.Y(row) * g.Y(row);
      g.At(c, row) = -t + r2 / (r * (1 + std::sqrt(1 - r2 / (r * r))));
    }
  WriteSagGrid(g, out / "other.sdf", SagGridWriteOptions{9});  // 1 nm: no rounding in its power
  nlohmann::json lens = {{"other_file", "other.sdf"}, {"front_radius_mm", r},
                         {"centre_thickness_mm", t}};
  if (design.kind != nurbs::SampleDesignKind::kProgressive) {
    const nlohmann::json points = {{"DRP", {0, 0}}, {"PRP", {0, 0}}};
    WriteJson(points, out / "reference_points.json");
    (*truth)["reference_points"] = {{"file", "reference_points.json"}, {"points", points}};
    const double n = args.GetDouble("refractive-index");
    const bool toric = design.kind == nurbs::SampleDesignKind::kToric;
    const double kx = 1000 / (toric ? design.radius_x_mm : design.radius_mm);
    const double ky = 1000 / (toric ? design.radius_y_mm : design.radius_mm);
    // The back's own curvature is concave seen from +z (negative); mirrored in z, F2 = (n - 1) K.
    const qc::Mat2 f2 = qc::BackPowerMatrixFromOwnSide(
        -qc::ToricCurvatureMatrixPerM(kx, ky, toric ? design.axis_deg : 0.0), n,
        qc::BackOwnFrame::kMirroredInZ);
    const qc::Mat2 f1 = qc::FrontPowerMatrix(1000 / r * qc::Mat2::Identity(), n);
    const qc::SphereCylinder sc =
        qc::ToSphereCylinder(qc::BackVertexPower(f1, f2, t, n), qc::CylinderForm::kMinus);
    lens["refractive_index"] = n;
    lens["drp_design_lens"] = {{"sphere_dpt", sc.sphere_dpt}, {"cylinder_dpt", sc.cylinder_dpt},
                               {"axis_deg", sc.axis_deg},
                               {"how", "thick-lens formula on axis, minus form, TABO"}};
  }
  (*truth)["lens"] = lens;
}

}  // namespace

int RunMakeSample(const std::vector<std::string>& argv) {
  Args args("make-sample",
            "Writes a synthetic lens design as design.step and design.iges, a simulated tactile\n"
            "measurement of it (probe ball centres in machine coordinates) as measured.xyz, and\n"
            "truth.json with every parameter and the true design_from_measurement transform.\n"
            "--side back mirrors the surface in z: a concave back surface measured from +z.\n"
            "--fixture-error writes fixture.json (design_from_machine) so that a check with\n"
            "--fixture finds the made lens off by that error: E = shift * tilt * twist, made =\n"
            "E * design. A progressive also gets reference_points.json (DRP 0,8 NRP 0,-16 PRP 0,0).");
  args.Option("kind", "KIND", "sphere, toric, asphere or progressive", "progressive")
      .Option("side", "SIDE", "front (convex) or back (mirrored in z: concave seen from +z)", "front")
      .Option("out", "DIR", "output folder (created)")
      .Option("seed", "N", "seed of the noise, outliers and misplacement direction", "1")
      .Option("radius-mm", "R", "sphere radius or asphere vertex radius", "88.33")
      .Option("rx-mm", "R", "toric radius in the xz meridian", "80")
      .Option("ry-mm", "R", "toric radius in the yz meridian", "100")
      .Option("axis-deg", "A", "toric rotation about z", "0")
      .Option("conic", "K", "asphere conic constant", "-0.5")
      .Option("base-dpt", "D", "progressive base curve", "5")
      .Option("add-dpt", "D", "progressive addition (1 to 3)", "2")
      .Option("made-add-error-dpt", "D",
              "progressive: measure the lens made with add + D (design.step keeps the add)")
      .Option("refractive-index", "N", "refractive index used by the progressive design", "1.53")
      .Alias("index", "refractive-index")
      .Option("blank-mm", "D", "blank diameter", "70")
      .Option("grid-mm", "S", "asphere/progressive B-spline interpolation grid step", "0.5")
      .Option("pattern", "P", "raster or spiral", "raster")
      .Option("step-mm", "S", "raster step or spiral spacing", "1")
      .Option("aperture-mm", "D", "clear aperture diameter measured", "60")
      .Option("probe-radius-mm", "MM", "probe ball radius (0: optical scanner)", "1")
      .Alias("probe-radius", "probe-radius-mm")
      .Option("noise-um", "S", "Gaussian noise sigma along the normal", "0.3")
      .Option("shift-mm", "T", "misplacement: translation, random direction", "2")
      .Option("tilt-deg", "A", "misplacement: rotation about a random axis", "3")
      .Option("rotate-z-deg", "A", "misplacement: extra rotation about the machine z axis", "0")
      .Option("fixture-error", "AXIS_DEG,TILT_ARCMIN,DX_MM,DY_MM,DZ_MM",
              "made lens against its fixture: twist, tilt, shift; writes fixture.json")
      .Option("fixture-tilt-base-deg", "A",
              "direction (TABO) in which --fixture-error's tilt raises the made surface", "0")
      .Option("bump", "X,Y,AMP_UM,SIGMA_MM", "add a Gaussian bump defect at design (x, y)")
      .Option("astig", "AMP_UM,AXIS_DEG", "add an astigmatic form error")
      .Option("outliers", "COUNT,MAG_UM", "add gross outliers of the given magnitude")
      .Option("lens-front-radius-mm", "R",
              "with --side back: write other.sdf, the lens's spherical front (convex R)")
      .Option("lens-thickness-mm", "T", "the lens's centre thickness for other.sdf")
      .Flag("truth-points", "also write truth_points.csv with each point's true deviation")
      .Flag("no-iges", "write design.step only");
  AddLoggingOptions(args);
  if (!args.Parse(argv)) return kExitOk;
  ApplyLoggingOptions(args);
  if (!args.Has("out")) throw UsageError("make-sample needs --out DIR");

  const nurbs::SampleDesignSpec design = ParseDesignSpec(args);
  const nurbs::SampleDesignSpec made = MadeSpec(args, design);
  const std::optional<FixtureError> fixture_error = ParseFixtureError(args);
  const metrology::MeasurementSpec m = ParseMeasurementSpec(args);

  const std::filesystem::path out = args.Get("out");
  EnsureDirectory(out);
  const auto surface = nurbs::MakeSampleDesign(design);
  const auto made_surface = made.add_dpt == design.add_dpt ? surface : nurbs::MakeSampleDesign(made);
  const metrology::SyntheticMeasurement sm = metrology::GenerateMeasurement(*made_surface, m);

  nurbs::WriteDesign(*surface, out / "design.step");
  if (!args.GetFlag("no-iges")) nurbs::WriteDesign(*surface, out / "design.iges");
  metrology::WriteXyz(sm.centres, out / "measured.xyz", MeasuredHeader(design, m));
  nlohmann::json truth = TruthJson(args, design, made, sm);
  if (fixture_error) AddFixture(*fixture_error, sm.design_from_measurement, out, &truth);
  if (design.kind == nurbs::SampleDesignKind::kProgressive) {
    const nlohmann::json points = {{"DRP", {0, 8}}, {"NRP", {0, -16}}, {"PRP", {0, 0}}};
    WriteJson(points, out / "reference_points.json");
    truth["reference_points"] = {{"file", "reference_points.json"}, {"points", points}};
  }
  AddOtherSurface(args, design, m, out, &truth);
  WriteJson(truth, out / "truth.json");
  if (args.GetFlag("truth-points")) {
    const size_t n = sm.true_deviation_um.size();
    reports::CsvTable t;
    t.columns = {"index", "design_x_mm", "design_y_mm", "design_z_mm", "true_deviation_um",
                 "defect_um", "noise_um", "is_outlier"};
    for (size_t i = 0; i < n; ++i)
      t.rows.push_back({static_cast<double>(i), sm.design_points[i].x(), sm.design_points[i].y(),
                        sm.design_points[i].z(), sm.true_deviation_um[i], sm.defect_um[i],
                        sm.noise_um[i], static_cast<double>(sm.is_outlier[i])});
    reports::WriteCsv(t, out / "truth_points.csv");
  }
  LogInfo("wrote ", nurbs::ToString(design.kind), " ", nurbs::ToString(design.side), " sample with ",
          sm.true_deviation_um.size(), " points to ", out.string());
  return kExitOk;
}

}  // namespace lensqc::cli
