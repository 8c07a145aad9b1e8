// Known answers of the lens's power from both surfaces (issue 29): the thick-lens formula on
// power matrices by hand, a made back turned by 4 degrees, a thickness error, the prism of a wedge,
// a tilt and a decentration (Prentice), a plano-parallel plate, the cylinder transposition, the
// mirror of a back measured from its own side; the off-axis accuracy of the on-axis formula with
// local curvatures against a real-ray trace; the prescription's text and the criteria.
#include "qc/lens/lens_power.h"

#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <cmath>
#include <cstdio>
#include <string>

#include "core/errors.h"
#include "nurbs/sample_designs.h"

namespace lensqc::qc {
namespace {

constexpr double kN = 1.6;
constexpr double kRad = M_PI / 180.0;

// A placement: turned about z by `turn_deg`, then tilted by `tilt_deg` about `tilt_axis`, the own
// origin at `origin_mm`.
Rigid3d Place(const Vec3& origin_mm,
              double turn_deg = 0,
              double tilt_deg = 0,
              const Vec3& tilt_axis = Vec3::UnitX()) {
  const Eigen::Quaterniond q(Eigen::AngleAxisd(tilt_deg * kRad, tilt_axis.normalized()) *
                             Eigen::AngleAxisd(turn_deg * kRad, Vec3::UnitZ()));
  return Rigid3d(q, origin_mm);
}

// Curvature (1/mm, lens convention) of a front / back surface of power `f_dpt`.
double FrontK(double f_dpt) { return f_dpt / (kN - 1.0) / 1000.0; }
double BackK(double f_dpt) { return f_dpt / (1.0 - kN) / 1000.0; }

Mat2 Sphere(double f_dpt) { return f_dpt * Mat2::Identity(); }

double MaxAbsEigen(const Mat2& m) {
  Eigen::SelfAdjointEigenSolver<Mat2> es(0.5 * (m + m.transpose()));
  return es.eigenvalues().cwiseAbs().maxCoeff();
}

TEST(LensPower, ThickLensExampleOfTheStandardsNotes) {
  // LENS-STANDARDS.md: n 1.586, F1 +10.25 D, F2 -3.00 D, t 4 mm -> +7.52 D.
  const Mat2 fv = BackVertexPower(Sphere(10.25), Sphere(-3.0), 4.0, 1.586);
  EXPECT_NEAR(fv(0, 0), 10.25 / (1.0 - 0.004 / 1.586 * 10.25) - 3.0, 1e-12);
  EXPECT_NEAR(fv(0, 0), 7.52, 0.005);
  EXPECT_NEAR(fv(0, 1), 0.0, 1e-15);
}

TEST(LensPower, SphericalFrontToricBackOnAxisByHand) {
  // F1 = +5 D sphere; the back -7 D in the 30 deg meridian, -9 D in the 120 deg one; t 4 mm,
  // n 1.6. By hand: F1 / (1 - t/n F1) = 5 / (1 - 0.0025 * 5) = 5.0632911 D, added to each of the
  // back's principal powers: -1.9367089 D at 30, -3.9367089 D at 120.
  const Mat2 f1 = FrontPowerMatrix(Sphere(5.0 / (kN - 1.0)), kN);
  const Mat2 f2 =
      BackPowerMatrix(ToricCurvatureMatrixPerM(-7.0 / (1 - kN), -9.0 / (1 - kN), 30), kN);
  const Mat2 fv = BackVertexPower(f1, f2, 4.0, kN);
  const double s = 5.0 / 0.9875;
  const SphereCylinder minus = ToSphereCylinder(fv, CylinderForm::kMinus);
  EXPECT_NEAR(minus.sphere_dpt, -7.0 + s, 1e-12);
  EXPECT_NEAR(minus.cylinder_dpt, -2.0, 1e-12);
  EXPECT_NEAR(minus.axis_deg, 30.0, 1e-9);
  const SphereCylinder plus = ToSphereCylinder(fv, CylinderForm::kPlus);
  EXPECT_NEAR(plus.sphere_dpt, -9.0 + s, 1e-12);
  EXPECT_NEAR(plus.cylinder_dpt, 2.0, 1e-12);
  EXPECT_NEAR(plus.axis_deg, 120.0, 1e-9);
  // The same lens traced with real rays at its centre (the tracer's own check).
  const BiconicSurface front(FrontK(5.0), FrontK(5.0));
  const BiconicSurface back(BackK(-7.0), BackK(-9.0));
  const LensPointPower p = PowerThroughLens({&front, Place(Vec3::Zero())},
                                            {&back, Place(Vec3(0, 0, -4.0), 30)}, Vec2::Zero(), kN);
  EXPECT_LT(MaxAbsEigen(p.traced_dpt - fv), 1e-6);
  EXPECT_LT(MaxAbsEigen(p.local_formula_dpt - fv), 1e-6);
  EXPECT_NEAR(p.thickness_mm, 4.0, 1e-12);
  EXPECT_NEAR(p.prism.prism_dpt, 0.0, 1e-9);
}

TEST(LensPower, MadeBackTurnedFourDegreesTurnsTheLensAxis) {
  // Design: +6 D spherical front, back -2 D minus cylinder at 30 on a -8 D base; the made back is
  // turned by 4 degrees (counter-clockwise seen from the front). The lens's cylinder turns with it.
  const Mat2 f1 = FrontPowerMatrix(Sphere(6.0 / (kN - 1.0)), kN);
  auto back = [](double axis_deg) {
    return BackPowerMatrix(ToricCurvatureMatrixPerM(-6.0 / (1 - kN), -8.0 / (1 - kN), axis_deg),
                           kN);
  };
  const Mat2 design = BackVertexPower(f1, back(30), 5.0, kN);
  const Mat2 made = BackVertexPower(f1, back(34), 5.0, kN);
  const SphereCylinder rx = ToSphereCylinder(design, CylinderForm::kMinus);
  const PowerComparison c = ComparePower(made, rx);
  EXPECT_NEAR(c.axis_error_deg, 4.0, 1e-9);
  EXPECT_NEAR(c.sphere_error_dpt, 0.0, 1e-12);
  EXPECT_NEAR(c.cylinder_error_dpt, 0.0, 1e-12);
  // A 4 deg turn of a 2 D cylinder is a 2 C sin(4 deg) = 0.279 D cross-cylinder error.
  EXPECT_NEAR(c.vector_error.cylinder_error_dpt, 2 * 2.0 * std::sin(4 * kRad), 1e-12);
  // A toric front: the lens's axis is no longer the back's, and turning the back still shows.
  const Mat2 f1_toric = FrontPowerMatrix(ToricCurvatureMatrixPerM(6.0 / 0.6, 7.0 / 0.6, 0), kN);
  const PowerComparison ct = ComparePower(
      BackVertexPower(f1_toric, back(34), 5.0, kN),
      ToSphereCylinder(BackVertexPower(f1_toric, back(30), 5.0, kN), CylinderForm::kMinus));
  EXPECT_GT(std::abs(ct.axis_error_deg), 1.0);
  EXPECT_GT(std::abs(ct.axis_error_deg - 4.0), 1e-3);
}

TEST(LensPower, ThicknessErrorChangesPowerByF1SquaredDtOverN) {
  const Mat2 f1 = Sphere(8.0), f2 = Sphere(-2.0);
  const double t = 5.0, dt = 0.3;
  const double dfv =
      BackVertexPower(f1, f2, t + dt, kN)(0, 0) - BackVertexPower(f1, f2, t, kN)(0, 0);
  const double approx = 8.0 * 8.0 * dt * 1e-3 / kN;  // 0.012 D
  EXPECT_NEAR(dfv / approx, 1.0, 0.06);              // (1 - tau F1)^-2 = 1.05 here
  const double tau0 = t * 1e-3 / kN, tau1 = (t + dt) * 1e-3 / kN;
  EXPECT_NEAR(dfv, 64.0 * (tau1 - tau0) / ((1 - 8 * tau0) * (1 - 8 * tau1)), 1e-12);
  // A cylinder in the front: each meridian by its own F1^2.
  const Mat2 f1c = ToricCurvatureMatrixPerM(8.0, 4.0, 0);
  const Mat2 d = BackVertexPower(f1c, f2, t + dt, kN) - BackVertexPower(f1c, f2, t, kN);
  EXPECT_NEAR(d(0, 0) / (64 * dt * 1e-3 / kN), 1.0, 0.06);
  EXPECT_NEAR(d(1, 1) / (16 * dt * 1e-3 / kN), 1.0, 0.03);
}

TEST(LensPower, PlanoParallelPlateHasNoPowerAndNoPrism) {
  EXPECT_EQ(MaxAbsEigen(BackVertexPower(Mat2::Zero(), Mat2::Zero(), 3.0, kN)), 0.0);
  const BiconicSurface plane(0, 0);
  for (double tilt_deg : {0.0, 10.0, 25.0}) {
    // Both faces tilted together: the ray is displaced, not deviated.
    const Vec3 axis(1, 1, 0);
    const PlacedSurface front{&plane, Place(Vec3::Zero(), 0, tilt_deg, axis)};
    const PlacedSurface back{&plane, Place(Vec3(0, 0, -3.0), 0, tilt_deg, axis)};
    const LensPointPower p = PowerThroughLens(front, back, Vec2(1.0, -2.0), kN);
    EXPECT_LT(p.prism.prism_dpt, 1e-12) << tilt_deg;
    EXPECT_LT(MaxAbsEigen(p.traced_dpt), 1e-9) << tilt_deg;
    EXPECT_LT(MaxAbsEigen(p.local_formula_dpt), 1e-12) << tilt_deg;
    const Vec3 n = front.lens_from_own.rotation * Vec3::UnitZ();
    EXPECT_LT(PrismFromNormals(n, n, kN).prism_dpt, 1e-12);
  }
}

TEST(LensPower, WedgePrismIsNMinusOneTimesItsAngle) {
  // A plane front and a plane back tilted by a about x: the back rises towards +y, the lens is
  // thinner there, base down (270). Exactly asin(n sin a) - a of deviation.
  const BiconicSurface plane(0, 0);
  for (double a_deg : {0.5, 1.0, 3.0}) {
    const PlacedSurface front{&plane, Place(Vec3::Zero())};
    const PlacedSurface back{&plane, Place(Vec3(0, 0, -3.0), 0, a_deg)};
    const LensPointPower p = PowerThroughLens(front, back, Vec2::Zero(), kN);
    const double a = a_deg * kRad;
    EXPECT_NEAR(p.prism.prism_dpt, 100 * std::tan(std::asin(kN * std::sin(a)) - a), 1e-10);
    EXPECT_NEAR(p.prism.prism_dpt / (100 * (kN - 1) * a), 1.0, 0.01 * a_deg);
    EXPECT_NEAR(p.prism.base_deg, 270.0, 1e-9);
    EXPECT_LT(MaxAbsEigen(p.traced_dpt), 1e-9);
  }
  const Prism up = PrismFromNormals(Vec3(0, -std::sin(kRad), std::cos(kRad)), Vec3::UnitZ(), kN);
  EXPECT_NEAR(up.base_deg, 90.0, 1e-9);  // the front rising towards +y: thicker there
  EXPECT_EQ(SplitPrism(up, 'R').vertical_base, "up");
}

TEST(LensPower, TiltBetweenTheSurfacesGivesThePrenticePrism) {
  // A +4 D lens whose back sphere is tilted by b about its apex (about y): its centre of curvature
  // moves by R2 b along x, Prentice's c F2 = (n - 1) b; in prism dioptres 100 (n - 1) b.
  const BiconicSurface front(FrontK(6.0), FrontK(6.0)), back(BackK(-2.0), BackK(-2.0));
  const double b_deg = 0.5;
  const LensPointPower p =
      PowerThroughLens({&front, Place(Vec3::Zero())},
                       {&back, Place(Vec3(0, 0, -4.0), 0, b_deg, Vec3::UnitY())}, Vec2::Zero(), kN);
  // To first order the reversed ray meets the front t b off centre, where the front's normal
  // leans by t b K1 the same way: the wedge there is b (1 - t K1) (0.96 b for this 4 mm lens).
  const double expected = 100 * (kN - 1) * b_deg * kRad * (1 - 4.0 * FrontK(6.0));
  EXPECT_NEAR(p.prism.prism_dpt / expected, 1.0, 0.002) << p.prism.prism_dpt;
  // Turned by +b about y the back's apex normal leans to +x: the back falls away towards +x,
  // the lens is thicker there, base out along +x (0 deg).
  EXPECT_NEAR(p.prism.Components().y(), 0.0, 1e-9);
  EXPECT_GT(p.prism.Components().x(), 0.0);
  // A decentred lens: the focimeter's ray at 5 mm above the centre of a plus lens, base down,
  // Prentice c F with c = 0.5 cm and F the back vertex power.
  const LensPointPower d = PowerThroughLens({&front, Place(Vec3::Zero())},
                                            {&back, Place(Vec3(0, 0, -4.0))}, Vec2(0, 5.0), kN);
  const Mat2 fv = BackVertexPower(Sphere(6.0), Sphere(-2.0), 4.0, kN);
  const Prism prentice = PrenticePrism(fv, Vec2(0, 5.0));
  EXPECT_NEAR(prentice.base_deg, 270.0, 1e-9);
  EXPECT_NEAR(d.prism.base_deg, 270.0, 1e-6);
  EXPECT_NEAR(d.prism.prism_dpt / prentice.prism_dpt, 1.0, 0.03)
      << d.prism.prism_dpt << " vs " << prentice.prism_dpt;
  std::printf(
      "prism: tilt %.1f deg -> %.5f (100(n-1)b(1-tK1) %.5f); decentred 5 mm -> %.4f (Prentice "
      "%.4f)\n",
      b_deg, p.prism.prism_dpt, expected, d.prism.prism_dpt, prentice.prism_dpt);
}

// A power vector's matrix and back: the made lens adds the back's power-vector error as a matrix.
TEST(LensPower, PowerVectorAndMatrixAreInverse) {
  const PowerVector v{1.25, -0.375, 0.5};
  const Mat2 m = MatrixOfPowerVector(v);
  EXPECT_DOUBLE_EQ(m(0, 1), m(1, 0));
  const PowerVector back = PowerVectorOf(m);
  EXPECT_DOUBLE_EQ(back.m_dpt, v.m_dpt);
  EXPECT_DOUBLE_EQ(back.j0_dpt, v.j0_dpt);
  EXPECT_DOUBLE_EQ(back.j45_dpt, v.j45_dpt);
}

TEST(LensPower, MinusPlusCylinderTranspositionRoundTrip) {
  for (const SphereCylinder& sc :
       {SphereCylinder{+1.25, -0.50, 180 - 1e-13}, SphereCylinder{-3.0, 1.75, 15},
        SphereCylinder{0.0, -2.25, 90}, SphereCylinder{4.0, 0.0, 0}}) {
    const SphereCylinder t = Transpose(sc);
    const SphereCylinder back = Transpose(t);
    EXPECT_NEAR(back.sphere_dpt, sc.sphere_dpt, 1e-12);
    EXPECT_NEAR(back.cylinder_dpt, sc.cylinder_dpt, 1e-12);
    EXPECT_NEAR(AxisDifferenceDeg(back.axis_deg, sc.axis_deg), 0.0, 1e-9);
    EXPECT_LT(MaxAbsEigen(PowerMatrixOf(t) - PowerMatrixOf(sc)), 1e-12);
    const SphereCylinder minus = ToSphereCylinder(PowerMatrixOf(sc), CylinderForm::kMinus);
    EXPECT_LE(minus.cylinder_dpt, 0.0);
    EXPECT_LT(MaxAbsEigen(PowerMatrixOf(minus) - PowerMatrixOf(sc)), 1e-12);
  }
  const Prescription plus = ParsePrescription("-1.00 +0.75 x 10 2.25");
  EXPECT_EQ(FormatPrescription(plus), "-0.25 -0.75 100 +2.25");
  EXPECT_EQ(FormatPrescription(plus, CylinderForm::kPlus), "-1.00 +0.75 10 +2.25");
  const Prescription again = ParsePrescription(FormatPrescription(plus));
  EXPECT_LT(MaxAbsEigen(PowerMatrixOf(again.distance) - PowerMatrixOf(plus.distance)), 1e-12);
  EXPECT_EQ(FormatPrescription(ParsePrescription("+2 -0.5x180")), "+2.00 -0.50 0");
  EXPECT_EQ(FormatPrescription(ParsePrescription("-0.001 0 77")), "+0.00 +0.00 0");
}

TEST(LensPower, BackMeasuredFromItsOwnSideIsMirrored) {
  // The back measured eye side up: a concave toric (K_own < 0), its minus cylinder at 30 deg in
  // its own frame. Seen from the front the lens's axis is at 150 deg.
  EXPECT_NEAR(MirrorAxisDeg(30), 150, 1e-12);
  EXPECT_NEAR(MirrorAxisDeg(0), 0, 1e-12);
  EXPECT_NEAR(MirrorAxisDeg(90), 90, 1e-12);
  const double k_along = -4.0 / (kN - 1.0), k_across = -6.0 / (kN - 1.0);  // 1/m, own convention
  const Mat2 k_own = ToricCurvatureMatrixPerM(k_along, k_across, 30);
  const Mat2 f2 = BackPowerMatrixFromOwnSide(k_own, kN, BackOwnFrame::kTurnedOverAboutY);
  EXPECT_NEAR(ToSphereCylinder(f2, CylinderForm::kMinus).axis_deg, 150.0, 1e-9);
  EXPECT_NEAR(ToSphereCylinder(f2, CylinderForm::kMinus).sphere_dpt, -4.0, 1e-12);
  const Mat2 f1 = FrontPowerMatrix(Sphere(6.0 / (kN - 1.0)), kN);
  const Mat2 fv = BackVertexPower(f1, f2, 4.0, kN);
  EXPECT_NEAR(ToSphereCylinder(fv, CylinderForm::kMinus).axis_deg, 150.0, 1e-9);
  // The same back as a surface in its own frame turned over onto the lens (180 deg about y):
  // the real-ray trace reads the mirrored axis too, and the formula's matrix.
  const BiconicSurface own(k_along / 1000.0, k_across / 1000.0);
  const BiconicSurface front(FrontK(6.0), FrontK(6.0));
  const Rigid3d lens_from_own =
      Rigid3d(Eigen::Quaterniond(Eigen::AngleAxisd(M_PI, Vec3::UnitY())), Vec3(0, 0, -4.0)) *
      Place(Vec3::Zero(), 30);
  const LensPointPower p =
      PowerThroughLens({&front, Place(Vec3::Zero())}, {&own, lens_from_own}, Vec2::Zero(), kN);
  EXPECT_LT(MaxAbsEigen(p.traced_dpt - fv), 1e-6);
  EXPECT_NEAR(ToSphereCylinder(p.traced_dpt, CylinderForm::kMinus).axis_deg, 150.0, 1e-6);
  // A back turned by +4 deg in its own frame turns the lens's axis by -4 deg seen from the front.
  const Mat2 turned =
      BackVertexPower(f1,
                      BackPowerMatrixFromOwnSide(ToricCurvatureMatrixPerM(k_along, k_across, 34),
                                                 kN, BackOwnFrame::kTurnedOverAboutY),
                      4.0, kN);
  EXPECT_NEAR(ComparePower(turned, ToSphereCylinder(fv, CylinderForm::kMinus)).axis_error_deg, -4.0,
              1e-9);
  // A back frame mirrored in z only (x, y kept, nurbs' kBack): the axis is the lens's as it is.
  const Mat2 kept = BackPowerMatrixFromOwnSide(k_own, kN, BackOwnFrame::kMirroredInZ);
  EXPECT_NEAR(ToSphereCylinder(kept, CylinderForm::kMinus).axis_deg, 30.0, 1e-9);
  EXPECT_NEAR(ToSphereCylinder(kept, CylinderForm::kMinus).sphere_dpt, -4.0, 1e-12);
}

// The same lenses from ExactSurfaces (nurbs' exact rational B-spline samples): a spherical front
// in the lens frame and a toric back in nurbs' kBack convention (z mirrored, x and y kept).
TEST(LensPowerExact, SampleDesignsGiveTheFormulaOnAxisAndThePencilOffAxis) {
  const double n = 1.53, t = 4.0;
  nurbs::SampleDesignSpec fs;
  fs.kind = nurbs::SampleDesignKind::kSphere;
  fs.radius_mm = 1000 * (n - 1) / 6.0;  // +6 D
  nurbs::SampleDesignSpec bs;
  bs.kind = nurbs::SampleDesignKind::kToric;
  bs.side = nurbs::SampleSide::kBack;
  bs.radius_x_mm = 1000 * (n - 1) / 4.0;  // -4 D in the meridian at 20 deg
  bs.radius_y_mm = 1000 * (n - 1) / 6.0;  // -6 D at 110
  bs.axis_deg = 20;
  const auto front = nurbs::MakeSampleDesign(fs);
  const auto back = nurbs::MakeSampleDesign(bs);
  const SurfaceFrame front_frame;
  SurfaceFrame back_frame;
  back_frame.mirrored_in_z = true;
  back_frame.lens_from_surface.translation = Vec3(0, 0, -t);
  const ExactLensPoint c =
      PowerThroughLens(*front, front_frame, *back, back_frame, Vec2::Zero(), n);
  const Mat2 f2 = BackPowerMatrix(
      ToricCurvatureMatrixPerM(1000 / bs.radius_x_mm, 1000 / bs.radius_y_mm, 20), n);
  const Mat2 fv = BackVertexPower(Sphere(6.0), f2, t, n);
  EXPECT_LT(MaxAbsEigen(c.power_dpt - fv), 1e-6);
  EXPECT_NEAR(c.thickness_mm, t, 1e-6);
  EXPECT_LT(c.prism.prism_dpt, 1e-6);
  const SphereCylinder sc = ToSphereCylinder(c.power_dpt, CylinderForm::kMinus);
  EXPECT_NEAR(sc.axis_deg, 20.0, 1e-4);
  EXPECT_NEAR(sc.cylinder_dpt, -2.0, 1e-6);
  // Off axis, two spheres: the ExactSurface reading equals the analytic lens's pencil and trace.
  bs.kind = nurbs::SampleDesignKind::kSphere;
  bs.radius_mm = bs.radius_x_mm;
  const auto back_sphere = nurbs::MakeSampleDesign(bs);
  const BiconicSurface af(1 / fs.radius_mm, 1 / fs.radius_mm),
      ab(1 / bs.radius_mm, 1 / bs.radius_mm);
  for (const Vec2& xy : {Vec2(5, 3), Vec2(-12, 8), Vec2(0, -20)}) {
    const ExactLensPoint e = PowerThroughLens(*front, front_frame, *back_sphere, back_frame, xy, n);
    const LensPointPower a =
        PowerThroughLens({&af, Place(Vec3::Zero())}, {&ab, Place(Vec3(0, 0, -t))}, xy, n);
    EXPECT_LT(MaxAbsEigen(e.power_dpt - a.traced_dpt), 1e-6) << xy.transpose();
    EXPECT_NEAR(e.prism.prism_dpt, a.prism.prism_dpt, 1e-6) << xy.transpose();
    EXPECT_NEAR(e.prism.base_deg, a.prism.base_deg, 1e-4) << xy.transpose();
    EXPECT_NEAR(e.thickness_mm, a.thickness_mm, 1e-6) << xy.transpose();
  }
}

TEST(LensPower, PrescriptionTextErrorsNameTheOption) {
  for (const char* bad :
       {"", "abc", "-1 -0.5", "-1 -0.5 90 1 2", "-1 -0.5 200", "31 0 0", "-1 -16 0", "1 -1 90 6",
        "1 -1 90 -1", "1 x -1 90", "1 -1 nan", "1 -1 x", "1 -1 90 2 x"}) {
    try {
      ParsePrescription(bad);
      ADD_FAILURE() << "accepted '" << bad << "'";
    } catch (const InvalidInputError& e) {
      const std::string what = e.what();
      EXPECT_NE(what.find("--rx"), std::string::npos) << what;
      EXPECT_EQ(what.find('\n'), std::string::npos) << what;
    }
  }
  const Prescription rx = ParsePrescription("  +30 -15 X180 5 ");
  EXPECT_EQ(rx.distance.axis_deg, 0.0);
  EXPECT_EQ(*rx.addition_dpt, 5.0);
  EXPECT_FALSE(ParsePrescription("-1 -1 90").addition_dpt.has_value());
}

TEST(LensPower, ComparisonWrapsTheAxisAndMatchesMeridians) {
  const SphereCylinder rx{-2.0, -1.0, 178};
  const PowerComparison c = ComparePower(PowerMatrixOf({-1.9, -1.2, 2}), rx);
  EXPECT_NEAR(c.axis_error_deg, 4.0, 1e-9);
  EXPECT_NEAR(c.sphere_error_dpt, 0.1, 1e-12);
  EXPECT_NEAR(c.cylinder_error_dpt, -0.2, 1e-12);
  EXPECT_NEAR(c.meridian_error_dpt, 0.1, 1e-12);  // -3.1 vs -3.0 and -1.9 vs -2.0
  EXPECT_TRUE(std::isnan(ComparePower(Sphere(-2), SphereCylinder{-2, 0, 0}).axis_error_deg));
  // Plus-form prescription, the same lens: no error at all.
  const PowerComparison same = ComparePower(PowerMatrixOf(rx), Transpose(rx));
  EXPECT_NEAR(same.meridian_error_dpt, 0.0, 1e-12);
  EXPECT_NEAR(same.axis_error_deg, 0.0, 1e-9);
  EXPECT_NEAR(same.vector_error.cylinder_error_dpt, 0.0, 1e-12);
}

TEST(LensPower, SensitivitiesToThicknessAndIndexAndTheirUncertainty) {
  // Spheres: K1 for +8 D at n 1.6, K2 for -2 D; t 5 mm.
  const double k1 = 8.0 / 0.6, k2 = 2.0 / 0.6, t = 5.0;
  const BackVertexSensitivity s = BackVertexSensitivities(Sphere(k1), Sphere(k2), t, kN);
  const double f1 = (kN - 1) * k1, tau = t * 1e-3 / kN, q = (1 - tau * f1) * (1 - tau * f1);
  EXPECT_NEAR(s.per_mm(0, 0), f1 * f1 / (kN * q) * 1e-3, 1e-9);  // 0.0421 D/mm
  EXPECT_NEAR(s.per_index(0, 0), (k1 - f1 * f1 * t * 1e-3 / (kN * kN)) / q - k2, 1e-6);
  EXPECT_NEAR(s.per_mm(0, 1), 0.0, 1e-12);
  EXPECT_NEAR(BackVertexSensitivities(Sphere(k1), Sphere(k2), 0.0, kN).per_mm(0, 0),
              f1 * f1 / kN * 1e-3, 1e-9);  // one-sided at t = 0
  // u_t 0.1 mm and u_n 0.001 on a surface u of 0.01 D (M) and 0.005 D (J): the mean sphere's u is
  // sqrt(0.01^2 + (0.0421 * 0.1)^2 + (dFv/dn * 0.001)^2).
  const LensPowerUncertainty u = LensPowerUncertaintyOf({0.01, 0.005, 0.004}, s, 0.1, 0.001, -1.0);
  const double u_m = std::hypot(0.01, std::hypot(s.per_mm(0, 0) * 0.1, s.per_index(0, 0) * 0.001));
  EXPECT_NEAR(u.sphere_dpt, std::hypot(u_m, 0.005), 1e-12);
  EXPECT_NEAR(u.cylinder_dpt, 0.010, 1e-12);
  EXPECT_NEAR(u.axis_deg, 0.005 / 1.0 * 180 / M_PI, 1e-12);
  EXPECT_TRUE(std::isinf(LensPowerUncertaintyOf({0.01, 0.005, 0.004}, s, 0.1, 0.001, 0).axis_deg));
  EXPECT_THROW(LensPowerUncertaintyOf({-0.01, 0, 0}, s, 0.1, 0.001, 0), InvalidInputError);
}

// The on-axis formula with the local curvatures and thickness where the focimeter's chief ray
// crosses the surfaces, against the real-ray trace: the error by distance from the centre.
struct TestLens {
  const char* name;
  double f1_dpt, f2_along_dpt, f2_across_dpt, back_axis_deg, thickness_mm;
};

TEST(LensPowerOffAxis, LocalFormulaAgainstRealRayTrace) {
  const TestLens lenses[] = {{"+4 D", 6.0, -2.0, -2.0, 0, 4.0},
                             {"-4 D", 2.0, -6.0, -6.0, 0, 2.0},
                             {"+8 D", 11.0, -3.0, -3.0, 0, 6.5},
                             {"toric +2.00 -2.00 x20", 6.0, -4.0, -6.0, 20, 4.0}};
  const double radii_mm[] = {0, 2, 5, 10, 15, 20};
  for (const TestLens& l : lenses) {
    const BiconicSurface front(FrontK(l.f1_dpt), FrontK(l.f1_dpt));
    const BiconicSurface back(BackK(l.f2_along_dpt), BackK(l.f2_across_dpt));
    const PlacedSurface f{&front, Place(Vec3::Zero())};
    const PlacedSurface b{&back, Place(Vec3(0, 0, -l.thickness_mm), l.back_axis_deg)};
    std::printf("%-22s", l.name);
    for (double r : radii_mm) {
      double worst = 0, worst_pencil = 0;
      for (double dir_deg : {0.0, 45.0, 90.0, 135.0}) {
        const Vec2 xy = r * Vec2(std::cos(dir_deg * kRad), std::sin(dir_deg * kRad));
        const LensPointPower p = PowerThroughLens(f, b, xy, kN);
        EXPECT_LT(p.traced_asymmetry_dpt, 1e-5) << l.name << " at " << r;
        worst = std::max(worst, MaxAbsEigen(p.local_formula_dpt - p.traced_dpt));
        worst_pencil = std::max(worst_pencil, MaxAbsEigen(p.pencil_dpt - p.traced_dpt));
      }
      std::printf(" r %2.0f: %.5f / %.1e D", r, worst, worst_pencil);
      EXPECT_LT(worst_pencil, 1e-5) << l.name << " at " << r << " mm";
      // The on-axis formula read locally is within 0.005 D only near the centre of moderate
      // lenses (the +8 D lens is off by 0.017 D at 2 mm): off axis the pencil trace is the
      // power, the local formula an estimate whose error this test measures.
      if (r <= 2 && l.f1_dpt <= 6.0) {
        EXPECT_LT(worst, 0.005) << l.name << " at " << r;
      }
      if (r >= 10) {
        EXPECT_GT(worst, 0.005) << l.name << " at " << r;
      }
      if (r == 0) {
        EXPECT_LT(worst, 1e-6) << l.name;  // on axis the formula is exact
      }
    }
    std::printf("\n");
  }
}

const Criterion& Find(const std::vector<Criterion>& cs, const std::string& name) {
  for (const Criterion& c : cs)
    if (c.name == name) return c;
  throw std::runtime_error("no criterion " + name);
}

TEST(LensPower, CriteriaByThePrescriptionsPower) {
  LensPowerJudgeInput in;
  in.rx = ParsePrescription("-2.00 -1.00 90 +2.00");
  in.lens_type = LensType::kProgressive;
  in.u = {0.01, 0.01, 0.2, 0.01, 0.02};
  const Mat2 rx = PowerMatrixOf(in.rx.distance);
  in.drp_power_dpt = rx + Sphere(0.10);
  in.nrp_power_dpt = rx + Sphere(2.05);
  in.prp_prism = Prism{0.2, 90};
  std::vector<Criterion> cs = LensPowerCriteria(in);
  ASSERT_EQ(cs.size(), 5u);
  const Criterion& sphere = Find(cs, "DRP.sphere_error_dpt");
  EXPECT_NEAR(sphere.value, 0.10, 1e-12);
  EXPECT_NEAR(sphere.limit, 0.16, 1e-12);  // ANSI progressive, |meridian| 3 D
  EXPECT_NEAR(sphere.uncertainty, 0.02, 1e-12);
  EXPECT_EQ(sphere.verdict, Verdict::kPass);
  EXPECT_NEAR(Find(cs, "DRP.cylinder_error_dpt").limit, 0.16, 1e-12);
  EXPECT_NEAR(Find(cs, "DRP.axis_error_deg").limit, 3.0, 1e-12);  // 1.00 D cylinder
  const Criterion& add = Find(cs, "addition_error_dpt");
  EXPECT_NEAR(add.value, 0.05, 1e-12);
  EXPECT_NEAR(add.limit, 0.12, 1e-12);
  EXPECT_NEAR(Find(cs, "PRP.prism_dpt").limit, kAnsiPrismToleranceDpt, 1e-12);
  EXPECT_EQ(Find(cs, "PRP.prism_dpt").verdict, Verdict::kPass);
  // A back turned by 4 deg: the axis fails at its 3 deg limit (U 0.4 deg).
  in.drp_power_dpt = PowerMatrixOf({-2.0, -1.0, 94});
  cs = LensPowerCriteria(in);
  EXPECT_NEAR(Find(cs, "DRP.axis_error_deg").value, 4.0, 1e-9);
  EXPECT_EQ(Find(cs, "DRP.axis_error_deg").verdict, Verdict::kFail);
  // The row is the prescription's: a -7 D single vision lens gets 2 % of 7 D however far off the
  // made lens is; a sphere has no axis criterion; ISO leaves the prism unjudged.
  in.rx = ParsePrescription("-7.00 0 0");
  in.lens_type = LensType::kSingleVision;
  in.drp_power_dpt = Sphere(-6.0);
  in.nrp_power_dpt.reset();
  cs = LensPowerCriteria(in);
  EXPECT_NEAR(Find(cs, "DRP.sphere_error_dpt").limit, 0.14, 1e-12);
  EXPECT_EQ(Find(cs, "DRP.sphere_error_dpt").verdict, Verdict::kFail);
  EXPECT_THROW(Find(cs, "DRP.axis_error_deg"), std::runtime_error);
  in.standard = Standard::kIso21987_2017;
  cs = LensPowerCriteria(in);
  EXPECT_FALSE(Find(cs, "PRP.prism_dpt").note.empty());
  EXPECT_NEAR(Find(cs, "DRP.sphere_error_dpt").limit, 0.12, 1e-12);  // ISO, 7 D row
  in.rx.addition_dpt = 1.5;
  EXPECT_FALSE(Find(LensPowerCriteria(in), "addition_error_dpt").note.empty());  // no NRP
  in.drp_power_dpt.reset();
  EXPECT_THROW(LensPowerCriteria(in), InvalidInputError);
}

}  // namespace
}  // namespace lensqc::qc
