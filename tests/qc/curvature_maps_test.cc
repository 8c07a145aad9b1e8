// The curvature-map pipeline on the committed sphere sample (R = 88.33 mm, probe ball 1 mm):
// at n = 1.53 its surface power is (n - 1) / R = 6.000 D everywhere and its cylinder 0. A toric
// measured rotated 12 degrees on the machine: registered first, its map is in the design frame
// (cylinder axis and position as the design's). What a colour scale clips is counted.
#include "qc/check/curvature_maps.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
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
  o.design_grid_mm = 1.0;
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
  // Every node has its value; those beyond the aperture (one ring, so that the map is drawn to
  // its edge) are not inside.
  ASSERT_EQ(f.inside.size(), f.mesh.NumVertices());
  for (size_t i = 0; i < f.mesh.NumVertices(); ++i) {
    EXPECT_TRUE(std::isfinite(f.mean_sphere_dpt[i]));
    EXPECT_EQ(f.inside[i] != 0, f.mesh.vertices[i].head<2>().norm() <= 20.0);
    EXPECT_LE(f.mesh.vertices[i].head<2>().norm(), 20.0 + 1.5 * o.design_grid_mm);
  }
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
  o.design_grid_mm = 0;
  EXPECT_THROW(ComputeCurvatureMaps(o), InvalidInputError);
  o = SphereOptions();
  o.scale_clip_percent = 20;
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
  o.design_grid_mm = 1.0;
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

// Issue 33.6: the design map is the exact surface on a regular grid of the chosen step (a node on
// the axis), its values exact: the sphere's power at every node, the sag over the node.
TEST(CurvatureMaps, TheDesignIsEvaluatedExactlyOnARegularGrid) {
  CurvatureMapsOptions o = SphereOptions();
  o.measured_path.clear();
  o.design_grid_mm = 0.5;
  o.design_aperture_mm = 30;
  const CurvatureMapsResult r = ComputeCurvatureMaps(o);
  ASSERT_EQ(r.fields.size(), 1u);
  const SurfacePowerMap& f = r.fields[0];
  EXPECT_EQ(f.grid_mm, 0.5);
  size_t inside = 0;
  const double radius_mm = 88.33;
  for (size_t i = 0; i < f.mesh.NumVertices(); ++i) {
    const Vec3& v = f.mesh.vertices[i];
    EXPECT_NEAR(v.x() / 0.5, std::round(v.x() / 0.5), 1e-6) << v.transpose();
    EXPECT_NEAR(v.y() / 0.5, std::round(v.y() / 0.5), 1e-6) << v.transpose();
    EXPECT_NEAR(std::abs(f.mean_sphere_dpt[i]), kSpherePowerDpt, 1e-3);
    inside += f.inside[i];
    // The sphere's sag between nodes: z differences as the sphere has them.
    const auto sag = [&](const Vec3& p) {
      return radius_mm - std::sqrt(radius_mm * radius_mm - p.head<2>().squaredNorm());
    };
    const Vec3& first = f.mesh.vertices[0];
    EXPECT_NEAR(std::abs(v.z() - first.z()), std::abs(sag(v) - sag(first)), 1e-3);
  }
  // The 30 mm disc on a 0.5 mm grid: about pi 30^2 / 4 / 0.25 = 2 827 nodes.
  EXPECT_NEAR(static_cast<double>(inside), M_PI * 900 / 4 / 0.25, 60);
  ASSERT_EQ(f.outline_mm.size(), 720u);
  for (const Vec2& q : f.outline_mm) EXPECT_NEAR(q.norm(), 15.0, 1e-9);
  // The CSV has the nodes inside the aperture only.
  const auto dir = testing::ScratchDir();
  WriteCurvatureMaps(r, o, dir / "maps");
  std::ifstream csv(dir / "maps" / "design_power.csv");
  size_t lines = 0;
  for (std::string line; std::getline(csv, line);) ++lines;
  EXPECT_EQ(lines, inside + 1);
  // A coarser grid is coarser.
  o.design_grid_mm = 1.0;
  const CurvatureMapsResult coarse = ComputeCurvatureMaps(o);
  EXPECT_LT(coarse.fields[0].mesh.NumVertices(), f.mesh.NumVertices() / 3);
}

