// The ExactSurface of a face, on the sample designs: derivatives, foot points, tessellation.
#include <BRepBuilderAPI_MakeFace.hxx>
#include <BRepGProp.hxx>
#include <GProp_GProps.hxx>
#include <BRep_Tool.hxx>
#include <Geom_BSplineSurface.hxx>
#include <TColStd_Array1OfInteger.hxx>
#include <TColStd_Array1OfReal.hxx>
#include <TColStd_Array2OfReal.hxx>
#include <TColgp_Array2OfPnt.hxx>
#include <TopoDS_Face.hxx>
#include <gp_Pnt.hxx>
#include <gp_Vec.hxx>
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "core/errors.h"
#include "core/parallel.h"
#include "nurbs/face_surface.h"
#include "nurbs/sample_designs.h"
#include "nurbs_test_util.h"
#include "test_util.h"

namespace lensqc::nurbs {
namespace {

TEST(FaceSurface, DerivativesMatchFiniteDifferences) {
  for (const auto& [name, spec] : testing::AllSampleSpecs()) {
    SCOPED_TRACE(name);
    const auto s = MakeSampleDesign(spec);
    const double h = 1e-4;
    for (const Vec2& uv : testing::UvGrid(s->Domain(), 5)) {
      const Vec2 c = s->Domain().Clamp(uv) * 0.98;  // keep the stencil inside the box
      const SurfacePoint p = s->Evaluate(c);
      const Vec2 du(h, 0), dv(0, h);
      const auto pos = [&](const Vec2& q) { return s->Evaluate(q).position; };
      const auto der_u = [&](const Vec2& q) { return s->Evaluate(q).du; };
      EXPECT_LT((p.du - (pos(c + du) - pos(c - du)) / (2 * h)).norm(), 1e-6);
      EXPECT_LT((p.dv - (pos(c + dv) - pos(c - dv)) / (2 * h)).norm(), 1e-6);
      EXPECT_LT((p.duu - (der_u(c + du) - der_u(c - du)) / (2 * h)).norm(), 1e-6);
      EXPECT_LT((p.duv - (der_u(c + dv) - der_u(c - dv)) / (2 * h)).norm(), 1e-6);
      EXPECT_NEAR(p.normal.norm(), 1.0, 1e-12);
      EXPECT_GT(p.normal.z(), 0.0);
      EXPECT_LT(std::abs(p.normal.dot(p.du)), 1e-9 * p.du.norm());
    }
  }
}

// The span polynomials (a non-rational surface) and span caches (BSplSLib_Cache per knot span, a
// rational one) give OCCT's own Geom_BSplineSurface::D2, on every sample design, at random points, on the knots themselves (where two
// spans meet) and in the first and last spans; also from several threads at once.
TEST(FaceSurface, SpanCachedEvaluationIsOcctsOwn) {
  for (const auto& [name, spec] : testing::AllSampleSpecs()) {
    SCOPED_TRACE(name);
    const auto s = MakeSampleDesign(spec);
    const TopoDS_Face* face = internal::FaceOf(*s);
    ASSERT_NE(face, nullptr);
    const Handle(Geom_BSplineSurface) bs =
        Handle(Geom_BSplineSurface)::DownCast(BRep_Tool::Surface(*face));
    ASSERT_FALSE(bs.IsNull());
    std::vector<Vec2> uvs = testing::UvGrid(s->Domain(), 7);
    std::mt19937 rng(3);
    std::uniform_real_distribution<double> u01(0.0, 1.0);
    const UvBox box = s->Domain();
    for (int k = 0; k < 200; ++k)
      uvs.push_back(box.min + Vec2(u01(rng), u01(rng)).cwiseProduct(box.max - box.min));
    for (int i = bs->UKnots().Lower(); i <= bs->UKnots().Upper(); i += 3)
      uvs.push_back(box.Clamp(Vec2(bs->UKnot(i), bs->VKnot(std::min(i, bs->NbVKnots())))));
    std::vector<double> worst(uvs.size(), 0.0);
    ParallelFor(uvs.size(), [&](size_t begin, size_t end) {
      for (size_t q = begin; q < end; ++q) {
        const Vec2& uv = uvs[q];
        gp_Pnt p;
        gp_Vec du, dv, duu, dvv, duv;
        bs->D2(uv.x(), uv.y(), p, du, dv, duu, dvv, duv);
        const SurfacePoint e = s->Evaluate(uv);
        const auto v = [](const gp_XYZ& x) { return Vec3(x.X(), x.Y(), x.Z()); };
        worst[q] = std::max({(e.position - v(p.XYZ())).norm(), (e.du - v(du.XYZ())).norm(),
                             (e.dv - v(dv.XYZ())).norm(), (e.duu - v(duu.XYZ())).norm(),
                             (e.duv - v(duv.XYZ())).norm(), (e.dvv - v(dvv.XYZ())).norm()});
      }
    }, {.min_items_per_thread = 1, .chunk = 8});
    EXPECT_LT(*std::max_element(worst.begin(), worst.end()), 1e-9);
  }
}

// Degrees other than the sample designs' 3 x 3, uneven knots with a double interior knot (a span
// where the surface is only C1), rational and not: the evaluation is Geom_BSplineSurface::D2's,
// in the spans and beyond the knots (a foot point's Newton steps may look there).
TEST(FaceSurface, SpanEvaluationOfAnyDegreeAndKnotsIsOcctsOwn) {
  for (const bool rational : {false, true}) {
    SCOPED_TRACE(rational ? "rational" : "polynomial");
    const int p = 5, q = 2;
    TColStd_Array1OfReal uk(1, 4), vk(1, 5);
    TColStd_Array1OfInteger um(1, 4), vm(1, 5);
    const double ukv[] = {-3.0, -0.4, 1.1, 4.0}, vkv[] = {0.0, 0.7, 1.0, 2.6, 3.0};
    const int umv[] = {p + 1, 2, 1, p + 1}, vmv[] = {q + 1, 1, 2, 1, q + 1};
    for (int i = 0; i < 4; ++i) uk(i + 1) = ukv[i], um(i + 1) = umv[i];
    for (int i = 0; i < 5; ++i) vk(i + 1) = vkv[i], vm(i + 1) = vmv[i];
    const int nu = (p + 1 + 2 + 1 + p + 1) - p - 1, nv = (q + 1 + 1 + 2 + 1 + q + 1) - q - 1;
    TColgp_Array2OfPnt poles(1, nu, 1, nv);
    TColStd_Array2OfReal weights(1, nu, 1, nv);
    std::mt19937 rng(11);
    std::uniform_real_distribution<double> jitter(-0.3, 0.3), w(0.6, 1.6);
    for (int i = 1; i <= nu; ++i)
      for (int j = 1; j <= nv; ++j) {
        poles(i, j) = gp_Pnt(10.0 * i + jitter(rng), 7.0 * j + jitter(rng),
                             0.02 * (i * i - j * j) + jitter(rng));
        weights(i, j) = rational ? w(rng) : 1.0;
      }
    const Handle(Geom_BSplineSurface) bs =
        rational ? new Geom_BSplineSurface(poles, weights, uk, vk, um, vm, p, q)
                 : new Geom_BSplineSurface(poles, uk, vk, um, vm, p, q);
    const TopoDS_Face face = BRepBuilderAPI_MakeFace(bs, 1e-7);
    const auto s = internal::MakeFaceSurface(face, "test face");
    std::vector<Vec2> uvs = testing::UvGrid(s->Domain(), 9);
    std::mt19937 pick(5);
    std::uniform_real_distribution<double> u(-3.2, 4.2), v(-0.2, 3.2);
    for (int k = 0; k < 300; ++k) uvs.emplace_back(u(pick), v(pick));
    for (double ku : ukv)  // on the knots themselves, where the span is the one they begin
      for (double kv : vkv) uvs.emplace_back(ku, kv);
    for (const Vec2& uv : uvs) {
      gp_Pnt pt;
      gp_Vec du, dv, duu, dvv, duv;
      bs->D2(uv.x(), uv.y(), pt, du, dv, duu, dvv, duv);
      const SurfacePoint e = s->Evaluate(uv);
      const auto x = [](const gp_XYZ& c) { return Vec3(c.X(), c.Y(), c.Z()); };
      const auto near = [](const Vec3& a, const Vec3& b) {
        return (a - b).norm() <= 1e-10 * std::max(1.0, b.norm());
      };
      EXPECT_TRUE(near(e.position, x(pt.XYZ())) && near(e.du, x(du.XYZ())) &&
                  near(e.dv, x(dv.XYZ())) && near(e.duu, x(duu.XYZ())) &&
                  near(e.duv, x(duv.XYZ())) && near(e.dvv, x(dvv.XYZ())))
          << "at (" << uv.x() << ", " << uv.y() << ")";
    }
  }
}

// Points on the surface, and points moved along the normal by +-0.5 and +-2 mm, down to 0.01 mm
// from the patch corners: the foot point is the original point.
TEST(FaceSurface, FootPointsOnAndOffTheSurface) {
  for (const auto& [name, spec] : testing::AllSampleSpecs()) {
    SCOPED_TRACE(name);
    const auto s = MakeSampleDesign(spec);
    const UvBox box = s->Domain();
    std::vector<Vec2> uvs = testing::UvGrid(box, 9);
    const Vec2 eps(0.01, 0.01);
    for (const Vec2& corner :
         {box.min, box.max, Vec2(box.min.x(), box.max.y()), Vec2(box.max.x(), box.min.y())}) {
      const Vec2 inward = (box.Center() - corner).cwiseSign();
      uvs.push_back(corner + inward.cwiseProduct(eps));
      uvs.push_back(corner + inward.cwiseProduct(Vec2(0.01, 3.0)));
    }
    for (const Vec2& uv : uvs) {
      const SurfacePoint p = s->Evaluate(uv);
      const bool on_box = !box.Contains(uv, -1e-12);
      for (double offset : {0.0, 0.5, -0.5, 2.0, -2.0}) {
        if (on_box && offset != 0.0) continue;  // beyond the edge the foot point moves
        const Vec3 q = p.position + offset * p.normal;
        const FootPoint fp = s->Project(q);
        EXPECT_TRUE(fp.converged) << "uv " << uv.transpose() << " offset " << offset;
        EXPECT_NEAR(fp.signed_distance_mm, offset, 1e-9) << "uv " << uv.transpose();
        EXPECT_LT((fp.position - p.position).norm(), 1e-8) << "uv " << uv.transpose();
        EXPECT_EQ(fp.inside, !on_box) << "uv " << uv.transpose();
        const Vec2 seed = uv + Vec2(0.7, -0.4);
        const FootPoint seeded = s->Project(q, &seed);
        EXPECT_NEAR(seeded.signed_distance_mm, offset, 1e-9);
      }
    }
  }
}

// Newton's foot point is the nearest of a dense set of surface samples, also beyond the edges and
// corners of the patch, where it lands on the boundary (inside = false).
TEST(FaceSurface, FootPointIsTheClosestPointIncludingTheBoundary) {
  SampleDesignSpec spec;
  spec.kind = SampleDesignKind::kProgressive;
  const auto s = MakeSampleDesign(spec);
  const UvBox box = s->Domain();
  std::vector<Vec3> samples;
  for (const Vec2& uv : testing::UvGrid(box, 301)) samples.push_back(s->Evaluate(uv).position);
  auto rng = lensqc::testing::Rng(11);
  std::uniform_real_distribution<double> xy(-45, 45), z(-12, 4);
  int outside = 0;
  for (int k = 0; k < 200; ++k) {
    const Vec3 q(xy(rng), xy(rng), z(rng));
    const FootPoint fp = s->Project(q);
    ASSERT_TRUE(fp.converged);
    double best = 1e300;
    for (const Vec3& p : samples) best = std::min(best, (p - q).norm());
    const double d = (fp.position - q).norm();
    // No sample is nearer; inside, the offset is along the normal (orthogonality).
    EXPECT_LE(d, best + 1e-9);
    if (fp.inside) {
      EXPECT_LT((q - fp.position).cross(fp.normal).norm(), 1e-9);
    }
    if (!fp.inside) {
      ++outside;
      EXPECT_FALSE(box.Contains(fp.uv, -1e-12));  // on the boundary
    }
  }
  EXPECT_GT(outside, 10);
  // Straight out beyond a corner: the foot point is the corner itself.
  const SurfacePoint corner = s->Evaluate(box.max);
  const Vec3 q = corner.position + 3.0 * (corner.du.normalized() + corner.dv.normalized());
  const FootPoint fp = s->Project(q);
  EXPECT_LT((fp.uv - box.max).norm(), 1e-12);
  EXPECT_FALSE(fp.inside);
}

TEST(FaceSurface, ProjectAllIsDeterministicAndMatchesProject) {
  SampleDesignSpec spec;
  spec.kind = SampleDesignKind::kToric;
  const auto s = MakeSampleDesign(spec);
  auto rng = lensqc::testing::Rng(5);
  std::uniform_real_distribution<double> xy(-34, 34), off(-1, 1);
  std::vector<Vec3> queries;
  for (int k = 0; k < 5000; ++k) {
    const SurfacePoint p = s->Evaluate(Vec2(xy(rng), xy(rng)));
    queries.push_back(p.position + off(rng) * p.normal);
  }
  const auto a = s->ProjectAll(queries), b = s->ProjectAll(queries);
  ASSERT_EQ(a.size(), queries.size());
  for (size_t i = 0; i < queries.size(); i += 1) {
    EXPECT_EQ(a[i].uv, b[i].uv);
    if (i % 97 == 0) {
      const FootPoint one = s->Project(queries[i]);
      EXPECT_EQ(one.uv, a[i].uv);
      EXPECT_EQ(one.signed_distance_mm, a[i].signed_distance_mm);
    }
  }
}

// Independent check of a tessellation: every triangle sampled on a barycentric lattice of 28
// points, each projected onto the surface from scratch.
double DenseChordError(const ExactSurface& s, const Mesh& mesh) {
  double worst = 0;
  std::vector<Vec3> points;
  constexpr int kN = 6;
  for (const auto& t : mesh.triangles)
    for (int i = 0; i <= kN; ++i)
      for (int j = 0; i + j <= kN; ++j) {
        const double a = double(i) / kN, b = double(j) / kN;
        points.push_back((1 - a - b) * mesh.vertices[t[0]] + a * mesh.vertices[t[1]] +
                         b * mesh.vertices[t[2]]);
      }
  for (const FootPoint& fp : s.ProjectAll(points))
    worst = std::max(worst, std::abs(fp.signed_distance_mm));
  return worst;
}

TEST(FaceSurface, TessellationMeetsTheChordTolerance) {
  for (const auto& [name, spec] : testing::AllSampleSpecs()) {
    if (spec.kind != SampleDesignKind::kToric && spec.kind != SampleDesignKind::kProgressive)
      continue;
    const auto s = MakeSampleDesign(spec);
    for (double chord : {0.1, 0.02, 0.005}) {
      SCOPED_TRACE(name + " chord " + std::to_string(chord));
      const Tessellation t = s->Tessellate(chord);
      EXPECT_EQ(t.requested_chord_mm, chord);
      EXPECT_LE(t.achieved_chord_mm, chord);
      EXPECT_GT(t.achieved_chord_mm, 0.2 * chord);  // not needlessly fine
      EXPECT_NO_THROW(t.mesh.Validate());
      ASSERT_EQ(t.mesh.normals.size(), t.mesh.vertices.size());
      const double dense = DenseChordError(*s, t.mesh);
      EXPECT_LE(dense, chord);
      EXPECT_LE(dense, 1.05 * t.achieved_chord_mm + 1e-12);  // the reported figure is honest
      // Counter-clockwise seen from +z, normals up, vertices on the surface.
      for (const auto& tri : t.mesh.triangles) {
        const Vec3 n = (t.mesh.vertices[tri[1]] - t.mesh.vertices[tri[0]])
                           .cross(t.mesh.vertices[tri[2]] - t.mesh.vertices[tri[0]]);
        ASSERT_GT(n.z(), 0.0);
        ASSERT_GT(n.dot(t.mesh.normals[tri[0]]), 0.0);
      }
      const FootPoint v = s->Project(t.mesh.vertices[t.mesh.NumVertices() / 3]);
      EXPECT_LT(std::abs(v.signed_distance_mm), 1e-9);
    }
  }
}

TEST(FaceSurface, TessellateRejectsBadChord) {
  const auto s = MakeSampleDesign({});
  EXPECT_THROW(s->Tessellate(0.0), InvalidInputError);
  EXPECT_THROW(s->Tessellate(-1.0), InvalidInputError);
  EXPECT_THROW(s->Tessellate(std::nan("")), InvalidInputError);
}

// An untrimmed B-spline face's area, centroid and projected area by quadrature over its knot
// spans are OCCT's GProp figures (integrated to 1e-11) and the densely sampled projected area;
// other surfaces are left to those.
TEST(FaceSurface, NaturalSplineIntegralsAreGPropsFigures) {
  int served = 0;
  for (const auto& [name, spec] : testing::AllSampleSpecs()) {
    SCOPED_TRACE(name);
    const auto s = MakeSampleDesign(spec);
    const std::optional<internal::FaceIntegrals> q = internal::NaturalSplineIntegrals(*s);
    if (s->Describe().find("rational") != std::string::npos ||
        s->Describe().find("B-spline") == std::string::npos) {
      EXPECT_FALSE(q.has_value());
      continue;
    }
    ASSERT_TRUE(q.has_value());
    ++served;
    // GProp's adaptive integration to 1e-11 (its default fixed rule is 6e-9 off on progressive).
    GProp_GProps props;
    BRepGProp::SurfaceProperties(*internal::FaceOf(*s), props, 1e-11);
    const gp_Pnt c = props.CentreOfMass();
    EXPECT_NEAR(q->area_mm2, props.Mass(), 1e-10 * props.Mass());
    EXPECT_LT((q->centroid - Vec3(c.X(), c.Y(), c.Z())).norm(), 1e-10 * std::sqrt(props.Mass()));
    const double sampled = internal::ProjectedAreaXy(*s, 512);
    EXPECT_NEAR(q->projected_area_xy_mm2, sampled, 1e-5 * sampled);
  }
  EXPECT_GT(served, 0);
}

// A face over part of its B-spline's parameter box (a rectangle cut out of it, as WriteDesign
// writes a box): the spans are clipped to the face's box, the figures are the face's.
TEST(FaceSurface, NaturalSplineIntegralsOfAFaceOverPartOfItsSurface) {
  SampleDesignSpec spec;
  spec.kind = SampleDesignKind::kProgressive;
  const auto whole = MakeSampleDesign(spec);
  Handle(Geom_BSplineSurface) bs =
      Handle(Geom_BSplineSurface)::DownCast(BRep_Tool::Surface(*internal::FaceOf(*whole)));
  ASSERT_FALSE(bs.IsNull());
  double u0, u1, v0, v1;
  bs->Bounds(u0, u1, v0, v1);
  // Cut through spans (not on knots), off-centre.
  const double a = u0 + 0.137 * (u1 - u0), b = u1 - 0.291 * (u1 - u0);
  const double c = v0 + 0.203 * (v1 - v0), d = v1 - 0.089 * (v1 - v0);
  const TopoDS_Face face = BRepBuilderAPI_MakeFace(bs, a, b, c, d, 1e-7).Face();
  const auto part = internal::MakeFaceSurface(face, "part", nullptr);
  const std::optional<internal::FaceIntegrals> q = internal::NaturalSplineIntegrals(*part);
  ASSERT_TRUE(q.has_value()) << part->Describe();
  GProp_GProps props;
  BRepGProp::SurfaceProperties(face, props, 1e-11);
  const gp_Pnt m = props.CentreOfMass();
  EXPECT_NEAR(q->area_mm2, props.Mass(), 1e-10 * props.Mass());
  EXPECT_LT((q->centroid - Vec3(m.X(), m.Y(), m.Z())).norm(), 1e-10 * std::sqrt(props.Mass()));
  const double sampled = internal::ProjectedAreaXy(*part, 512);
  EXPECT_NEAR(q->projected_area_xy_mm2, sampled, 1e-5 * sampled);
  EXPECT_LT(q->area_mm2, 0.7 * internal::NaturalSplineIntegrals(*whole)->area_mm2);
}

TEST(FaceSurface, DescribeNamesTheSurface) {
  const auto s = MakeSampleDesign({});
  EXPECT_NE(s->Describe().find("B-spline"), std::string::npos) << s->Describe();
  EXPECT_NE(s->Describe().find("rational"), std::string::npos) << s->Describe();
  EXPECT_NE(s->Describe().find("sphere"), std::string::npos) << s->Describe();
}

}  // namespace
}  // namespace lensqc::nurbs
