// Issue 29, the check's lens-power stage (qc/check/lens_power_stage) on its own: the other surface
// as any exact surface (a design file in the design's coordinates, --other-design / --other-face,
// or a sphere, --front-radius-mm), the thickness's source, the made lens's prism under a fixture
// and ANSI Z80.1's prism tolerance by the prescription's power. The back's measured errors are
// given as zero (a made back that is its design), so every figure here is the lens's own,
// against a known answer.
#include <gtest/gtest.h>
#include <unistd.h>

#include <BRepAlgoAPI_Common.hxx>
#include <BRepAlgoAPI_Cut.hxx>
#include <BRepPrimAPI_MakeCylinder.hxx>
#include <BRepPrimAPI_MakeSphere.hxx>
#include <STEPControl_Writer.hxx>
#include <TopoDS_Shape.hxx>
#include <gp_Ax2.hxx>

#include <array>
#include <cmath>
#include <filesystem>
#include <iostream>
#include <limits>
#include <nlohmann/json.hpp>

#include "core/errors.h"
#include "core/log.h"
#include "core/sag_grid.h"
#include "nurbs/design.h"
#include "nurbs/sag_grid_design.h"
#include "nurbs/sample_designs.h"
#include "qc/check/lens_power_stage.h"
#include "reports/lens_power_panel.h"
#include "test_util.h"