// Issue 33.6: an axis is in [0, 180), and none is given where the cylinder is below the map's
// noise: a sphere's design has no axis anywhere, its measurement none where its cylinder is
// noise; a toric of 1.3 D has its axis everywhere.
TEST(CurvatureMaps, NoAxisWhereTheCylinderIsBelowItsNoise) {
  const CurvatureMapsResult sphere = ComputeCurvatureMaps(SphereOptions());
  ASSERT_EQ(sphere.fields.size(), 2u);
  const SurfacePowerMap& design = sphere.fields[0];
  EXPECT_EQ(design.axis_noise_dpt, kAxisLeastCylinderDpt);
  for (double a : design.axis_deg) EXPECT_TRUE(std::isnan(a));
  const SurfacePowerMap& measured = sphere.fields[1];
  EXPECT_GE(measured.axis_noise_dpt, kAxisLeastCylinderDpt);
  size_t with_axis = 0;
  for (size_t i = 0; i < measured.axis_deg.size(); ++i) {
    EXPECT_EQ(std::isfinite(measured.axis_deg[i]), measured.cylinder_dpt[i] > measured.axis_noise_dpt);
    with_axis += std::isfinite(measured.axis_deg[i]);
  }
  // The sample's noise-free points: no cylinder above the least count, no axis (noise alone, the
  // 95th percentile would leave about 5 % of the points one).
  EXPECT_LT(with_axis, measured.axis_deg.size() / 5) << "noise " << measured.axis_noise_dpt << " D";
  std::cout << "sphere measured: axis noise " << measured.axis_noise_dpt << " D, " << with_axis
            << " of " << measured.axis_deg.size() << " points with an axis\n";
  const RotatedToric& t = MakeRotatedToric();
  CurvatureMapsOptions o = ToricOptions(t);
  o.measured_path.clear();
  const CurvatureMapsResult toric = ComputeCurvatureMaps(o);
  for (double a : toric.fields[0].axis_deg) {
    ASSERT_TRUE(std::isfinite(a));
    EXPECT_GE(a, 0.0);
    EXPECT_LT(a, 180.0);
  }
  // One axis over the whole toric (the spec's 30 deg meridian or its perpendicular, by the plus
  // cylinder convention), never written 180.
  const double axis = Median(toric.fields[0].axis_deg);
  EXPECT_LT(std::min(AxisDifferenceDeg(axis, 30.0), AxisDifferenceDeg(axis, 120.0)), 0.5) << axis;
  for (double a : toric.fields[0].axis_deg) EXPECT_LT(AxisDifferenceDeg(a, axis), 0.5);
  // Its measurement (0.3 um noise, a 1.5 mm raster): a noise level of its own, far under the
  // 1.3 D cylinder, which keeps its axis nearly everywhere.
  o.measured_path = t.measured;
  o.register_measurement = false;
  const CurvatureMapsResult measured_toric = ComputeCurvatureMaps(o);
  const SurfacePowerMap& m = measured_toric.fields[1];
  size_t m_axes = 0;
  for (double a : m.axis_deg) m_axes += std::isfinite(a);
  std::cout << "toric measured: axis noise " << m.axis_noise_dpt << " D, " << m_axes << " of "
            << m.axis_deg.size() << " points with an axis\n";
  EXPECT_LT(m.axis_noise_dpt, 0.5);
  EXPECT_GT(m_axes, m.axis_deg.size() * 95 / 100);
}

// Issue 33.6: reference points given are read and marked on every map.
TEST(CurvatureMaps, ReferencePointsAreMarkedOnTheMaps) {
  const auto dir = testing::ScratchDir();
  {
    std::ofstream f(dir / "points.json");
    f << R"({"DRP": [0, 8], "NRP": [0, -14]})";
  }
  CurvatureMapsOptions o = SphereOptions();
  o.measured_path.clear();
  o.reference_points_path = dir / "points.json";
  const CurvatureMapsResult r = ComputeCurvatureMaps(o);
  ASSERT_EQ(r.reference_points.size(), 2u);
  EXPECT_EQ(r.reference_points[0].first, "DRP");
  EXPECT_EQ(r.reference_points[1].second, Vec2(0, -14));
  o.reference_points_path = dir / "absent.json";
  EXPECT_ANY_THROW(ComputeCurvatureMaps(o));
}

