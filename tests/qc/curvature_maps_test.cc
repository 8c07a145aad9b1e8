// The curvature-map pipeline on the committed sphere sample (R = 88.33 mm, probe ball 1 mm):
// at n = 1.53 its surface power is (n - 1) / R = 6.000 D everywhere and its cylinder 0.
#include "qc/curvature_maps.h"

#include <gtest/gtest.h>

#include <cmath>

#include "core/errors.h"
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
  const std::vector<std::filesystem::path> written = WriteCurvatureMaps(r, o, dir / "maps");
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

}  // namespace
}  // namespace lensqc::qc