namespace lensqc::qc {
namespace {
namespace fs = std::filesystem;
constexpr double kDeg = M_PI / 180.0;
constexpr double kN = 1.6;
const double kUnset = std::numeric_limits<double>::quiet_NaN();  // no --front-radius-mm

fs::path TempDir(const std::string& name) {
  const fs::path dir = lensqc::testing::ScratchRoot() / ("lens-power-stage-" + name);
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

// A made back that is its design: zero errors at the points, a small u.
ReferencePowerResult ZeroErrors(std::initializer_list<std::pair<const char*, Vec2>> points) {
  ReferencePowerResult r;
  for (const auto& [name, xy] : points) {
    PointPower p;
    p.name = name;
    p.xy_mm = xy;
    p.fitted = true;
    p.design_vector = PowerVector{-2.0, 0.0, 0.0};
    p.u_mean_sphere_dpt = p.u_j0_dpt = p.u_j45_dpt = 0.005;
    r.points.push_back(p);
  }
  return r;
}

// A DCS sag grid of z = f(x, y) (design coordinates), 0.5 mm nodes over 64 mm.
template <class F>
fs::path WriteGrid(const fs::path& path, F z_of) {
  SagGrid g;
  g.columns = g.rows = 129;
  g.width_mm = g.height_mm = 64;
  g.z_mm.resize(static_cast<size_t>(g.columns * g.rows));
  for (int r = 0; r < g.rows; ++r)
    for (int c = 0; c < g.columns; ++c) g.At(c, r) = z_of(g.X(c), g.Y(r));
  WriteSagGrid(g, path, SagGridWriteOptions{9});
  return path;
}

// The front of a lens, convex seen from the front, in the BACK's design coordinates (make-sample
// --side back's frame: the back's apex at 0, the lens below it): z = -t + sag(x, y).
double SphereSagMm(double radius_mm, double x, double y) {
  const double r2 = x * x + y * y;
  return r2 / (radius_mm * (1 + std::sqrt(1 - r2 / (radius_mm * radius_mm))));
}

std::shared_ptr<const ExactSurface> SphereBack(double radius_mm) {
  nurbs::SampleDesignSpec s;
  s.kind = nurbs::SampleDesignKind::kSphere;
  s.side = nurbs::SampleSide::kBack;
  s.radius_mm = radius_mm;
  return nurbs::MakeSampleDesign(s);
}

nurbs::Design BackDesign(std::shared_ptr<const ExactSurface> s, const fs::path& path) {
  nurbs::Design d;
  d.surface = std::move(s);
  d.path = path;
  return d;
}

LensPowerResult ReadLens(const ExactSurface& back, const OtherSurface& other,
                    const ReferencePowerResult& rp, std::optional<double> gauge = std::nullopt) {
  LensPowerInput in;
  in.back = &back;
  in.reference_power = &rp;
  in.other = other;
  in.gauge_thickness_mm = gauge;
  in.refractive_index = kN;
  return ComputeLensPower(in);
}

double RadiusFor(double surface_dpt) { return 1000 * (kN - 1) / surface_dpt; }

// On axis the thick-lens formula Fv = F2 + (I - tau F1)^-1 F1 on power matrices is exact: a toric
// front (+6 D at 30 deg, +4 D at 120 deg), given as any exact surface placed 5 mm above a -3 D
// spherical back.
TEST(LensPowerStage, AToricOtherSurfaceGivesTheThickLensFormulaOnAxis) {
  const double t = 5.0;
  nurbs::SampleDesignSpec s;
  s.kind = nurbs::SampleDesignKind::kToric;
  s.radius_x_mm = RadiusFor(6.0);
  s.radius_y_mm = RadiusFor(4.0);
  s.axis_deg = 30;
  OtherSurface front = OtherSurfaceFromDesign(nurbs::MakeSampleDesign(s), "toric");
  front.frame.mirrored_in_z = false;  // written in the lens frame, its apex t above the back's
  front.frame.lens_from_surface.translation = Vec3(0, 0, t);
  const auto back = SphereBack(RadiusFor(3.0));
  const ReferencePowerResult rp = ZeroErrors({{"DRP", Vec2(0, 0)}});
  const LensPowerResult r = ReadLens(*back, front, rp);
  EXPECT_EQ(r.thickness_source, "design");
  EXPECT_NEAR(r.thickness_mm, t, 1e-9);
  const Mat2 f1 = FrontPowerMatrix(ToricCurvatureMatrixPerM(6.0 / (kN - 1), 4.0 / (kN - 1), 30), kN);
  const Mat2 f2 = -3.0 * Mat2::Identity();
  const Mat2 expected = BackVertexPower(f1, f2, t, kN);
  const LensPointReading* drp = r.Find("DRP");
  ASSERT_TRUE(drp);
  std::cout << "toric front: pencil " << drp->design.sphere_dpt << " " << drp->design.cylinder_dpt
            << " x " << drp->design.axis_deg << ", formula error "
            << (drp->design_dpt - expected).cwiseAbs().maxCoeff() << " D\n";
  EXPECT_LT((drp->design_dpt - expected).cwiseAbs().maxCoeff(), 1e-6);
  EXPECT_NEAR(drp->design.axis_deg, 30.0, 1e-3);  // minus form: the more plus meridian's, 6 D at 30
  EXPECT_LT(drp->prism.prism_dpt, 1e-6);
}

// --other-design with a DCS sag grid of a sphere 4 mm below the back equals --front-radius-mm
// with --centre-thickness-mm 4, at the centre and 15 mm off it (the pencil's obliquity included).
TEST(LensPowerStage, ASphereByOtherDesignEqualsFrontRadius) {
  const fs::path dir = TempDir("sphere");
  const double t = 4.0, r1 = RadiusFor(5.0);
  const fs::path file =
      WriteGrid(dir / "front.sdf", [&](double x, double y) { return -t + SphereSagMm(r1, x, y); });
  const auto back = SphereBack(RadiusFor(2.0));
  const nurbs::Design design = BackDesign(back, dir / "back.step");
  const OtherSurface from_file = ReadOtherSurface(kUnset, file, std::nullopt, design);
  const ReferencePowerResult rp =
      ZeroErrors({{"DRP", Vec2(0, 0)}, {"NRP", Vec2(5, -15)}, {"PRP", Vec2(0, 0)}});
  const LensPowerResult a = ReadLens(*back, from_file, rp);
  const LensPowerResult b = ReadLens(*back, SphericalFront(r1), rp, t);
  EXPECT_EQ(a.thickness_source, "design");
  EXPECT_EQ(b.thickness_source, "gauge");
  EXPECT_NEAR(a.thickness_mm, t, 1e-6);
  for (const char* name : {"DRP", "NRP"}) {
    const double d = (a.Find(name)->design_dpt - b.Find(name)->design_dpt).cwiseAbs().maxCoeff();
    std::cout << name << ": --other-design vs --front-radius-mm " << d << " D, prism "
              << a.Find(name)->prism.prism_dpt << " vs " << b.Find(name)->prism.prism_dpt << "\n";
    EXPECT_LT(d, 2e-4) << name;
    EXPECT_NEAR(a.Find(name)->prism.prism_dpt, b.Find(name)->prism.prism_dpt, 1e-4) << name;
  }
  EXPECT_NE(a.other_source.find("--other-design"), std::string::npos);
}

// A plano-parallel plate (both faces planes, 3 mm apart, tilted 2 deg together): 0 D, 0 prism.
TEST(LensPowerStage, APlanoParallelPlateHasNoPowerAndNoPrism) {
  const fs::path dir = TempDir("plate");
  const double slope = std::tan(2 * kDeg);
  const fs::path back_file =
      WriteGrid(dir / "back.sdf", [&](double x, double) { return slope * x; });
  const fs::path front_file =
      WriteGrid(dir / "front.sdf", [&](double x, double) { return slope * x - 3.0; });
  const nurbs::Design design = nurbs::ReadDesign(back_file);
  const OtherSurface front = ReadOtherSurface(kUnset, front_file, std::nullopt, design);
  const ReferencePowerResult rp = ZeroErrors({{"DRP", Vec2(0, 0)}, {"PRP", Vec2(4, 3)}});
  const LensPowerResult r = ReadLens(*design.surface, front, rp);
  // Exactly 0 but for the files' rounding (z to 1e-9 mm on 0.5 mm nodes: about 1e-6 D, 1e-8).
  for (const LensPointReading& p : r.points) {
    EXPECT_LT(p.design_dpt.cwiseAbs().maxCoeff(), 1e-5) << p.name;
    EXPECT_LT(p.prism.prism_dpt, 1e-7) << p.name;
  }
  EXPECT_NEAR(r.thickness_mm, 3.0, 1e-6);
}

// A front tilted by 1 deg about its apex against the back (a wedge made between the surfaces)
// decentres its centre of curvature by R sin(1 deg): Prentice's prism of the front's power there.
TEST(LensPowerStage, ATiltBetweenTheSurfacesGivesPrismByPrentice) {
  const double t = 4.0, r1 = RadiusFor(6.0);
  OtherSurface front = SphericalFront(r1);
  const double a = 1.0 * kDeg;
  front.frame.lens_from_surface = Rigid3d::FromAxisAngle(Vec3::UnitY(), a, Vec3::Zero());
  const auto back = SphereBack(RadiusFor(6.0));
  const LensPowerResult r = ReadLens(*back, front, ZeroErrors({{"DRP", Vec2(0, 0)}}), t);
  // Turning about +y by a moves the centre (0, 0, -R) to (-R sin a, 0, ...): the optical centre
  // to -x, so the prism at the origin is base towards -x (180 deg), F1 (R sin a / 10) prism
  // dioptres.
  const Prism prentice = PrenticePrism(6.0 * Mat2::Identity(), Vec2(r1 * std::sin(a), 0));
  const Prism& p = *r.prp_prism;
  std::cout << "front tilted 1 deg: " << p.prism_dpt << " prism base " << p.base_deg
            << ", Prentice " << prentice.prism_dpt << " base " << prentice.base_deg << "\n";
  EXPECT_NEAR(p.prism_dpt, prentice.prism_dpt, 0.01 * prentice.prism_dpt);
  EXPECT_NEAR(p.base_deg, prentice.base_deg, 0.01);
}

// Without a gauge, the design's thickness plus the fixture's thickness error: 0.3 mm more glass
// on a +8 D front changes Fv by about F1^2 dt / n (the exact formula's difference to 1e-6 D).
TEST(LensPowerStage, AFixtureThicknessErrorMovesThePowerByF1SquaredDtOverN) {
  const fs::path dir = TempDir("thickness");
  const double t = 5.0, r1 = RadiusFor(8.0), dt = 0.3;
  const fs::path file =
      WriteGrid(dir / "front.sdf", [&](double x, double y) { return -t + SphereSagMm(r1, x, y); });
  const auto back = SphereBack(RadiusFor(2.0));
  const OtherSurface front =
      ReadOtherSurface(kUnset, file, std::nullopt, BackDesign(back, dir / "back.step"));
  const ReferencePowerResult rp = ZeroErrors({{"DRP", Vec2(0, 0)}, {"PRP", Vec2(0, 0)}});
  LensPowerInput in;
  in.back = back.get();
  in.reference_power = &rp;
  in.other = front;
  in.refractive_index = kN;
  in.made_from_design = Rigid3d(Eigen::Quaterniond::Identity(), Vec3(0, 0, dt));
  in.fixture_thickness_error_mm = dt;
  const LensPowerResult r = ComputeLensPower(in);
  EXPECT_EQ(r.thickness_source, "design+fixture");
  EXPECT_NEAR(r.design_thickness_mm, t, 1e-6);
  EXPECT_NEAR(r.thickness_mm, t + dt, 1e-6);
  const LensPointReading* drp = r.Find("DRP");
  const double change = drp->made.sphere_dpt - drp->design.sphere_dpt;
  const double approx = 64.0 * dt / 1000 / kN;
  const Mat2 f1 = 8.0 * Mat2::Identity(), f2 = -2.0 * Mat2::Identity();
  const double exact =
      (BackVertexPower(f1, f2, t + dt, kN) - BackVertexPower(f1, f2, t, kN))(0, 0);
  std::cout << "0.3 mm thicker: dFv " << change << " D, F1^2 dt / n " << approx << ", exact "
            << exact << "\n";
  EXPECT_NEAR(change, exact, 1e-5);
  EXPECT_NEAR(change, approx, 0.08 * approx);
  const nlohmann::json j = LensPowerJson(r);
  EXPECT_EQ(j["thickness_source"], "design+fixture");
  EXPECT_NEAR(j["thickness_mm"].get<double>(), t + dt, 1e-6);
}

// Under a fixture the made back sits where E puts it: a back tilted 0.5 deg about its apex gives
// the made lens the prism of both surfaces' normals (the design lens has none); without a fixture
// the design's prism is reported and a note says the best fit hides it.
TEST(LensPowerStage, ATiltMadeIntoTheBackShowsAsTheMadeLensPrismUnderAFixture) {
  const double t = 4.0, r1 = RadiusFor(4.0), b = 0.5 * kDeg;
  const auto back = SphereBack(RadiusFor(4.0));
  const ReferencePowerResult rp = ZeroErrors({{"DRP", Vec2(0, 0)}, {"PRP", Vec2(0, 0)}});
  LensPowerInput in;
  in.back = back.get();
  in.reference_power = &rp;
  in.other = SphericalFront(r1);
  in.gauge_thickness_mm = t;
  in.refractive_index = kN;
  in.rx = ParsePrescription("+0.00 0 0");
  const LensPowerResult hidden = ComputeLensPower(in);
  EXPECT_LT(hidden.prp_prism->prism_dpt, 1e-6);
  bool says = false;
  for (const std::string& n : hidden.notes) says |= n.find("best fit hides") != std::string::npos;
  EXPECT_TRUE(says);
  in.made_from_design = Rigid3d::FromAxisAngle(Vec3::UnitY(), b, Vec3::Zero());
  in.fixture_prism_u_dpt = 0.01;
  const LensPowerResult r = ComputeLensPower(in);
  const double k1 = 1.0 / r1;
  const double first_order = 100 * (kN - 1) * b * (1 - t * k1);
  std::cout << "back tilted 0.5 deg under a fixture: made prism " << r.prp_prism->prism_dpt
            << " base " << r.prp_prism->base_deg << ", first order " << first_order << "\n";
  EXPECT_NEAR(r.prp_prism->prism_dpt, first_order, 0.01 * first_order);
  EXPECT_LT(r.design_prp_prism->prism_dpt, 1e-6);
  const Criterion* prism = nullptr;
  for (const Criterion& c : r.criteria)
    if (c.name == "lens.PRP.prism_dpt") prism = &c;
  ASSERT_TRUE(prism);
  EXPECT_NEAR(prism->value, r.prp_prism->prism_dpt, 1e-12);
  EXPECT_NEAR(prism->uncertainty, 0.02, 1e-12);
  EXPECT_EQ(prism->verdict, Verdict::kFail);  // 0.5 prism dioptres against ANSI's 0.33
}

// One STEP file with the whole lens (a solid: back, front, edge) in the back's coordinates (the
// lens on its front, back up): the selection rule picks the back, --other-face K the front; on
// axis the thick-lens formula of the two spheres, the design's 4 mm.
TEST(LensPowerStage, OtherFaceOfALensSolidIsItsFront) {
  const fs::path dir = TempDir("solid");
  const double r1 = 88.33, r2 = 120, t = 4;
  // Glass above the front (inside its ball, apex at -t) and below the back (outside its ball,
  // apex at 0), within a cylinder of 30 mm radius.
  const TopoDS_Shape front_ball =
      BRepPrimAPI_MakeSphere(gp_Ax2(gp_Pnt(0, 0, -t + r1), gp_Dir(0, 1, 0), gp_Dir(0, 0, 1)), r1)
          .Shape();
  const TopoDS_Shape back_ball = BRepPrimAPI_MakeSphere(gp_Pnt(0, 0, r2), r2).Shape();
  const TopoDS_Shape cylinder =
      BRepPrimAPI_MakeCylinder(gp_Ax2(gp_Pnt(0, 0, -10), gp_Dir(0, 0, 1)), 30, 20).Shape();
  const TopoDS_Shape lens =
      BRepAlgoAPI_Cut(BRepAlgoAPI_Common(cylinder, front_ball).Shape(), back_ball).Shape();
  STEPControl_Writer writer;
  ASSERT_EQ(writer.Transfer(lens, STEPControl_AsIs), IFSelect_RetDone);
  ASSERT_EQ(writer.Write((dir / "lens.step").string().c_str()), IFSelect_RetDone);
  const nurbs::Design design = nurbs::ReadDesign(dir / "lens.step");
  ASSERT_EQ(design.faces.size(), 3u);
  int front_face = -1;
  for (const nurbs::FaceInfo& f : design.faces)
    if (f.index != design.face_index && f.surface_type == "SphericalSurface") front_face = f.index;
  ASSERT_GE(front_face, 0);
  const OtherSurface front = ReadOtherSurface(kUnset, {}, front_face, design);
  EXPECT_NE(front.source.find("--other-face"), std::string::npos);
  const LensPowerResult r = ReadLens(*design.surface, front, ZeroErrors({{"DRP", Vec2(0, 0)}}));
  EXPECT_EQ(r.thickness_source, "design");
  EXPECT_NEAR(r.thickness_mm, t, 1e-6);
  const Mat2 expected = BackVertexPower(FrontPowerMatrix(1000 / r1 * Mat2::Identity(), kN),
                                        BackPowerMatrix(1000 / r2 * Mat2::Identity(), kN), t, kN);
  const LensPointReading* drp = r.Find("DRP");
  std::cout << "lens solid, --other-face " << front_face << ": " << drp->design.sphere_dpt
            << " D, formula " << expected(0, 0) << " D\n";
  EXPECT_LT((drp->design_dpt - expected).cwiseAbs().maxCoeff(), 1e-6);
}

// The report's maps: one square per node, a node without a value grey; inconsistent input refused.
TEST(LensPowerStage, TheErrorMapsDrawEachNode) {
  reports::LensPowerMaps maps;
  maps.step_mm = 4;
  maps.xy_mm = {Vec2(-4, 0), Vec2(0, 0), Vec2(4, 0)};
  maps.sphere_error_dpt = {-0.1, 0.0, std::numeric_limits<double>::quiet_NaN()};
  maps.cylinder_error_dpt = {0.05, 0.0, 0.2};
  maps.limit_sphere_dpt = 0.13;
  const reports::Image image = reports::RenderLensPowerMaps(maps, 800);
  EXPECT_EQ(image.width, 800);
  ASSERT_EQ(image.rgb.size(), static_cast<size_t>(image.width) * image.height * 3);
  bool titled = false;
  for (const reports::TextRun& t : image.text) titled |= t.text == "sphere error (D)";
  EXPECT_TRUE(titled);
  // The left map's centre node (0 D) is the scale's white, its right node (no value) grey.
  const int cell = 400, top = 34 + 30, side = cell - 20;
  auto pixel = [&](int x, int y) {
    const size_t i = (static_cast<size_t>(y) * image.width + x) * 3;
    return std::array<int, 3>{image.rgb[i], image.rgb[i + 1], image.rgb[i + 2]};
  };
  const int y = top + side / 2, x_centre = cell / 2, x_right = cell / 2 + side / 3;
  EXPECT_EQ(pixel(x_right, y), (std::array<int, 3>{205, 205, 205}));
  EXPECT_GT(pixel(x_centre, y)[0], 240);
  maps.cylinder_error_dpt.pop_back();
  EXPECT_THROW(reports::RenderLensPowerMaps(maps), InvalidInputError);
}

// ANSI Z80.1: 0.33 prism dioptres, or the PRP within 1 mm (Prentice by the prescription's power).
TEST(LensPowerStage, AnsiPrismToleranceGoesByThePrescriptionsPower) {
  EXPECT_DOUBLE_EQ(AnsiPrismToleranceDpt(2.0 * Mat2::Identity(), Vec2(0.1, 0.2)), 0.33);
  EXPECT_NEAR(AnsiPrismToleranceDpt(-5.0 * Mat2::Identity(), Vec2(0.1, 0.2)), 0.5, 1e-12);
  const Mat2 cyl = Vec2(0.0, 8.0).asDiagonal();  // plano in x, +8 D in y
  EXPECT_DOUBLE_EQ(AnsiPrismToleranceDpt(cyl, Vec2(0.4, 0.0)), 0.33);  // no power along x
  EXPECT_NEAR(AnsiPrismToleranceDpt(cyl, Vec2(0.0, 0.4)), 0.8, 1e-12);
}

// Errors name the flag and the file: a missing file, the design's own face, a surface above the
// back.
TEST(LensPowerStage, OtherSurfaceErrorsNameTheFlagAndTheFile) {
  const fs::path dir = TempDir("errors");
  const fs::path back_file = WriteGrid(dir / "back.sdf", [](double, double) { return 0.0; });
  const nurbs::Design design = nurbs::ReadDesign(back_file);
  try {
    ReadOtherSurface(kUnset, dir / "missing.step", std::nullopt, design);
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()).rfind("--other-design: ", 0), 0u) << e.what();
    EXPECT_NE(std::string(e.what()).find("missing.step"), std::string::npos) << e.what();
  }
  try {
    ReadOtherSurface(kUnset, {}, 0, design);
    ADD_FAILURE() << "no error";
  } catch (const InvalidInputError& e) {
    EXPECT_NE(std::string(e.what()).find("the design's own face"), std::string::npos) << e.what();
  }
  const fs::path above = WriteGrid(dir / "above.sdf", [](double, double) { return 2.0; });
  const OtherSurface wrong = ReadOtherSurface(kUnset, above, std::nullopt, design);
  try {
    ReadLens(*design.surface, wrong, ZeroErrors({{"DRP", Vec2(0, 0)}}));
    ADD_FAILURE() << "no error";
  } catch (const InvalidInputError& e) {
    EXPECT_NE(std::string(e.what()).find("above.sdf"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("material side"), std::string::npos) << e.what();
  }
}


// The thickness's and the index's own uncertainty enter each lens-power figure's u by the on-axis
// formula's derivatives (dFv/dt = F1^2 / (n (1 - tau F1)^2), dFv/dn = (K1 - F1^2 t / n^2) /
// (1 - tau F1)^2 - K2 for spheres), in quadrature with the surface's (0.005 D per power-vector
// component here); the guard band U = 2u widens until a pass becomes indeterminate.
LensPowerInput PlusEightLens(const ExactSurface& back, const ReferencePowerResult& rp) {
  LensPowerInput in;
  in.back = &back;
  in.reference_power = &rp;
  in.other = SphericalFront(RadiusFor(8.0));
  in.gauge_thickness_mm = 5.0;
  in.refractive_index = kN;
  return in;
}

const Criterion* Named(const std::vector<Criterion>& list, const std::string& name) {
  for (const Criterion& c : list)
    if (c.name == name) return &c;
  return nullptr;
}

TEST(LensPowerStage, TheThicknessAndIndexUncertaintiesWidenTheGuardBand) {
  const auto back = SphereBack(RadiusFor(2.0));
  const ReferencePowerResult rp = ZeroErrors({{"DRP", Vec2(0, 0)}, {"PRP", Vec2(0, 0)}});
  LensPowerInput in = PlusEightLens(*back, rp);
  const double t_m = 0.005, f1 = 8.0, k1 = f1 / (kN - 1), k2 = -2.0 / (1 - kN);
  const double g = 1 - t_m / kN * f1;
  const double per_mm = f1 * f1 / (kN * g * g) / 1000, per_index = (k1 - f1 * f1 * t_m / (kN * kN)) / (g * g) - k2;
  const double u_s = 0.005;  // ZeroErrors' u of each power-vector component
  auto expected_sphere_u = [&](double u_t, double u_n) {
    const double u_m2 = u_s * u_s + per_mm * per_mm * u_t * u_t + per_index * per_index * u_n * u_n;
    return std::sqrt(u_m2 + u_s * u_s);
  };
  // The default with a gauge: 0.01 mm, the index exact.
  const LensPowerResult by_default = ComputeLensPower(in);
  EXPECT_EQ(by_default.thickness_u_source, "gauge (default)");
  EXPECT_DOUBLE_EQ(by_default.thickness_u_mm, kGaugeThicknessUMm);
  EXPECT_NEAR(by_default.Find("DRP")->u.sphere_dpt, expected_sphere_u(0.01, 0), 1e-7);
  // The rx 0.095 D below the design lens (ANSI: 0.13 D up to 6.50 D).
  const double design_sphere = by_default.Find("DRP")->design.sphere_dpt;
  in.rx = ParsePrescription(Str(design_sphere - 0.095, " 0 0"));
  in.thickness_u_mm = 0.0;
  const LensPowerResult exact = ComputeLensPower(in);
  in.thickness_u_mm = 0.5;
  const LensPowerResult thick = ComputeLensPower(in);
  in.thickness_u_mm = 0.0;
  in.refractive_index_u = 0.002;
  const LensPowerResult index = ComputeLensPower(in);
  const double u_thick = thick.Find("DRP")->u.sphere_dpt;
  std::cout << "+8 D front, t 5 mm: dFv/dt " << per_mm << " D/mm, dFv/dn " << per_index
            << " D; sphere u " << exact.Find("DRP")->u.sphere_dpt << " D (t, n exact), "
            << u_thick << " D (u_t 0.5 mm), " << index.Find("DRP")->u.sphere_dpt
            << " D (u_n 0.002)\n";
  EXPECT_NEAR(exact.Find("DRP")->u.sphere_dpt, expected_sphere_u(0, 0), 1e-9);
  EXPECT_NEAR(u_thick, expected_sphere_u(0.5, 0), 1e-7);
  EXPECT_NEAR(index.Find("DRP")->u.sphere_dpt, expected_sphere_u(0, 0.002), 1e-6);
  // dFv/dt within 6 % of F1^2 / n (per m) at this thickness.
  EXPECT_NEAR(per_mm, f1 * f1 / kN / 1000, 0.06 * f1 * f1 / kN / 1000);
  const Criterion* pass = Named(exact.criteria, "lens.DRP.sphere_error_dpt");
  const Criterion* wide = Named(thick.criteria, "lens.DRP.sphere_error_dpt");
  ASSERT_TRUE(pass && wide);
  EXPECT_NEAR(pass->value, 0.095, 1e-4);
  EXPECT_NEAR(wide->uncertainty, 2 * u_thick, 1e-12);
  EXPECT_GT(wide->uncertainty, 2 * pass->uncertainty);
  EXPECT_EQ(pass->verdict, Verdict::kPass);
  EXPECT_EQ(wide->verdict, Verdict::kIndeterminate);
  const nlohmann::json j = LensPowerJson(thick);
  EXPECT_EQ(j["thickness_u_source"], "given");
  EXPECT_DOUBLE_EQ(j["thickness_u_mm"].get<double>(), 0.5);
  EXPECT_NEAR(j["points"]["DRP"]["sphere_u_dpt"].get<double>(), u_thick, 1e-12);
  // Without a gauge or a fixture nothing measured the made thickness: the tolerance / sqrt 3.
  const fs::path dir = TempDir("thickness-u");
  const fs::path file = WriteGrid(
      dir / "front.sdf", [&](double x, double y) { return -5.0 + SphereSagMm(RadiusFor(8.0), x, y); });
  in.other = ReadOtherSurface(kUnset, file, std::nullopt, BackDesign(back, dir / "back.step"));
  in.gauge_thickness_mm.reset();
  in.thickness_u_mm = kUnset;
  in.thickness_tolerance_mm = 0.3;
  const LensPowerResult design = ComputeLensPower(in);
  EXPECT_EQ(design.thickness_u_source, "thickness tolerance / sqrt 3");
  EXPECT_NEAR(design.thickness_u_mm, 0.3 / std::sqrt(3.0), 1e-12);
  // Under a fixture, its thickness error's u.
  in.made_from_design = Rigid3d(Eigen::Quaterniond::Identity(), Vec3(0, 0, 0.1));
  in.fixture_thickness_error_mm = 0.1;
  in.fixture_thickness_u_mm = 0.004;
  const LensPowerResult fixture = ComputeLensPower(in);
  EXPECT_EQ(fixture.thickness_u_source, "fixture");
  EXPECT_DOUBLE_EQ(fixture.thickness_u_mm, 0.004);
  in.thickness_u_mm = -1;
  EXPECT_THROW(ComputeLensPower(in), InvalidInputError);
}

// The compensated prescription (the lab's, as worn) judges the lens when given: the design lens
// is checked against it and the made lens judged against it; the prescription is recorded.
TEST(LensPowerStage, TheCompensatedPrescriptionJudgesWhenGiven) {
  const auto back = SphereBack(RadiusFor(2.0));
  const ReferencePowerResult rp = ZeroErrors({{"DRP", Vec2(0, 0)}, {"PRP", Vec2(0, 0)}});
  LensPowerInput in = PlusEightLens(*back, rp);
  const double design_sphere = ComputeLensPower(in).Find("DRP")->design.sphere_dpt;
  // The refraction 0.50 D below what the lens gives; the compensated Rx is what it gives.
  in.rx = ParsePrescription(Str(design_sphere - 0.5, " 0 0"));
  const LensPowerResult by_rx = ComputeLensPower(in);
  EXPECT_EQ(by_rx.judged_against, "prescription");
  EXPECT_FALSE(by_rx.design_gives_rx);
  EXPECT_EQ(Named(by_rx.criteria, "lens.DRP.sphere_error_dpt")->verdict, Verdict::kFail);
  in.rx_compensated = ParsePrescription(Str(design_sphere, " 0 0"));
  const LensPowerResult r = ComputeLensPower(in);
  EXPECT_EQ(r.judged_against, "compensated");
  EXPECT_TRUE(r.design_gives_rx);
  EXPECT_NEAR(r.Find("DRP")->design_vs_rx->sphere_error_dpt, 0.0, 0.005);
  EXPECT_EQ(Named(r.criteria, "lens.DRP.sphere_error_dpt")->verdict, Verdict::kPass);
  EXPECT_EQ(Named(r.design_criteria, "design_rx.DRP.sphere_error_dpt")->verdict, Verdict::kPass);
  const nlohmann::json j = LensPowerJson(r);
  EXPECT_EQ(j["judged_against"], "compensated");
  EXPECT_EQ(j["prescription"], FormatPrescription(*in.rx));
  EXPECT_EQ(j["compensated_prescription"], FormatPrescription(*in.rx_compensated));
  // A compensated Rx the design does not give: the design's finding names it.
  in.rx_compensated = ParsePrescription(Str(design_sphere + 0.5, " 0 0"));
  const LensPowerResult wrong = ComputeLensPower(in);
  EXPECT_FALSE(wrong.design_gives_rx);
  bool named = false;
  for (const std::string& n : wrong.notes)
    named |= n.find("does not give the compensated prescription") != std::string::npos;
  EXPECT_TRUE(named);
  EXPECT_EQ(Named(wrong.criteria, "lens.DRP.sphere_error_dpt")->verdict, Verdict::kFail);
  // Alone (no --rx): judged against it, no prescription recorded.
  in.rx.reset();
  const nlohmann::json alone = LensPowerJson(ComputeLensPower(in));
  EXPECT_EQ(alone["judged_against"], "compensated");
  EXPECT_TRUE(alone["prescription"].is_null());
}


// The grid against the DRP's tolerances: a made back 0.20 D too strong in mean sphere everywhere
// gives every known node a sphere error of 0.20 D, over ANSI's 0.13 D: counted, not judged.
TEST(LensPowerStage, TheGridIsSetAgainstTheReferencePointsTolerances) {
  const auto back = SphereBack(RadiusFor(2.0));
  const ReferencePowerResult rp = ZeroErrors({{"DRP", Vec2(0, 0)}, {"PRP", Vec2(0, 0)}});
  LensPowerInput in = PlusEightLens(*back, rp);
  std::vector<Vec3> xyz;
  std::vector<double> m, j0, j45;
  for (double y = -20; y <= 20; y += 1)
    for (double x = -20; x <= 20; x += 1)
      xyz.emplace_back(x, y, 0), m.push_back(0.2), j0.push_back(0), j45.push_back(0);
  in.surface_errors = SurfaceErrorField{&xyz, &m, &j0, &j45};
  in.aperture_radius_mm = 16;
  const LensPowerResult unjudged = ComputeLensPower(in);
  ASSERT_TRUE(unjudged.grid);
  EXPECT_TRUE(std::isnan(unjudged.grid->sphere_limit_dpt));
  EXPECT_EQ(unjudged.grid->nodes_over_sphere_limit, 0u);
  in.rx = ParsePrescription(Str(unjudged.Find("DRP")->design.sphere_dpt, " 0 0"));
  const LensPowerResult r = ComputeLensPower(in);
  const LensPowerGrid& g = *r.grid;
  EXPECT_EQ(g.known, g.xy_mm.size());
  EXPECT_NEAR(g.max_abs_sphere_error_dpt, 0.2, 1e-6);
  EXPECT_DOUBLE_EQ(g.sphere_limit_dpt, 0.13);
  EXPECT_EQ(g.nodes_over_sphere_limit, g.known);
  EXPECT_EQ(g.nodes_over_cylinder_limit, 0u);
  const nlohmann::json j = LensPowerJson(r);
  EXPECT_NEAR(j["grid"]["max_abs_sphere_error_over_limit"].get<double>(), 0.2 / 0.13, 1e-5);
  EXPECT_EQ(j["grid"]["nodes_over_sphere_limit"].get<size_t>(), g.known);
  // The reference points' own criteria are untouched by the grid (the DRP's error is zero).
  EXPECT_EQ(Named(r.criteria, "lens.DRP.sphere_error_dpt")->verdict, Verdict::kPass);
}

}  // namespace
}  // namespace lensqc::qc