// The measured map, registered into the design frame, is clipped to the design map's outline as
// the design map is: the sphere's 1 mm raster with a 40 mm aperture: the points inside the circle
// are inside (and have their values), those beyond the ring of triangles that cross the edge have
// none, and the CSV holds the inside points only.
TEST(CurvatureMaps, TheMeasuredMapIsClippedToTheDesignsAperture) {
  CurvatureMapsOptions o = SphereOptions();
  o.design_aperture_mm = 40;
  const CurvatureMapsResult r = ComputeCurvatureMaps(o);
  ASSERT_TRUE(r.registration.has_value());
  ASSERT_EQ(r.fields.size(), 2u);
  const SurfacePowerMap& m = r.fields[1];
  EXPECT_EQ(m.outline_mm, r.fields[0].outline_mm);
  ASSERT_EQ(m.inside.size(), m.mesh.NumVertices());
  size_t inside = 0, beyond = 0;
  for (size_t i = 0; i < m.mesh.NumVertices(); ++i) {
    const double radius = m.mesh.vertices[i].head<2>().norm();
    inside += m.inside[i];
    if (std::abs(radius - 20.0) > 0.01) {
      EXPECT_EQ(m.inside[i] != 0, radius < 20.0) << radius;
    }
    if (m.inside[i]) {
      EXPECT_TRUE(std::isfinite(m.mean_sphere_dpt[i])) << radius;
    }
    if (radius > 22.0) {
      EXPECT_FALSE(std::isfinite(m.mean_sphere_dpt[i])) << radius;
      EXPECT_FALSE(std::isfinite(m.cylinder_dpt[i])) << radius;
      ++beyond;
    }
  }
  EXPECT_GT(inside, 1000u);  // a 40 mm circle on a 1 mm raster: about 1 257 points
  EXPECT_GT(beyond, 1000u);  // of the 2 821 on the 60 mm disc
  const auto dir = testing::ScratchDir();
  WriteCurvatureMaps(r, o, dir / "maps");
  std::ifstream csv(dir / "maps" / "measured_power.csv");
  size_t rows = 0;
  for (std::string line; std::getline(csv, line);) ++rows;
  EXPECT_EQ(rows, inside + 1);  // and the header
  EXPECT_GT(std::filesystem::file_size(dir / "maps" / "mean_sphere.png"), 1000u);
}

TEST(CurvatureMaps, TheScaleSaysWhatItClips) {
  // 999 values from 5.000 to 5.998 D and one wild 100 D: told to clip 0.5 % at each end, the
  // scale puts the wild value (and a few of the highest) beyond it; the count and true range say
  // so.
  CurvatureMapsResult r;
  SurfacePowerMap f;
  f.label = "measured";
  for (int i = 0; i < 999; ++i) f.mean_sphere_dpt.push_back(5.0 + 0.001 * i);
  f.mean_sphere_dpt.push_back(100.0);
  f.mean_sphere_dpt.push_back(NAN);
  r.fields.push_back(f);
  CurvatureMapsOptions o;
  o.maps = CurvatureMapSelection::kMeanSphere;
  // By default the scale is the data's: nothing beyond it (issue 33.6).
  const std::vector<CurvatureMapScale> to_data = CurvatureMapScales(r, o);
  ASSERT_EQ(to_data.size(), 1u);
  EXPECT_EQ(to_data[0].clipped[0].below + to_data[0].clipped[0].above, 0u);
  EXPECT_EQ(to_data[0].range.min, 5.0);
  EXPECT_EQ(to_data[0].range.max, 100.0);
  o.scale_clip_percent = 0.5;  // told to clip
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
