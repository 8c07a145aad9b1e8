// STEP and IGES reading and writing: round trips, face selection on a lens solid, error cases.
#include <gtest/gtest.h>

#include <BRepAlgoAPI_Common.hxx>
#include <BRepAlgoAPI_Cut.hxx>
#include <BRepBuilderAPI_Transform.hxx>
#include <BRepPrimAPI_MakeCylinder.hxx>
#include <BRepPrimAPI_MakeSphere.hxx>
#include <IGESControl_Controller.hxx>
#include <IGESControl_Writer.hxx>
#include <Interface_Static.hxx>
#include <STEPControl_Writer.hxx>
#include <TopExp_Explorer.hxx>
#include <TopoDS.hxx>
#include <TopoDS_Shape.hxx>
#include <algorithm>
#include <chrono>
#include <fstream>
#include <gp_Ax2.hxx>
#include <gp_Trsf.hxx>
#include <random>

#include "core/cache_folder.h"
#include "core/errors.h"
#include "nurbs/design.h"
#include "nurbs/sample_designs.h"
#include "nurbs_test_util.h"
#include "test_util.h"

namespace lensqc::nurbs {
namespace {

using lensqc::testing::ScratchDir;

double MaxPositionDifference(const ExactSurface& a, const ExactSurface& b) {
  double worst = 0;
  for (const Vec2& uv : testing::UvGrid(a.Domain(), 13))
    worst = std::max(worst, (a.Evaluate(uv).position - b.Evaluate(uv).position).norm());
  return worst;
}

TEST(DesignIo, StepAndIgesRoundTripOfTheSamples) {
  const auto dir = ScratchDir();
  for (const auto& [name, spec] : testing::AllSampleSpecs()) {
    const auto original = MakeSampleDesign(spec);
    for (const auto& [file, tolerance] : std::vector<std::pair<std::string, double>>{
             {name + ".step", 1e-9}, {name + ".IGS", 1e-8}}) {
      SCOPED_TRACE(file);
      WriteDesign(*original, dir / file);
      const Design design = ReadDesign(dir / file);
      ASSERT_EQ(design.faces.size(), 1u);
      EXPECT_EQ(design.face_index, 0);
      EXPECT_FALSE(design.selection_rule.empty());
      EXPECT_FALSE(design.declared_unit.empty());
      EXPECT_EQ(design.faces[0].surface_type, "BSplineSurface");
      const UvBox a = original->Domain(), b = design.surface->Domain();
      EXPECT_LT((a.min - b.min).norm() + (a.max - b.max).norm(), 1e-9);
      const double diff = MaxPositionDifference(*original, *design.surface);
      std::printf("[ info     ] %s: largest position change %.3e mm\n", file.c_str(), diff);
      EXPECT_LT(diff, tolerance);
      // Orientation and trim survive: normals up, the whole box inside.
      const SurfacePoint c = design.surface->Evaluate(b.Center());
      EXPECT_LT((c.normal - original->Evaluate(b.Center()).normal).norm(), 1e-9);
      EXPECT_TRUE(design.surface->Contains(b.Center()));
      EXPECT_TRUE(design.surface->Contains(b.min + 1e-6 * (b.max - b.min)));
      // Area and projected area of a 72 mm patch.
      EXPECT_GT(design.faces[0].projected_area_xy_mm2, 70.0 * 70.0);
      EXPECT_GT(design.faces[0].area_mm2, design.faces[0].projected_area_xy_mm2);
    }
  }
  // Atomic writes leave no temporary behind.
  for (const auto& entry : std::filesystem::directory_iterator(dir))
    EXPECT_EQ(entry.path().filename().string().front() == '.', false) << entry.path();
}

// A plus meniscus of 60 mm: front sphere R 88.33 (convex), back sphere R 120 (concave), 4 mm centre
// thickness, cylindrical edge. Three faces; the rule must pick the front one.
TopoDS_Shape LensSolid() {
  const double r1 = 88.33, r2 = 120, thickness = 4;
  // The front sphere's poles on the y axis and its seam at the bottom: its trim by the cylinder is
  // a general curve in (u, v).
  const TopoDS_Shape front =
      BRepPrimAPI_MakeSphere(gp_Ax2(gp_Pnt(0, 0, -r1), gp_Dir(0, 1, 0), gp_Dir(0, 0, -1)), r1)
          .Shape();
  const TopoDS_Shape back = BRepPrimAPI_MakeSphere(gp_Pnt(0, 0, -thickness - r2), r2).Shape();
  const TopoDS_Shape cylinder =
      BRepPrimAPI_MakeCylinder(gp_Ax2(gp_Pnt(0, 0, -20), gp_Dir(0, 0, 1)), 30, 30).Shape();
  const TopoDS_Shape body = BRepAlgoAPI_Common(cylinder, front).Shape();
  return BRepAlgoAPI_Cut(body, back).Shape();
}

void WriteShape(const TopoDS_Shape& shape, const std::filesystem::path& path) {
  if (path.extension() == ".step") {
    STEPControl_Writer writer;
    ASSERT_EQ(writer.Transfer(shape, STEPControl_AsIs), IFSelect_RetDone);
    ASSERT_EQ(writer.Write(path.string().c_str()), IFSelect_RetDone);
  } else {
    IGESControl_Controller::Init();
    IGESControl_Writer writer("MM", 1);
    ASSERT_TRUE(writer.AddShape(shape));
    writer.ComputeModel();
    ASSERT_TRUE(writer.Write(path.string().c_str()));
  }
}

// Every face's figures to the last bit.
void ExpectSameFaces(const Design& a, const Design& b) {
  ASSERT_EQ(a.faces.size(), b.faces.size());
  for (size_t i = 0; i < a.faces.size(); ++i) {
    SCOPED_TRACE(i);
    const FaceInfo &f = a.faces[i], &g = b.faces[i];
    EXPECT_EQ(f.index, g.index);
    EXPECT_EQ(f.surface_type, g.surface_type);
    EXPECT_EQ(f.area_mm2, g.area_mm2);
    EXPECT_EQ(f.projected_area_xy_mm2, g.projected_area_xy_mm2);
    EXPECT_EQ(f.centroid, g.centroid);
    EXPECT_EQ(f.bounds.min, g.bounds.min);
    EXPECT_EQ(f.bounds.max, g.bounds.max);
  }
}

// The design cache: the first read translates the file and keeps its shape under the caller's
// key; the next reads it back with the same faces (their figures too, which it keeps rather than
// computes again), unit and surface to the last bit; a damaged cache file is ignored and
// rewritten; a bad key is refused; ForgetCachedDesign removes it.
TEST(DesignIo, TheDesignCacheGivesTheSameDesignAndSurvivesADamagedFile) {
  const auto dir = ScratchDir();
  const auto original = MakeSampleDesign(testing::AllSampleSpecs().front().spec);
  WriteDesign(*original, dir / "d.step");
  const Design plain = ReadDesign(dir / "d.step");
  DesignReadOptions o;
  o.cache_dir = dir / "cache";
  o.sha256 = std::string(64, 'a');
  const auto cache_file = o.cache_dir / (std::string("design-") + o.sha256 + ".step.brep");
  auto same = [&](const Design& d) {
    ASSERT_EQ(d.faces.size(), plain.faces.size());
    EXPECT_EQ(d.declared_unit, plain.declared_unit);
    EXPECT_EQ(d.selection_rule, plain.selection_rule);
    EXPECT_EQ(d.surface->Describe(), plain.surface->Describe());
    EXPECT_EQ(MaxPositionDifference(*d.surface, *plain.surface), 0.0);
    EXPECT_EQ(d.surface->Bounds().min, plain.surface->Bounds().min);
    EXPECT_EQ(d.surface->Bounds().max, plain.surface->Bounds().max);
    ExpectSameFaces(d, plain);
  };
  same(ReadDesign(dir / "d.step", o));  // translated, then written
  ASSERT_TRUE(std::filesystem::exists(cache_file));
  EXPECT_TRUE(IsCacheFileName(cache_file));  // the folder's trim knows the name (cache_folder.h)
  const auto long_ago = std::filesystem::file_time_type::clock::now() - std::chrono::hours(24);
  std::filesystem::last_write_time(cache_file, long_ago);
  same(ReadDesign(dir / "d.step", o));  // from the cache, which marks the file used
  EXPECT_GT(std::filesystem::last_write_time(cache_file), long_ago + std::chrono::hours(23));
  {
    std::ofstream damaged(cache_file, std::ios::binary | std::ios::trunc);
    damaged << "LENSQC-DESIGN 1\nmillimetre\n\nnot a shape";
  }
  same(ReadDesign(dir / "d.step", o));  // ignored, translated again
  EXPECT_GT(std::filesystem::file_size(cache_file), 1000u);  // and rewritten
  {
    std::ofstream damaged(cache_file, std::ios::binary | std::ios::trunc);
    damaged << "LENSQC-DESIGN 3\nmillimetre\n\nfaces 1\n0x1p+0 not a number\n";
  }
  same(ReadDesign(dir / "d.step", o));  // a face's figures damaged: ignored too
  ForgetCachedDesign(o);
  EXPECT_FALSE(std::filesystem::exists(cache_file));
  o.sha256 = "../../etc/passwd";
  EXPECT_THROW(ReadDesign(dir / "d.step", o), InvalidInputError);
}

// A solid's faces, trimmed ones among them, keep their figures and their choice through the cache.
TEST(DesignIo, TheDesignCacheKeepsEveryFacesFigures) {
  const auto dir = ScratchDir();
  WriteShape(LensSolid(), dir / "lens.step");
  DesignReadOptions o;
  o.cache_dir = dir / "cache";
  o.sha256 = std::string(64, 'b');
  const Design plain = ReadDesign(dir / "lens.step");
  const Design first = ReadDesign(dir / "lens.step", o);
  const Design cached = ReadDesign(dir / "lens.step", o);
  ASSERT_EQ(plain.faces.size(), 3u);
  ExpectSameFaces(first, plain);
  ExpectSameFaces(cached, plain);
  EXPECT_EQ(cached.face_index, plain.face_index);
  EXPECT_EQ(cached.selection_rule, plain.selection_rule);
  EXPECT_EQ(cached.surface->Bounds().min, plain.surface->Bounds().min);
  EXPECT_EQ(cached.surface->Bounds().max, plain.surface->Bounds().max);
  EXPECT_EQ(MaxPositionDifference(*cached.surface, *plain.surface), 0.0);
}

TEST(DesignIo, LensSolidPicksTheFrontFaceAndFaceOverrides) {
  const auto dir = ScratchDir();
  const TopoDS_Shape lens = LensSolid();
  for (const std::string file : {"lens.step", "lens.iges"}) {
    SCOPED_TRACE(file);
    WriteShape(lens, dir / file);
    const Design design = ReadDesign(dir / file);
    ASSERT_EQ(design.faces.size(), 3u);
    const FaceInfo& chosen = design.faces[design.face_index];
    EXPECT_EQ(chosen.surface_type, "SphericalSurface");
    EXPECT_NEAR(chosen.projected_area_xy_mm2, M_PI * 900, 0.01 * M_PI * 900);
    EXPECT_NE(design.selection_rule.find("largest area projected"), std::string::npos);
    // The front surface: apex at the origin, normal up, curvature 1/88.33.
    const FootPoint apex = design.surface->Project(Vec3(0, 0, 0.5));
    EXPECT_LT(apex.position.norm(), 1e-7);
    EXPECT_NEAR(apex.signed_distance_mm, 0.5, 1e-7);
    EXPECT_TRUE(apex.inside);
    EXPECT_NEAR(design.surface->Curvature(apex.uv).mean, 1 / 88.33, 1e-9);
    EXPECT_NEAR(design.surface->Bounds().max.z(), 0.0, 1e-6);
    EXPECT_NEAR(design.surface->Bounds().max.x(), 30.0, 1e-3);
    // Beyond the trimming circle (r = 30) the foot point is on the circle, inside = false.
    const double z40 = -(88.33 - std::sqrt(88.33 * 88.33 - 40 * 40));
    const FootPoint rim = design.surface->Project(Vec3(40, 0, z40));
    EXPECT_FALSE(rim.inside);
    EXPECT_NEAR(std::hypot(rim.position.x(), rim.position.y()), 30.0, 1e-6);
    EXPECT_NEAR(rim.position.y(), 0.0, 1e-6);
    EXPECT_FALSE(design.surface->Contains(rim.uv + 1e-3 * (rim.uv - apex.uv)));
    // The trimmed face tessellates within tolerance too.
    const Tessellation t = design.surface->Tessellate(0.01);
    EXPECT_LE(t.achieved_chord_mm, 0.01);
    // Vertices snapped onto the trim: the mesh covers the face up to its rim.
    EXPECT_GT(t.mesh.Area(), 0.995 * chosen.area_mm2);
    EXPECT_LT(t.mesh.Area(), chosen.area_mm2);
    double rim_radius = 0;
    for (const Vec3& v : t.mesh.vertices)
      rim_radius = std::max(rim_radius, std::hypot(v.x(), v.y()));
    EXPECT_NEAR(rim_radius, 30.0, 1e-6);
    // Written and read back, the trimmed front face keeps its trim.
    WriteDesign(*design.surface, dir / ("front-" + file));
    const Design front = ReadDesign(dir / ("front-" + file));
    ASSERT_EQ(front.faces.size(), 1u);
    EXPECT_NEAR(front.faces[0].area_mm2, chosen.area_mm2, 1e-6 * chosen.area_mm2);
    EXPECT_FALSE(front.surface->Project(Vec3(40, 0, z40)).inside);
    EXPECT_NEAR(front.surface->Project(Vec3(0, 0, 0.5)).signed_distance_mm, 0.5, 1e-7);
    // The other sphere, forced by index, is the back surface: apex at z = -4, normal still up.
    int back = -1;
    for (const FaceInfo& f : design.faces)
      if (f.surface_type == "SphericalSurface" && f.index != design.face_index) back = f.index;
    ASSERT_GE(back, 0);
    DesignReadOptions options;
    options.face = back;
    const Design forced = ReadDesign(dir / file, options);
    EXPECT_EQ(forced.face_index, back);
    EXPECT_NE(forced.selection_rule.find("caller"), std::string::npos);
    const FootPoint back_apex = forced.surface->Project(Vec3(0, 0, 0));
    EXPECT_NEAR(back_apex.position.z(), -4.0, 1e-7);
    EXPECT_NEAR(back_apex.signed_distance_mm, 4.0, 1e-7);
    EXPECT_NEAR(forced.surface->Curvature(back_apex.uv).mean, 1 / 120.0, 1e-9);
    // Out of range: the message says how many faces there are.
    options.face = 3;
    try {
      ReadDesign(dir / file, options);
      FAIL() << "no exception";
    } catch (const InvalidInputError& e) {
      EXPECT_NE(std::string(e.what()).find("3 faces"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(file), std::string::npos) << e.what();
    }
  }
}

// A file declared in inches reads back in millimetres.
TEST(DesignIo, InchFilesReadInMillimetres) {
  const auto dir = ScratchDir();
  const TopoDS_Shape ball = BRepPrimAPI_MakeSphere(gp_Pnt(0, 0, -88.33), 88.33).Shape();
  const TopoDS_Face face = TopoDS::Face(TopExp_Explorer(ball, TopAbs_FACE).Current());
  {
    // OCCT 7.6's STEP writer labels the file with write.step.unit but does not convert the
    // coordinates: give it the face in inches.
    gp_Trsf to_inch;
    to_inch.SetScale(gp_Pnt(0, 0, 0), 1 / 25.4);
    const TopoDS_Shape face_in = BRepBuilderAPI_Transform(face, to_inch, true).Shape();
    STEPControl_Writer writer;
    Interface_Static::SetCVal("write.step.unit", "INCH");
    ASSERT_EQ(writer.Transfer(face_in, STEPControl_AsIs), IFSelect_RetDone);
    ASSERT_EQ(writer.Write((dir / "inch.step").string().c_str()), IFSelect_RetDone);
    Interface_Static::SetCVal("write.step.unit", "MM");
    IGESControl_Controller::Init();
    IGESControl_Writer iges("IN", 0);
    ASSERT_TRUE(iges.AddShape(face));
    iges.ComputeModel();
    ASSERT_TRUE(iges.Write((dir / "inch.igs").string().c_str()));
  }
  for (const std::string file : {"inch.step", "inch.igs"}) {
    SCOPED_TRACE(file);
    const Design design = ReadDesign(dir / file);
    EXPECT_NEAR(design.surface->Bounds().min.z(), -2 * 88.33, 1e-6);
    std::string unit = design.declared_unit;
    std::transform(unit.begin(), unit.end(), unit.begin(), ::tolower);
    EXPECT_EQ(unit.substr(0, 2), "in") << design.declared_unit;
    for (const Vec2& uv : testing::UvGrid(design.surface->Domain(), 5)) {
      const Vec3 p = design.surface->Evaluate(uv).position;
      EXPECT_NEAR((p - Vec3(0, 0, -88.33)).norm(), 88.33, 1e-6);
    }
    const FootPoint apex = design.surface->Project(Vec3(0, 0, 1));
    EXPECT_NEAR(apex.signed_distance_mm, 1.0, 1e-6);
    EXPECT_NEAR(design.surface->Curvature(apex.uv).mean, 1 / 88.33, 1e-9);
  }
}

template <class Error>
void ExpectErrorNaming(const std::filesystem::path& path, const DesignReadOptions& options = {}) {
  try {
    ReadDesign(path, options);
    ADD_FAILURE() << "no exception for " << path;
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(path.string()), std::string::npos) << e.what();
  } catch (const std::exception& e) {
    ADD_FAILURE() << "wrong exception type for " << path << ": " << e.what();
  }
}

TEST(DesignIo, ErrorsNameTheFile) {
  const auto dir = ScratchDir();
  ExpectErrorNaming<IoError>(dir / "missing.step");
  std::filesystem::create_directories(dir / "folder.step");
  ExpectErrorNaming<IoError>(dir / "folder.step");

  auto rng = lensqc::testing::Rng(3);
  for (const std::string name : {"random.step", "random.igs", "empty.stp"}) {
    std::ofstream out(dir / name, std::ios::binary);
    if (name != "empty.stp")
      for (int i = 0; i < 20000; ++i) out.put(static_cast<char>(rng() & 0xff));
  }
  ExpectErrorNaming<InvalidInputError>(dir / "random.step");
  ExpectErrorNaming<InvalidInputError>(dir / "random.igs");
  ExpectErrorNaming<InvalidInputError>(dir / "empty.stp");

  // A sample written to STEP and IGES, cut in half.
  SampleDesignSpec spec;
  spec.kind = SampleDesignKind::kProgressive;
  const auto s = MakeSampleDesign(spec);
  for (const std::string name : {"whole.step", "whole.iges"}) {
    WriteDesign(*s, dir / name);
    std::ifstream in(dir / name, std::ios::binary);
    std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    const std::string cut = "truncated" + std::filesystem::path(name).extension().string();
    std::ofstream(dir / cut, std::ios::binary) << text.substr(0, text.size() / 2);
    ExpectErrorNaming<InvalidInputError>(dir / cut);
  }

  // One broken entity (an extra argument to the B-spline surface): the message names it.
  {
    std::ifstream in(dir / "whole.step", std::ios::binary);
    std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    const std::string key = " = B_SPLINE_SURFACE_WITH_KNOTS(";
    const size_t at = text.find(key);
    ASSERT_NE(at, std::string::npos);
    const size_t line = text.rfind('\n', at) + 1;
    const std::string id = text.substr(line, at - line);  // "#176"
    text.insert(at + key.size(), "#5,");
    std::ofstream(dir / "broken.step", std::ios::binary) << text;
    try {
      ReadDesign(dir / "broken.step");
      ADD_FAILURE() << "no exception";
    } catch (const InvalidInputError& e) {
      EXPECT_NE(std::string(e.what()).find("broken.step"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(id), std::string::npos) << id << ": " << e.what();
    }
  }

  std::ofstream(dir / "design.txt") << "not a design\n";
  ExpectErrorNaming<InvalidInputError>(dir / "design.txt");
  DesignReadOptions options;
  options.face = 1;
  ExpectErrorNaming<InvalidInputError>(dir / "whole.step", options);
  options.face = -1;
  EXPECT_THROW(options.Validate(), InvalidInputError);
}

// WriteDesign refuses surfaces it did not make, and unknown extensions.
class Plane final : public ExactSurface {
 public:
  std::string Describe() const override { return "plane"; }
  UvBox Domain() const override { return {Vec2(-1, -1), Vec2(1, 1)}; }
  bool Contains(const Vec2& uv) const override { return Domain().Contains(uv); }
  Aabb Bounds() const override { return {}; }
  SurfacePoint Evaluate(const Vec2& uv) const override {
    SurfacePoint p;
    p.uv = uv;
    p.position = Vec3(uv.x(), uv.y(), 0);
    return p;
  }
  SurfaceCurvature Curvature(const Vec2&) const override { return {}; }
  FootPoint Project(const Vec3&, const Vec2* = nullptr) const override { return {}; }
  Tessellation Tessellate(double) const override { return {}; }
};

TEST(DesignIo, WriteRejectsForeignSurfacesAndBadPaths) {
  const auto dir = ScratchDir();
  EXPECT_THROW(WriteDesign(Plane(), dir / "plane.step"), InvalidInputError);
  const auto s = MakeSampleDesign({});
  EXPECT_THROW(WriteDesign(*s, dir / "sphere.obj"), InvalidInputError);
  EXPECT_THROW(WriteDesign(*s, dir / "no" / "such" / "folder.step"), IoError);
  EXPECT_FALSE(std::filesystem::exists(dir / "sphere.obj"));
}

}  // namespace
}  // namespace lensqc::nurbs
