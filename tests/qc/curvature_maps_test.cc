// The curvature-map pipeline on the committed sphere sample (R = 88.33 mm, probe ball 1 mm):
// at n = 1.53 its surface power is (n - 1) / R = 6.000 D everywhere and its cylinder 0. A toric
// measured rotated 12 degrees on the machine: registered first, its map is in the design frame
// (cylinder axis and position as the design's). What a colour scale clips is counted.
#include "qc/check/curvature_maps.h"

#include <gtest/gtest.h>

#include <cmath>
#include <iostream>

#include <algorithm>

#include "core/errors.h"
#include "metrology/point_set_io.h"
#include "metrology/synthetic_measurement.h"
#include "nurbs/design.h"
#include "nurbs/sample_designs.h"
#include "test_util.h"

namespace lensqc::qc {
namespace {

constexpr double kSpherePowerDpt = 0.53 / 88.33 * 1e3;

CurvatureMapsOptions SphereOptions() {
  CurvatureMapsOptions o;
  const auto dir = testing::SourceDir() / "samples" / "sphere";
  o.design_path = dir / "design.step";
  o.design_chord_mm = 0.05;
  o.measured_path = dir / "measured.xyz";
  o.probe_radius_mm = 1.0;
  o.refractive_index = 1.53;
  return o;
}

// The largest |power - expected| over the finite values, and how many are finite.
std::pair<double, size_t> WorstOff(const std::vector<double>& v, double expected) {
  double worst = 0;
  size_t finite = 0;
  for (double x : v)
    if (std::isfinite(x)) worst = std::max(worst, std::abs(std::abs(x) - expected)), ++finite;
  return {worst, finite};
}

TEST(CurvatureMaps, SphereHasItsPowerInDesignAndMeasurement) {
  const CurvatureMapsResult r = ComputeCurvatureMaps(SphereOptions());
  ASSERT_EQ(r.fields.size(), 2u);
  EXPECT_EQ(r.fields[0].label, "design");
  EXPECT_EQ(r.fields[1].label, "measured");
  for (const SurfacePowerMap& f : r.fields) {
    ASSERT_EQ(f.mean_sphere_dpt.size(), f.mesh.NumVertices()) << f.label;
    const auto [sphere_off, finite] = WorstOff(f.mean_sphere_dpt, kSpherePowerDpt);
    EXPECT_EQ(finite, f.mesh.NumVertices()) << f.label;  // no aperture: every value is finite
    // The design is exact; the measurement's jet fit on a 1 mm raster of ball centres, after
    // compensation, is within a few hundredths of a dioptre up to the rim.
    EXPECT_LT(sphere_off, f.label == "design" ? 1e-3 : 0.05) << f.label;
    const FiniteSpan cylinder = FiniteSpanOf(f.cylinder_dpt);
    EXPECT_LT(cylinder.max, f.label == "design" ? 1e-3 : 0.05) << f.label;
  }
  // The measurement's 2 821 points all get a value.
  EXPECT_EQ(r.fields[1].mesh.NumVertices(), 2821u);
}

TEST(CurvatureMaps, ApertureLeavesTheRimOutAndTheWriterWritesTheSelectedMaps) {
  CurvatureMapsOptions o = SphereOptions();
  o.measured_path.clear();
  o.design_aperture_mm = 40;
  o.maps = CurvatureMapSelection::kCylinder;
  const CurvatureMapsResult r = ComputeCurvatureMaps(o);
  ASSERT_EQ(r.fields.size(), 1u);
  const SurfacePowerMap& f = r.fields[0];
  for (size_t i = 0; i < f.mesh.NumVertices(); ++i)
    EXPECT_EQ(std::isfinite(f.mean_sphere_dpt[i]), f.mesh.vertices[i].head<2>().norm() <= 20.0);
  const auto dir = testing::ScratchDir();
  const std::vector<std::filesystem::path> written = WriteCurvatureMaps(r, o, dir / "maps").files;
  EXPECT_EQ(written, (std::vector<std::filesystem::path>{dir / "maps" / "cylinder.png",
                                                         dir / "maps" / "design_power.csv"}));
  for (const auto& p : written) EXPECT_GT(std::filesystem::file_size(p), 100u) << p;
  EXPECT_FALSE(std::filesystem::exists(dir / "maps" / "mean_sphere.png"));
}

TEST(CurvatureMaps, InvalidOptionsSayWhich) {
  CurvatureMapsOptions none;
  EXPECT_THROW(ComputeCurvatureMaps(none), InvalidInputError);
  CurvatureMapsOptions o = SphereOptions();
  o.probe_radius_mm = -1;
  EXPECT_THROW(ComputeCurvatureMaps(o), InvalidInputError);
  o = SphereOptions();
  o.refractive_index = 0.9;
  EXPECT_THROW(ComputeCurvatureMaps(o), InvalidInputError);
  o = SphereOptions();
  o.design_chord_mm = 0;
  EXPECT_THROW(ComputeCurvatureMaps(o), InvalidInputError);
  EXPECT_EQ(FiniteSpanOf({NAN, 2.0, -1.0}).min, -1.0);
  EXPECT_EQ(FiniteSpanOf({NAN, 2.0, -1.0}).max, 2.0);
}

// The median of the finite values.
double Median(std::vector<double> v) {
  v.erase(std::remove_if(v.begin(), v.end(), [](double x) { return !std::isfinite(x); }), v.end());
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v.empty() ? NAN : v[v.size() / 2];
}

// The difference of two cylinder axes, degrees in [0, 90] (an axis is modulo 180).
double AxisDifferenceDeg(double a, double b) {
  const double d = std::fmod(std::abs(a - b), 180.0);
  return std::min(d, 180.0 - d);
}

// A toric design (R 80 / 100 mm, axis 30 deg: 1.3 D cylinder at n = 1.53) and its measurement on
// a 1.5 mm raster, lying on the machine rotated 12 degrees about z and shifted (3, -2, 5) mm.
struct RotatedToric {
  std::filesystem::path design, measured;
  Rigid3d design_from_measurement;  // the truth
};
const RotatedToric& MakeRotatedToric() {
  static const RotatedToric c = [] {
    RotatedToric t;
    const auto dir = testing::ScratchDir();
    nurbs::SampleDesignSpec spec;
    spec.kind = nurbs::SampleDesignKind::kToric;
    spec.blank_diameter_mm = 50;
    spec.axis_deg = 30;
    const auto surface = nurbs::MakeSampleDesign(spec);
    t.design = dir / "toric.step";
    nurbs::WriteDesign(*surface, t.design);
    metrology::MeasurementSpec m;
    m.raster_step_mm = 1.5;
    m.aperture_diameter_mm = 40;
    m.probe_radius_mm = 1.0;
    m.noise_sigma_um = 0.3;
    m.measurement_from_design =
        Rigid3d::FromAxisAngle(Vec3::UnitZ(), 12.0 * M_PI / 180, Vec3(3, -2, 5));
    const auto sm = metrology::GenerateMeasurement(*surface, m);
    t.measured = dir / "toric.xyz";
    metrology::WriteXyz(sm.centres, t.measured, "rotated toric", 15);
    t.design_from_measurement = sm.design_from_measurement;
    return t;
  }();
  return c;
}

CurvatureMapsOptions ToricOptions(const RotatedToric& t) {
  CurvatureMapsOptions o;
  o.design_path = t.design;
  o.design_chord_mm = 0.05;
  o.design_aperture_mm = 40;
  o.measured_path = t.measured;
  o.probe_radius_mm = 1.0;
  o.refractive_index = 1.53;
  return o;
}

TEST(CurvatureMaps, MeasurementRotatedOnTheMachineIsMappedInTheDesignFrame) {
  const RotatedToric& t = MakeRotatedToric();
  const CurvatureMapsResult r = ComputeCurvatureMaps(ToricOptions(t));
  ASSERT_TRUE(r.registration.has_value());
  // A toric is its own image under a half turn about its axis (z(x, y) = z(-x, -y)): the pose is
  // the truth or the truth followed by that half turn, both the same surface in the design frame.
  // Along the torus the fit is weak (0.3 um noise moves it tens of um and a few hundred urad);
  // a map on a 1.5 mm raster needs the pose to far less than a raster step and a degree.
  const Rigid3d half_turn = Rigid3d::FromAxisAngle(Vec3::UnitZ(), M_PI, Vec3::Zero());
  const Rigid3d& found = r.registration->design_from_measurement;
  const Rigid3d& truth = t.design_from_measurement;
  EXPECT_TRUE(testing::PosesNear(found, truth, 50.0, 1000.0) ||
              testing::PosesNear(found, half_turn * truth, 50.0, 1000.0))
      << testing::PosesNear(found, truth, 50.0, 1000.0).message() << "; with a half turn: "
      << testing::PosesNear(found, half_turn * truth, 50.0, 1000.0).message();
  EXPECT_LT(AxisDifferenceDeg(r.registration->rotation_about_axis_deg, 12.0), 0.05)
      << r.registration->rotation_about_axis_deg;
  ASSERT_EQ(r.fields.size(), 2u);
  const SurfacePowerMap& design = r.fields[0];
  const SurfacePowerMap& measured = r.fields[1];
  // The same cylinder axis as the design's, and the raster centred on the design axis.
  const double design_axis = Median(design.axis_deg);
  EXPECT_LT(AxisDifferenceDeg(Median(measured.axis_deg), design_axis), 1.0)
      << Median(measured.axis_deg) << " vs " << design_axis;
  EXPECT_NEAR(Median(measured.cylinder_dpt), Median(design.cylinder_dpt), 0.05);
  Vec3 centroid = Vec3::Zero();
  for (const Vec3& v : measured.mesh.vertices) centroid += v;
  centroid /= static_cast<double>(measured.mesh.NumVertices());
  EXPECT_LT(centroid.head<2>().norm(), 0.05) << centroid.transpose();

  // Without registration the map stays in the machine frame: the axis turned by 12 degrees and
  // the raster about (3, -2).
  CurvatureMapsOptions machine = ToricOptions(t);
  machine.register_measurement = false;
  const CurvatureMapsResult m = ComputeCurvatureMaps(machine);
  EXPECT_FALSE(m.registration.has_value());
  EXPECT_NEAR(AxisDifferenceDeg(Median(m.fields[1].axis_deg), design_axis), 12.0, 1.0);
  Vec3 machine_centroid = Vec3::Zero();
  for (const Vec3& v : m.fields[1].mesh.vertices) machine_centroid += v;
  machine_centroid /= static_cast<double>(m.fields[1].mesh.NumVertices());
  EXPECT_NEAR(machine_centroid.x(), 3.0, 0.05);
  EXPECT_NEAR(machine_centroid.y(), -2.0, 0.05);

  // The pages are written on one scale per map kind.
  const auto dir = testing::ScratchDir();
  const CurvatureMapsWritten w = WriteCurvatureMaps(r, ToricOptions(t), dir / "maps");
  ASSERT_EQ(w.scales.size(), 3u);
  for (const CurvatureMapScale& s : w.scales) EXPECT_EQ(s.clipped.size(), 2u) << s.file;
  EXPECT_GT(std::filesystem::file_size(dir / "maps" / "cylinder.png"), 1000u);
}

// Issue 26: the sample progressive's three gross outliers (40 um) are left out of the measured
// map, as the check leaves them out of its own: no rings of +-2 D around them.
TEST(CurvatureMaps, TheChecksOutliersAreLeftOutOfTheMeasuredMap) {
  CurvatureMapsOptions o;
  const auto dir = testing::SourceDir() / "samples" / "pal";
  o.design_path = dir / "design.step";
  o.measured_path = dir / "measured.xyz";
  o.probe_radius_mm = 1.0;
  o.refractive_index = 1.53;
  const CurvatureMapsResult r = ComputeCurvatureMaps(o);
  ASSERT_TRUE(r.registration);
  EXPECT_EQ(r.registration->outliers, 3u);
  ASSERT_EQ(r.fields.size(), 2u);
  const SurfacePowerMap& measured = r.fields[1];
  EXPECT_EQ(measured.mesh.NumVertices(), r.registration->is_outlier.size() - 3);
  double lo = INFINITY, hi = -INFINITY;
  for (double v : measured.mean_sphere_dpt)
    if (std::isfinite(v)) lo = std::min(lo, v), hi = std::max(hi, v);
  std::cout << "measured mean sphere " << lo << " .. " << hi << " D (design 5.0 .. 7.0 D)\n";
  EXPECT_GT(lo, 4.5);
  EXPECT_LT(hi, 7.5);
}

TEST(CurvatureMaps, TheScaleSaysWhatItClips) {
  // 999 values from 5.000 to 5.998 D and one wild 100 D: the 0.5 % clipped at each end puts the
  // wild value (and a few of the highest) beyond the scale; the count and true range say so.
  CurvatureMapsResult r;
  SurfacePowerMap f;
  f.label = "measured";
  for (int i = 0; i < 999; ++i) f.mean_sphere_dpt.push_back(5.0 + 0.001 * i);
  f.mean_sphere_dpt.push_back(100.0);
  f.mean_sphere_dpt.push_back(NAN);
  r.fields.push_back(f);
  CurvatureMapsOptions o;
  o.maps = CurvatureMapSelection::kMeanSphere;
  const std::vector<CurvatureMapScale> scales = CurvatureMapScales(r, o);
  ASSERT_EQ(scales.size(), 1u);
  const CurvatureMapScale& s = scales[0];
  EXPECT_EQ(s.file, "mean_sphere");
  ASSERT_EQ(s.clipped.size(), 1u);
  const ClippedValues& c = s.clipped[0];
  EXPECT_EQ(c.finite, 1000u);
  EXPECT_LT(s.range.max, 6.0);
  EXPECT_GE(c.above, 1u);
  EXPECT_EQ(c.max, 100.0);
  EXPECT_EQ(c.min, 5.0);
  size_t below = 0, above = 0;
  for (double v : f.mean_sphere_dpt) below += v < s.range.min, above += v > s.range.max;
  EXPECT_EQ(c.below, below);
  EXPECT_EQ(c.above, above);
}

}  // namespace
}  // namespace lensqc::qc
