// The ExactSurface of an OpenCASCADE face.
//
// Thread safety: every const method evaluates Geom_Surface / Geom2d_Curve directly (OCCT 7.6 keeps
// no evaluation cache in Geom_BSplineSurface; the caches live in the adaptors, which are not used
// here), and the precomputed tables (samples, kd-tree, trim polygon) are immutable after
// construction.
//
// Normal orientation: n = s * (Su x Sv) / |Su x Sv| with one sign s for the whole face. s starts
// from the face orientation (-1 for TopAbs_REVERSED) and is flipped once if n.z < 0 at the centre
// of the parameter box, so that the normal points to the measured (+z) side.
//
// Curvature: from the first and second fundamental forms with the oriented normal and the second
// form taken as II = -S_ij . n, so that a surface whose centre of curvature lies on the -n side
// (convex seen from the normal) has positive curvature.
//
// Trim: a face whose pcurves all run along its parameter box is untrimmed (Contains tests the box).
// Otherwise each wire's pcurves are sampled 4096 times per edge, in wire order, into a closed uv
// polygon, and Contains is an even-odd ray test over the polygon's segments bucketed by v (about
// 1e-6 mm at a 30 mm circular trim). This is our own classifier rather than
// BRepTopAdaptor_FClass2d so that it is lock-free and cheap per query.
//
// Project: nearest of 64 x 64 samples (nanoflann kd-tree) as the seed, then Newton on
// |S(u, v) - q|^2 / 2 with the box as bound constraints (a coordinate on the box whose gradient
// points out stays there), Gauss-Newton where the Hessian is not positive, backtracking for large
// steps. Converged when the tangential residual is below 1e-11 mm. Beyond the trim of a trimmed
// face the foot point is the closest point of the trim (nearest sample, golden-section search
// along the pcurve), inside = false.
//
// Tessellate: a uniform (u, v) grid whose cell size comes from the largest normal curvature and
// the largest speeds |Su|, |Sv| (calibrated on a coarse grid for fine levels), each cell split
// along its shorter diagonal; the chord error is measured at 7 points per triangle by exact
// projection, and the grid refined or coarsened until it is at most the request (and not below 60 %
// of it). On trimmed faces, grid vertices next to the trim are moved onto it.
#include "nurbs/face_surface.h"

#include <BRepBndLib.hxx>
#include <BRepTools.hxx>
#include <BRepTools_WireExplorer.hxx>
#include <BRep_Tool.hxx>
#include <BSplCLib.hxx>
#include <BSplSLib_Cache.hxx>
#include <Bnd_Box.hxx>
#include <Geom2d_Curve.hxx>
#include <Geom2d_Line.hxx>
#include <Geom2d_TrimmedCurve.hxx>
#include <Geom_BSplineSurface.hxx>
#include <Geom_BezierSurface.hxx>
#include <Geom_ElementarySurface.hxx>
#include <Geom_RectangularTrimmedSurface.hxx>
#include <Geom_Surface.hxx>
#include <Standard_Failure.hxx>
#include <TColgp_Array2OfPnt.hxx>
#include <TopExp_Explorer.hxx>
#include <TopoDS.hxx>
#include <TopoDS_Edge.hxx>
#include <TopoDS_Face.hxx>
#include <TopoDS_Wire.hxx>
#include <algorithm>
#include <atomic>
#include <cmath>
#include <gp_Pnt.hxx>
#include <math_Matrix.hxx>
#include <gp_Pnt2d.hxx>
#include <gp_Vec.hxx>
#include <limits>
#include <mutex>
#include <thread>

#include "core/errors.h"
#include "core/log.h"
#include "core/neighbor_index.h"
#include "core/parallel.h"
#include "core/timer.h"

namespace lensqc::nurbs::internal {
namespace {

constexpr int kSeedGrid = 64;           // samples per parameter direction for Project's seeds
constexpr int kBoundarySamples = 4096;  // samples per trimming edge (classification, boundary foot)
constexpr int kMaxNewton = 50;
constexpr double kTangentialTolMm = 1e-11;  // orthogonality: tangential residual below this

struct Derivs {
  Vec3 p, du, dv, duu, duv, dvv;
};

Vec3 ToVec(const gp_XYZ& v) { return Vec3(v.X(), v.Y(), v.Z()); }

// One sampled point of a trimming edge's pcurve.
struct BoundarySample {
  int edge = 0;
  double t = 0;
  Vec2 uv;
  Vec3 p;
};

struct TrimEdge {
  Handle(Geom2d_Curve) pcurve;
  double t0 = 0, t1 = 0;
};

// Foot points of many queries in parallel: at most 8 threads, one per 2048 items, in fixed chunks
// (results per index, or per chunk, do not depend on the thread count).
ParallelOptions Chunked(size_t chunk) {
  const size_t threads = std::min<size_t>(8, std::max(1u, std::thread::hardware_concurrency()));
  return {.max_threads = threads, .min_items_per_thread = 2048, .chunk = chunk};
}

// The distinct knots of one direction and the span of a parameter among them: the span k with
// breaks[k] <= t < breaks[k + 1], the first or last one beyond the knots (what a binary search
// for the first break above t gives). A table over equal cells of the knot range gives each cell's
// first span, so that a lookup steps past at most the few breaks within one cell: the binary
// search's unpredictable branches cost more than a foot point's Newton step evaluates.
class KnotBreaks {
 public:
  explicit KnotBreaks(const TColStd_Array1OfReal& knots) {
    for (int i = knots.Lower(); i <= knots.Upper(); ++i) breaks_.push_back(knots(i));
    const size_t spans = breaks_.size() - 1;
    const double range = breaks_.back() - breaks_.front();
    cells_.resize(4 * spans);
    inverse_cell_ = range > 0 ? static_cast<double>(cells_.size()) / range : 0.0;
    size_t k = 0;
    for (size_t c = 0; c < cells_.size(); ++c) {
      const double start = breaks_.front() + static_cast<double>(c) / inverse_cell_;
      while (k + 1 < spans && breaks_[k + 1] <= start) ++k;
      cells_[c] = static_cast<uint32_t>(k);
    }
  }
  size_t Spans() const { return breaks_.size() - 1; }
  double operator[](size_t i) const { return breaks_[i]; }
  const std::vector<double>& Breaks() const { return breaks_; }

  size_t SpanOf(double t) const {
    const double f = (t - breaks_.front()) * inverse_cell_;
    const size_t last_cell = cells_.size() - 1;
    const size_t c = f >= 1.0 ? std::min(last_cell, static_cast<size_t>(std::min(f, 1e18))) : 0;
    size_t k = cells_[c];
    while (k + 1 < Spans() && breaks_[k + 1] <= t) ++k;  // t within the cell, past its first span
    while (k > 0 && breaks_[k] > t) --k;                 // the cell's start rounded above t
    return k;
  }

 private:
  std::vector<double> breaks_;
  std::vector<uint32_t> cells_;  // each cell's first span
  double inverse_cell_ = 0;      // cells per unit of the parameter
};

// A non-periodic B-spline surface evaluated through OCCT's per-span polynomial caches
// (BSplSLib_Cache, what GeomAdaptor_Surface keeps for one span at a time), one per knot span,
// built on first use and kept. Geom_BSplineSurface::D2 locates the span and runs de Boor's
// algorithm on every call; a foot point's Newton steps, the exact fits and the power maps call it
// tens of thousands of times a lens, mostly in a few spans each. A built cache is never changed;
// it is published with a compare-and-swap, so any thread may build one (a thread that loses the
// race deletes its copy) and every const method stays thread-safe.
class SpanCaches {
 public:
  explicit SpanCaches(const Handle(Geom_BSplineSurface)& surface)
      : surface_(surface), u_breaks_(surface->UKnots()), v_breaks_(surface->VKnots()) {
    count_ = u_breaks_.Spans() * v_breaks_.Spans();
    caches_ = std::make_unique<std::atomic<BSplSLib_Cache*>[]>(count_);
    for (size_t k = 0; k < count_; ++k) caches_[k].store(nullptr, std::memory_order_relaxed);
  }
  SpanCaches(const SpanCaches&) = delete;
  SpanCaches& operator=(const SpanCaches&) = delete;
  ~SpanCaches() {
    for (size_t k = 0; k < count_; ++k) delete caches_[k].load(std::memory_order_relaxed);
  }

  // The cache of the span holding uv (the first or last span beyond the knots, as OCCT does).
  const BSplSLib_Cache& At(const Vec2& uv) const {
    const size_t i = u_breaks_.SpanOf(uv.x()), j = v_breaks_.SpanOf(uv.y());
    std::atomic<BSplSLib_Cache*>& slot = caches_[i * v_breaks_.Spans() + j];
    if (BSplSLib_Cache* built = slot.load(std::memory_order_acquire)) return *built;
    auto* cache = new BSplSLib_Cache(surface_->UDegree(), Standard_False, surface_->UKnotSequence(),
                                     surface_->VDegree(), Standard_False, surface_->VKnotSequence(),
                                     surface_->Weights());
    cache->BuildCache(0.5 * (u_breaks_[i] + u_breaks_[i + 1]),
                      0.5 * (v_breaks_[j] + v_breaks_[j + 1]), surface_->UKnotSequence(), surface_->VKnotSequence(), surface_->Poles(),
                      surface_->Weights());
    BSplSLib_Cache* expected = nullptr;
    if (slot.compare_exchange_strong(expected, cache, std::memory_order_acq_rel)) return *cache;
    delete cache;
    return *expected;
  }

 private:
  Handle(Geom_BSplineSurface) surface_;
  KnotBreaks u_breaks_, v_breaks_;  // the distinct knots
  size_t count_ = 0;  // spans
  std::unique_ptr<std::atomic<BSplSLib_Cache*>[]> caches_;
};

// A non-rational, non-periodic B-spline surface as one polynomial per knot span: its Taylor
// coefficients at the span's centre in the span's scaled parameters (s, t in [-1, 1] over the
// span), from the derivatives of its basis functions there (BSplCLib::EvalBsplineBasis) and its
// poles, built on first use and kept, published as SpanCaches publishes its caches. What
// BSplSLib_Cache holds too, evaluated here by Horner's rule for the point and its first and second
// derivatives at once: the foot points' Newton steps spend most of their time in this evaluation,
// and OCCT's general one (any dimension, any order, rational or not) takes about twice as long.
class SpanPolynomials {
 public:
  static constexpr int kMaxDegree = 25;  // Geom_BSplineSurface::MaxDegree()

  explicit SpanPolynomials(const Handle(Geom_BSplineSurface)& surface)
      : surface_(surface), p_(surface->UDegree()), q_(surface->VDegree()),
        u_breaks_(surface->UKnots()), v_breaks_(surface->VKnots()) {
    count_ = u_breaks_.Spans() * v_breaks_.Spans();
    spans_ = std::make_unique<std::atomic<const Span*>[]>(count_);
    for (size_t k = 0; k < count_; ++k) spans_[k].store(nullptr, std::memory_order_relaxed);
    u_bases_ = Bases(p_, surface->UKnotSequence(), u_breaks_.Breaks());
    v_bases_ = Bases(q_, surface->VKnotSequence(), v_breaks_.Breaks());
  }
  SpanPolynomials(const SpanPolynomials&) = delete;
  SpanPolynomials& operator=(const SpanPolynomials&) = delete;
  ~SpanPolynomials() {
    for (size_t k = 0; k < count_; ++k) delete spans_[k].load(std::memory_order_relaxed);
  }

  static bool Serves(const Handle(Geom_BSplineSurface)& s) {
    return !s->IsUPeriodic() && !s->IsVPeriodic() && !s->IsURational() && !s->IsVRational() &&
           s->UDegree() <= kMaxDegree && s->VDegree() <= kMaxDegree &&
           s->FirstUKnotIndex() == 1 && s->LastUKnotIndex() == s->NbUKnots() &&
           s->FirstVKnotIndex() == 1 && s->LastVKnotIndex() == s->NbVKnots();  // clamped
  }

  Derivs D2(const Vec2& uv) const {
    const Span& span = At(uv);
    const double s = (uv.x() - span.centre.x()) * span.inverse_half.x();
    const double t = (uv.y() - span.centre.y()) * span.inverse_half.y();
    // Each row j (a power of t): its polynomial in s and the first two s-derivatives.
    Vec3 a[kMaxDegree + 1], a1[kMaxDegree + 1], a2[kMaxDegree + 1];
    const Vec3* c = span.coefficients.data();  // c[j * (p + 1) + i]: the s^i t^j coefficient
    for (int j = 0; j <= q_; ++j) {
      const Vec3* row = c + j * (p_ + 1);
      Vec3 v = row[p_], d1 = Vec3::Zero(), d2 = Vec3::Zero();
      for (int i = p_ - 1; i >= 0; --i) {
        d2 = d2 * s + d1;
        d1 = d1 * s + v;
        v = v * s + row[i];
      }
      a[j] = v, a1[j] = d1, a2[j] = 2.0 * d2;
    }
    // The rows' sums over t: the value with two t-derivatives, the s-derivative with one.
    Vec3 pv = a[q_], pt = Vec3::Zero(), ptt = Vec3::Zero();
    Vec3 ps = a1[q_], pst = Vec3::Zero(), pss = a2[q_];
    for (int j = q_ - 1; j >= 0; --j) {
      ptt = ptt * t + pt;
      pt = pt * t + pv;
      pv = pv * t + a[j];
      pst = pst * t + ps;
      ps = ps * t + a1[j];
      pss = pss * t + a2[j];
    }
    const double hu = span.inverse_half.x(), hv = span.inverse_half.y();
    return {pv, ps * hu, pt * hv, pss * (hu * hu), pst * (hu * hv), 2.0 * ptt * (hv * hv)};
  }

  const KnotBreaks& UBreaks() const { return u_breaks_; }
  const KnotBreaks& VBreaks() const { return v_breaks_; }

  Vec3 D0(const Vec2& uv) const {
    const Span& span = At(uv);
    const double s = (uv.x() - span.centre.x()) * span.inverse_half.x();
    const double t = (uv.y() - span.centre.y()) * span.inverse_half.y();
    const Vec3* c = span.coefficients.data();
    Vec3 out = Vec3::Zero();
    for (int j = q_; j >= 0; --j) {
      const Vec3* row = c + j * (p_ + 1);
      Vec3 v = row[p_];
      for (int i = p_ - 1; i >= 0; --i) v = v * s + row[i];
      out = out * t + v;
    }
    return out;
  }

 private:
  struct Span {
    Vec2 centre, inverse_half;     // the span's centre and 1 / its half-lengths
    std::vector<Vec3> coefficients;  // (p + 1) (q + 1), row j (t^j) after row j - 1
  };

  // One direction's basis at each span's centre (the Taylor rows, see At), the same for every
  // span of a row or column of spans: computed once, not once a span.
  struct Basis {
    int first = 0;                 // the first non-zero function's pole index
    std::vector<double> scaled;    // (degree + 1)^2: [d * (degree + 1) + k] = N_k^(d) h^d / d!
  };
  static std::vector<Basis> Bases(int degree, const TColStd_Array1OfReal& knots,
                                  const std::vector<double>& breaks) {
    std::vector<Basis> out(breaks.size() - 1);
    math_Matrix n(1, degree + 1, 1, degree + 1);
    for (size_t i = 0; i + 1 < breaks.size(); ++i) {
      const double centre = 0.5 * (breaks[i] + breaks[i + 1]), half = 0.5 * (breaks[i + 1] - breaks[i]);
      if (BSplCLib::EvalBsplineBasis(degree, degree + 1, knots, centre, out[i].first, n) != 0)
        throw InvalidInputError("B-spline surface: the basis of a knot span cannot be evaluated");
      out[i].scaled.resize(static_cast<size_t>((degree + 1) * (degree + 1)));
      double scale = 1;  // h^d / d!
      for (int d = 0; d <= degree; ++d) {
        if (d > 0) scale *= half / d;
        for (int k = 0; k <= degree; ++k)
          out[i].scaled[static_cast<size_t>(d * (degree + 1) + k)] = n(d + 1, k + 1) * scale;
      }
    }
    return out;
  }

  const Span& At(const Vec2& uv) const {
    const size_t i = u_breaks_.SpanOf(uv.x()), j = v_breaks_.SpanOf(uv.y());
    std::atomic<const Span*>& slot = spans_[i * v_breaks_.Spans() + j];
    if (const Span* built = slot.load(std::memory_order_acquire)) return *built;
    auto span = std::make_unique<Span>();
    const Vec2 lo(u_breaks_[i], v_breaks_[j]), hi(u_breaks_[i + 1], v_breaks_[j + 1]);
    span->centre = 0.5 * (lo + hi);
    span->inverse_half = (0.5 * (hi - lo)).cwiseInverse();
    // The non-zero basis functions of the span and their derivatives at its centre give the
    // Taylor coefficients of S = sum P_kl N_k(u) M_l(v): c_ij = sum_kl P_kl N_k^(i) hu^i / i!
    // M_l^(j) hv^j / j!, summed over k first (row l of poles into powers of s), then over l.
    const Basis& bu = u_bases_[i];
    const Basis& bv = v_bases_[j];
    const int nu = p_ + 1, nv = q_ + 1;
    const TColgp_Array2OfPnt& poles = surface_->Poles();
    Vec3 rows[(kMaxDegree + 1) * (kMaxDegree + 1)];  // [l * nu + i]: sum_k P_kl N_k^(i) ...
    for (int l = 0; l < nv; ++l)
      for (int ii = 0; ii < nu; ++ii) {
        Vec3 sum = Vec3::Zero();
        for (int k = 0; k < nu; ++k)
          sum += bu.scaled[static_cast<size_t>(ii * nu + k)] *
                 ToVec(poles(bu.first + k, bv.first + l).XYZ());
        rows[l * nu + ii] = sum;
      }
    span->coefficients.resize(static_cast<size_t>(nu * nv));  // every entry set below
    for (int jj = 0; jj < nv; ++jj)
      for (int ii = 0; ii < nu; ++ii) {
        Vec3 sum = Vec3::Zero();
        for (int l = 0; l < nv; ++l) sum += bv.scaled[static_cast<size_t>(jj * nv + l)] * rows[l * nu + ii];
        span->coefficients[static_cast<size_t>(jj * nu + ii)] = sum;
      }
    const Span* expected = nullptr;
    if (slot.compare_exchange_strong(expected, span.get(), std::memory_order_acq_rel))
      return *span.release();
    return *expected;
  }

  Handle(Geom_BSplineSurface) surface_;
  int p_ = 0, q_ = 0;  // degrees in u and v
  KnotBreaks u_breaks_, v_breaks_;  // the distinct knots
  size_t count_ = 0;                         // spans
  std::vector<Basis> u_bases_, v_bases_;     // by span column and row
  std::unique_ptr<std::atomic<const Span*>[]> spans_;
};

class FaceSurface final : public ExactSurface {
 public:
  FaceSurface(const TopoDS_Face& face, const std::string& description, const Aabb* known_bounds);
  // The kd-tree refers to seed_points_: the object stays where it was built.
  FaceSurface(const FaceSurface&) = delete;
  FaceSurface& operator=(const FaceSurface&) = delete;

  std::string Describe() const override { return describe_; }
  UvBox Domain() const override { return domain_; }
  bool Contains(const Vec2& uv) const override;
  Aabb Bounds() const override { return bounds_; }
  SurfacePoint Evaluate(const Vec2& uv) const override;
  SurfaceCurvature Curvature(const Vec2& uv) const override;
  FootPoint Project(const Vec3& query, const Vec2* seed = nullptr) const override;
  Tessellation Tessellate(double chord_mm) const override;
  std::vector<FootPoint> ProjectAll(const std::vector<Vec3>& queries) const override;

  const TopoDS_Face& face() const { return face_; }
  bool natural() const { return natural_; }
  std::optional<FaceIntegrals> NaturalSplineIntegrals() const;

 private:
  Derivs D2(const Vec2& uv) const;
  Vec3 D0(const Vec2& uv) const;
  Aabb SearchBounds() const;  // once the domain, the trim and its samples are known
  // At a singular point (a pole) the normal and curvature come from a point nudged 1e-7 of the
  // box towards its centre.
  Vec3 OrientedNormal(const Derivs& d, const Vec2& uv) const;
  Vec2 Nudged(const Vec2& uv) const;
  Vec2 NearestSeed(const Vec3& q) const;
  FootPoint NewtonFoot(const Vec3& q, Vec2 uv) const;
  FootPoint BoundaryFoot(const Vec3& q) const;
  Vec2 EdgeUv(int edge, double t) const;
  // Into the parameter box: clamped, or wrapped in a direction where the face closes on itself.
  Vec2 Confine(const Vec2& uv) const;
  bool PolygonContains(const Vec2& uv) const;
  // A uv grid of nu x nv cells, triangles kept where the trim contains all three corners; the
  // vertices' (u, v) go to *vertex_uv.
  Mesh GridMesh(int nu, int nv, std::vector<Vec2>* vertex_uv) const;
  double MeasureChord(const Mesh& mesh, const std::vector<Vec2>& uvs, double kappa) const;

  TopoDS_Face face_;
  Handle(Geom_Surface) surface_;
  // Offset, revolved and extruded surfaces evaluate through OCCT adaptors that cache spans, so
  // they are evaluated one thread at a time; B-spline, Bezier and elementary surfaces need no lock.
  std::unique_ptr<std::mutex> eval_mutex_;
  std::unique_ptr<SpanPolynomials> polynomials_;  // a non-rational one's (SpanPolynomials::Serves)
  std::unique_ptr<SpanCaches> spans_;  // another non-periodic B-spline surface's evaluation
  UvBox domain_;
  double sign_ = 1.0;
  bool natural_ = true;
  bool wrap_[2] = {false, false};  // periodic direction spanned fully by the face
  // Whether each side of the box (coordinate, min/max) is a real edge of an untrimmed face: not a
  // seam of a wrapped direction, not a pole where the side collapses to a point.
  bool edge_side_[2][2] = {{true, true}, {true, true}};
  std::string describe_;
  Aabb bounds_;
  // Seeds for Project.
  std::vector<Vec3> seed_points_;
  std::vector<Vec2> seed_uv_;
  std::unique_ptr<NeighborIndex> seed_tree_;
  // Trimming boundary (only for non-natural faces).
  std::vector<TrimEdge> edges_;
  std::vector<BoundarySample> boundary_;
  std::vector<std::pair<Vec2, Vec2>> segments_;      // uv polygon of all wires
  std::vector<std::vector<uint32_t>> segment_rows_;  // segments overlapping each v band
  double row_height_ = 1;
};

// Whether every edge of `face` has a straight pcurve lying on a side of the parameter box `box`
// (to `tol`): then the face is the whole box, untrimmed, as sampling its edges would find.
bool BoundedByBoxSides(const TopoDS_Face& face, const UvBox& box, double tol) {
  const auto on_box_side = [&](const Handle(Geom2d_Curve)& curve) {
    Handle(Geom2d_Curve) c = curve;
    while (auto t = Handle(Geom2d_TrimmedCurve)::DownCast(c)) c = t->BasisCurve();
    const auto line = Handle(Geom2d_Line)::DownCast(c);
    if (line.IsNull()) return false;
    const gp_Pnt2d o = line->Location();
    const gp_Dir2d d = line->Direction();
    if (std::abs(d.Y()) == 0.0)  // along u: on the bottom or top side
      return std::abs(o.Y() - box.min.y()) < tol || std::abs(o.Y() - box.max.y()) < tol;
    if (std::abs(d.X()) == 0.0)  // along v: on the left or right side
      return std::abs(o.X() - box.min.x()) < tol || std::abs(o.X() - box.max.x()) < tol;
    return false;
  };
  for (TopExp_Explorer edges(face, TopAbs_EDGE); edges.More(); edges.Next()) {
    double t0, t1;
    const Handle(Geom2d_Curve) pcurve =
        BRep_Tool::CurveOnSurface(TopoDS::Edge(edges.Current()), face, t0, t1);
    if (pcurve.IsNull() || !on_box_side(pcurve)) return false;
  }
  return true;
}

// OCCT's optimal box of the face (its optimiser finds the extremes), widened by samples.
Aabb FaceSurface::SearchBounds() const {
  Aabb bounds;
  Bnd_Box box;
  BRepBndLib::AddOptimal(face_, box, false, false);
  if (!box.IsVoid()) {
    double x0, y0, z0, x1, y1, z1;
    box.Get(x0, y0, z0, x1, y1, z1);
    bounds.Extend(Vec3(x0, y0, z0));
    bounds.Extend(Vec3(x1, y1, z1));
  }
  constexpr int kBoundsGrid = 129;
  const Vec2 size = domain_.max - domain_.min;
  for (int j = 0; j < kBoundsGrid; ++j)
    for (int i = 0; i < kBoundsGrid; ++i) {
      const Vec2 uv =
          domain_.min + Vec2(size.x() * i / (kBoundsGrid - 1), size.y() * j / (kBoundsGrid - 1));
      if (Contains(uv)) bounds.Extend(D0(uv));
    }
  for (const BoundarySample& s : boundary_) bounds.Extend(s.p);
  return bounds;
}

FaceSurface::FaceSurface(const TopoDS_Face& face, const std::string& description,
                         const Aabb* known_bounds)
    : face_(face) {
  surface_ = BRep_Tool::Surface(face_);  // location applied
  if (surface_.IsNull()) throw InvalidInputError(description + ": face has no surface");
  while (auto trimmed = Handle(Geom_RectangularTrimmedSurface)::DownCast(surface_))
    surface_ = trimmed->BasisSurface();  // same evaluation inside the face
  if (!surface_->IsKind(STANDARD_TYPE(Geom_BSplineSurface)) &&
      !surface_->IsKind(STANDARD_TYPE(Geom_BezierSurface)) &&
      !surface_->IsKind(STANDARD_TYPE(Geom_ElementarySurface)))
    eval_mutex_ = std::make_unique<std::mutex>();
  if (auto bs = Handle(Geom_BSplineSurface)::DownCast(surface_); !bs.IsNull()) {
    if (SpanPolynomials::Serves(bs))
      polynomials_ = std::make_unique<SpanPolynomials>(bs);
    else if (!bs->IsUPeriodic() && !bs->IsVPeriodic())
      spans_ = std::make_unique<SpanCaches>(bs);
  }
  double u0, u1, v0, v1;
  BRepTools::UVBounds(face_, u0, u1, v0, v1);
  domain_.min = Vec2(u0, v0);
  domain_.max = Vec2(u1, v1);
  if (!(u1 > u0) || !(v1 > v0) || !std::isfinite(u0 + u1 + v0 + v1))
    throw InvalidInputError(
        Str(description, ": degenerate parameter box [", u0, ", ", u1, "] x [", v0, ", ", v1, "]"));

  wrap_[0] = surface_->IsUPeriodic() && u1 - u0 >= surface_->UPeriod() * (1 - 1e-12);
  wrap_[1] = surface_->IsVPeriodic() && v1 - v0 >= surface_->VPeriod() * (1 - 1e-12);
  for (int i = 0; i < 2; ++i)
    for (int side = 0; side < 2; ++side) {
      const double fixed = side == 0 ? domain_.min[i] : domain_.max[i];
      double spread = 0;
      const Vec3 first = D0(i == 0 ? Vec2(fixed, v0) : Vec2(u0, fixed));
      for (double f : {0.5, 1.0}) {
        const Vec2 uv = i == 0 ? Vec2(fixed, v0 + f * (v1 - v0)) : Vec2(u0 + f * (u1 - u0), fixed);
        spread = std::max(spread, (D0(uv) - first).norm());
      }
      edge_side_[i][side] = !wrap_[i] && spread > 1e-9;
    }
  // Orientation sign, see the file comment. Where the centre's normal is nearly horizontal (a
  // whole sphere, a cylinder), the highest of a grid of samples decides instead: whatever the face,
  // its top is seen from +z.
  sign_ = face_.Orientation() == TopAbs_REVERSED ? -1.0 : 1.0;
  {
    const Vec2 box = domain_.max - domain_.min;
    Derivs c = D2(domain_.Center());
    const double nz_centre = c.du.cross(c.dv).normalized().z();
    if (!(std::abs(nz_centre) >= 0.5)) {
      for (int j = 0; j <= 32; ++j)
        for (int i = 0; i <= 32; ++i) {
          const Derivs s = D2(domain_.min + Vec2(box.x() * i / 32, box.y() * j / 32));
          if (s.p.z() > c.p.z() && s.du.cross(s.dv).squaredNorm() > 0) c = s;
        }
    }
    if (sign_ * c.du.cross(c.dv).z() < 0) sign_ = -sign_;  // (sign_ is final from here on)
  }

  // Trimming edges: sample their pcurves wire by wire, in the wire's order, so that each wire's
  // polygon closes (consecutive pcurves meet only within tolerance; a gap would let the ray test
  // slip through). The face is natural if all samples lie on the box.
  const Vec2 size = domain_.max - domain_.min;
  const double box_tol = 1e-9 * std::max(size.x(), size.y());
  // A face bounded by straight pcurves along the box's sides alone is natural without sampling
  // its edges (16 000 pcurve and surface evaluations, 9 ms of a warm tactile check, that would
  // only be thrown away).
  const bool box_sides_only = BoundedByBoxSides(face_, domain_, box_tol);
  for (TopExp_Explorer wires(face_, TopAbs_WIRE); wires.More() && !box_sides_only; wires.Next()) {
    std::vector<Vec2> loop;
    for (BRepTools_WireExplorer ex(TopoDS::Wire(wires.Current()), face_); ex.More(); ex.Next()) {
      const TopoDS_Edge& edge = ex.Current();
      TrimEdge te;
      te.pcurve = BRep_Tool::CurveOnSurface(edge, face_, te.t0, te.t1);
      if (te.pcurve.IsNull()) continue;
      const bool reversed = ex.Orientation() == TopAbs_REVERSED;
      edges_.push_back(te);
      const int e = static_cast<int>(edges_.size()) - 1;
      for (int i = 0; i <= kBoundarySamples; ++i) {
        const int k = reversed ? kBoundarySamples - i : i;
        BoundarySample s;
        s.edge = e;
        s.t = te.t0 + (te.t1 - te.t0) * k / kBoundarySamples;
        s.uv = EdgeUv(e, s.t);
        s.p = D0(s.uv);
        const bool on_box = std::abs(s.uv.x() - u0) < box_tol ||
                            std::abs(s.uv.x() - u1) < box_tol ||
                            std::abs(s.uv.y() - v0) < box_tol || std::abs(s.uv.y() - v1) < box_tol;
        if (!on_box) natural_ = false;
        loop.push_back(s.uv);
        boundary_.push_back(s);
      }
    }
    for (size_t i = 0; i < loop.size(); ++i)
      segments_.emplace_back(loop[i], loop[(i + 1) % loop.size()]);
  }
  if (natural_) {
    boundary_.clear();
    segments_.clear();
    edges_.clear();
  } else {
    const int rows = 1024;
    row_height_ = size.y() / rows;
    segment_rows_.assign(rows, {});
    for (uint32_t i = 0; i < segments_.size(); ++i) {
      const auto& [a, b] = segments_[i];
      const int r0 = std::clamp(
          static_cast<int>(std::floor((std::min(a.y(), b.y()) - v0) / row_height_)), 0, rows - 1);
      const int r1 = std::clamp(
          static_cast<int>(std::floor((std::max(a.y(), b.y()) - v0) / row_height_)), 0, rows - 1);
      for (int r = r0; r <= r1; ++r) segment_rows_[r].push_back(i);
    }
  }

  // Seed samples and bounds.
  seed_points_.reserve(kSeedGrid * kSeedGrid);
  for (int j = 0; j < kSeedGrid; ++j)
    for (int i = 0; i < kSeedGrid; ++i) {
      const Vec2 uv =
          domain_.min + Vec2(size.x() * i / (kSeedGrid - 1), size.y() * j / (kSeedGrid - 1));
      seed_uv_.push_back(uv);
      seed_points_.push_back(D0(uv));
    }
  seed_tree_ = std::make_unique<NeighborIndex>(seed_points_);
  bounds_ = known_bounds ? *known_bounds : SearchBounds();
  std::string kind = surface_->DynamicType()->Name();
  if (auto bs = Handle(Geom_BSplineSurface)::DownCast(surface_); !bs.IsNull())
    kind = Str("B-spline ", bs->NbUPoles(), "x", bs->NbVPoles(), " poles, degree ", bs->UDegree(),
               "x", bs->VDegree(), bs->IsURational() || bs->IsVRational() ? ", rational" : "", ", ",
               bs->NbUKnots() - 1, "x", bs->NbVKnots() - 1, " spans");
  describe_ = Str(kind, natural_ ? ", untrimmed" : ", trimmed", ", ", description);
}

Derivs FaceSurface::D2(const Vec2& uv) const {
  if (polynomials_) return polynomials_->D2(uv);
  gp_Pnt p;
  gp_Vec du, dv, duu, dvv, duv;
  if (spans_) {
    spans_->At(uv).D2(uv.x(), uv.y(), p, du, dv, duu, dvv, duv);
  } else if (eval_mutex_) {
    std::lock_guard<std::mutex> lock(*eval_mutex_);
    surface_->D2(uv.x(), uv.y(), p, du, dv, duu, dvv, duv);
  } else {
    surface_->D2(uv.x(), uv.y(), p, du, dv, duu, dvv, duv);
  }
  return {ToVec(p.XYZ()),   ToVec(du.XYZ()),  ToVec(dv.XYZ()),
          ToVec(duu.XYZ()), ToVec(duv.XYZ()), ToVec(dvv.XYZ())};
}

Vec3 FaceSurface::D0(const Vec2& uv) const {
  if (polynomials_) return polynomials_->D0(uv);
  gp_Pnt p;
  if (spans_) {
    spans_->At(uv).D0(uv.x(), uv.y(), p);
  } else if (eval_mutex_) {
    std::lock_guard<std::mutex> lock(*eval_mutex_);
    surface_->D0(uv.x(), uv.y(), p);
  } else {
    surface_->D0(uv.x(), uv.y(), p);
  }
  return ToVec(p.XYZ());
}

Vec2 FaceSurface::Nudged(const Vec2& uv) const {
  return uv + 1e-7 * (domain_.Center() - uv).cwiseSign().cwiseProduct(domain_.max - domain_.min);
}

Vec3 FaceSurface::OrientedNormal(const Derivs& d, const Vec2& uv) const {
  Vec3 n = d.du.cross(d.dv);
  if (n.squaredNorm() == 0) {
    const Derivs e = D2(Nudged(uv));
    n = e.du.cross(e.dv);
  }
  const double len = n.norm();
  return len > 0 ? Vec3(sign_ * n / len) : Vec3::UnitZ();
}

Vec2 FaceSurface::Confine(const Vec2& uv) const {
  Vec2 out = domain_.Clamp(uv);
  for (int i = 0; i < 2; ++i) {
    if (!wrap_[i] || !std::isfinite(uv[i])) continue;
    const double lo = domain_.min[i], period = domain_.max[i] - domain_.min[i];
    out[i] = lo + std::fmod(std::fmod(uv[i] - lo, period) + period, period);
  }
  return out;
}

Vec2 FaceSurface::EdgeUv(int edge, double t) const {
  const gp_Pnt2d p = edges_[edge].pcurve->Value(t);
  return Vec2(p.X(), p.Y());
}

bool FaceSurface::PolygonContains(const Vec2& point) const {
  // A point on the box's edge of a trimmed face sits on a seam or a pole, whose pcurves run along
  // the box: classify a point nudged inwards instead, so that the ray test is not ambiguous.
  const Vec2 size = domain_.max - domain_.min;
  Vec2 uv = point;
  for (int i = 0; i < 2; ++i) {
    const double tol = 1e-9 * size[i];
    if (uv[i] <= domain_.min[i] + tol) uv[i] = domain_.min[i] + 2 * tol;
    if (uv[i] >= domain_.max[i] - tol) uv[i] = domain_.max[i] - 2 * tol;
  }
  // Even-odd rule of a ray towards +u over the sampled pcurves of all wires.
  const int row = std::clamp(static_cast<int>(std::floor((uv.y() - domain_.min.y()) / row_height_)),
                             0, static_cast<int>(segment_rows_.size()) - 1);
  bool inside = false;
  for (uint32_t i : segment_rows_[row]) {
    const auto& [a, b] = segments_[i];
    if ((a.y() > uv.y()) == (b.y() > uv.y())) continue;
    const double u = a.x() + (uv.y() - a.y()) * (b.x() - a.x()) / (b.y() - a.y());
    if (u > uv.x()) inside = !inside;
  }
  return inside;
}

bool FaceSurface::Contains(const Vec2& uv) const {
  if (!domain_.Contains(uv)) return false;
  return natural_ || PolygonContains(uv);
}

SurfacePoint FaceSurface::Evaluate(const Vec2& uv) const {
  const Derivs d = D2(uv);
  SurfacePoint sp;
  sp.uv = uv;
  sp.position = d.p;
  sp.normal = OrientedNormal(d, uv);
  sp.du = d.du;
  sp.dv = d.dv;
  sp.duu = d.duu;
  sp.duv = d.duv;
  sp.dvv = d.dvv;
  return sp;
}

SurfaceCurvature FaceSurface::Curvature(const Vec2& uv) const {
  Derivs d = D2(uv);
  if (d.du.cross(d.dv).squaredNorm() <=
      1e-24 * std::pow(d.du.squaredNorm() + d.dv.squaredNorm(), 2))
    d = D2(Nudged(uv));  // singular parametrisation at a pole
  const Vec3 n = OrientedNormal(d, uv);
  const double E = d.du.dot(d.du), F = d.du.dot(d.dv), G = d.dv.dot(d.dv);
  const double L = -d.duu.dot(n), M = -d.duv.dot(n), N = -d.dvv.dot(n);
  const double det = E * G - F * F;
  SurfaceCurvature c;
  if (!(det > 0)) return c;  // singular point: report zero curvature
  c.mean = (E * N - 2 * F * M + G * L) / (2 * det);
  c.gaussian = (L * N - M * M) / det;
  const double disc = std::sqrt(std::max(0.0, c.mean * c.mean - c.gaussian));
  c.k1 = c.mean + disc;
  c.k2 = c.mean - disc;
  c.umbilic = c.k1 - c.k2 < 1e-12;
  // Principal directions: (II - k I) (a, b) = 0; take the better conditioned row.
  auto direction = [&](double k) {
    const double r00 = L - k * E, r01 = M - k * F, r11 = N - k * G;
    Vec2 ab = std::hypot(r00, r01) >= std::hypot(r01, r11) ? Vec2(-r01, r00) : Vec2(r11, -r01);
    Vec3 t = ab.x() * d.du + ab.y() * d.dv;
    const double len = t.norm();
    return len > 0 ? Vec3(t / len) : Vec3(d.du.normalized());
  };
  if (c.umbilic) {
    c.dir1 = d.du.normalized();
    c.dir2 = n.cross(c.dir1).normalized();
  } else {
    c.dir1 = direction(c.k1);
    c.dir2 = n.cross(c.dir1).normalized();  // orthogonal by theory; this keeps it exactly so
    if (direction(c.k2).dot(c.dir2) < 0) c.dir2 = -c.dir2;
  }
  return c;
}

Vec2 FaceSurface::NearestSeed(const Vec3& q) const {
  return seed_uv_[seed_tree_->NearestOne(q)];
}

// Projected (box-constrained) Newton on f(u, v) = |S(u, v) - q|^2 / 2 with a backtracking step.
FootPoint FaceSurface::NewtonFoot(const Vec3& q, Vec2 uv) const {
  const Vec2 size = domain_.max - domain_.min;
  const Vec2 max_step = 0.25 * size;
  FootPoint fp;
  Derivs d = D2(uv);
  bool fixed[2] = {false, false};
  for (int it = 1; it <= kMaxNewton; ++it) {
    fp.iterations = it;
    const Vec3 r = d.p - q;
    const Vec2 g(d.du.dot(r), d.dv.dot(r));
    const double su = d.du.norm(), sv = d.dv.norm();
    // Coordinates on the box whose gradient pushes outwards stay there (KKT).
    fixed[0] = !wrap_[0] && ((uv.x() <= domain_.min.x() && g.x() > 0) ||
                             (uv.x() >= domain_.max.x() && g.x() < 0));
    fixed[1] = !wrap_[1] && ((uv.y() <= domain_.min.y() && g.y() > 0) ||
                             (uv.y() >= domain_.max.y() && g.y() < 0));
    const bool ortho = (fixed[0] || std::abs(g.x()) <= kTangentialTolMm * su) &&
                       (fixed[1] || std::abs(g.y()) <= kTangentialTolMm * sv);
    if (ortho) {
      fp.converged = true;
      break;
    }
    Eigen::Matrix2d H;
    H << d.du.dot(d.du) + d.duu.dot(r), d.du.dot(d.dv) + d.duv.dot(r), 0,
        d.dv.dot(d.dv) + d.dvv.dot(r);
    H(1, 0) = H(0, 1);
    if (!(H(0, 0) > 0 && H(1, 1) > 0 && H.determinant() > 0)) {  // not convex here: Gauss-Newton
      H << d.du.dot(d.du), d.du.dot(d.dv), d.du.dot(d.dv), d.dv.dot(d.dv);
    }
    // Newton step on the free coordinates; a free coordinate on the box that the step would push
    // outwards is fixed too, and the step solved again.
    const auto solve = [&]() -> Vec2 {
      if (fixed[0] && fixed[1]) return Vec2::Zero();
      if (fixed[0]) return Vec2(0, -g.y() / H(1, 1));
      if (fixed[1]) return Vec2(-g.x() / H(0, 0), 0);
      return -H.ldlt().solve(g);
    };
    Vec2 step = solve();
    for (int i = 0; i < 2; ++i) {
      if (fixed[i] || wrap_[i]) continue;
      if ((uv[i] <= domain_.min[i] && step[i] < 0) || (uv[i] >= domain_.max[i] && step[i] > 0)) {
        fixed[i] = true;
        step = solve();
      }
    }
    if (fixed[0] && fixed[1]) {  // a corner: gradient steps on coordinates that can move inwards
      for (int i = 0; i < 2; ++i) {
        const double gi = -g[i] / H(i, i);
        const bool inwards =
            (uv[i] <= domain_.min[i] && gi > 0) || (uv[i] >= domain_.max[i] && gi < 0);
        step[i] = inwards ? gi : 0.0;
      }
    }
    if (!step.allFinite())  // singular (a pole): a scaled gradient step instead
      step = -(g.array() / (H.diagonal().array().abs() + 1e-12)).matrix();
    if (!step.allFinite()) break;
    // Limit the step to a quarter of the box per coordinate.
    const double scale = std::min({1.0, max_step.x() / std::max(std::abs(step.x()), 1e-300),
                                   max_step.y() / std::max(std::abs(step.y()), 1e-300)});
    step *= scale;
    const double f0 = r.squaredNorm();
    Vec2 next = Confine(uv + step);
    Vec2 delta = domain_.Clamp(uv + step) - uv;  // the step taken, before wrapping
    for (int i = 0; i < 2; ++i)
      if (wrap_[i]) delta[i] = step[i];
    const double moved = (delta.x() * d.du + delta.y() * d.dv).norm();
    if (moved < 1e-14) {
      fp.converged = moved > 0;  // a tiny step: converged; none at all: stuck
      break;
    }
    // Large steps must decrease f; small ones are in Newton's quadratic range.
    if (moved > 1e-2) {
      for (int k = 0; k < 30 && (D0(next) - q).squaredNorm() > f0; ++k) {
        step *= 0.5;
        next = Confine(uv + step);
      }
    }
    uv = next;
    d = D2(uv);
  }
  fp.uv = uv;
  fp.position = d.p;
  fp.normal = OrientedNormal(d, uv);
  fp.signed_distance_mm = (q - d.p).dot(fp.normal);
  // On an edge of the box (to 1e-9 of its size; seams and poles are no edges) the foot point is a
  // boundary point: of an untrimmed face, the answer; of a trimmed face, a sign that the closest
  // point lies on the trim (Project then searches the trim).
  fp.inside = true;
  for (int i = 0; i < 2; ++i) {
    const double tol = 1e-9 * size[i];
    if ((edge_side_[i][0] && uv[i] <= domain_.min[i] + tol) ||
        (edge_side_[i][1] && uv[i] >= domain_.max[i] - tol))
      fp.inside = false;
  }
  return fp;
}

// Closest point of the trimming boundary: nearest sample, then a golden-section search along the
// pcurve between its neighbours.
FootPoint FaceSurface::BoundaryFoot(const Vec3& q) const {
  size_t best = 0;
  double best_d2 = std::numeric_limits<double>::infinity();
  for (size_t i = 0; i < boundary_.size(); ++i) {
    const double d2 = (boundary_[i].p - q).squaredNorm();
    if (d2 < best_d2) best_d2 = d2, best = i;
  }
  const BoundarySample& s = boundary_[best];
  const TrimEdge& te = edges_[s.edge];
  const double dt = (te.t1 - te.t0) / kBoundarySamples;
  double a = std::max(std::min(te.t0, te.t1), s.t - std::abs(dt));
  double b = std::min(std::max(te.t0, te.t1), s.t + std::abs(dt));
  auto cost = [&](double t) { return (D0(domain_.Clamp(EdgeUv(s.edge, t))) - q).squaredNorm(); };
  const double phi = 0.5 * (std::sqrt(5.0) - 1);
  double x1 = b - phi * (b - a), x2 = a + phi * (b - a);
  double f1 = cost(x1), f2 = cost(x2);
  int it = 0;
  for (; it < 200 && b - a > 1e-15 * std::max(1.0, std::abs(a)); ++it) {
    if (f1 < f2) {
      b = x2, x2 = x1, f2 = f1, x1 = b - phi * (b - a), f1 = cost(x1);
    } else {
      a = x1, x1 = x2, f1 = f2, x2 = a + phi * (b - a), f2 = cost(x2);
    }
  }
  const Vec2 uv = domain_.Clamp(EdgeUv(s.edge, 0.5 * (a + b)));
  const Derivs d = D2(uv);
  FootPoint fp;
  fp.uv = uv;
  fp.position = d.p;
  fp.normal = OrientedNormal(d, uv);
  fp.signed_distance_mm = (q - d.p).dot(fp.normal);
  fp.converged = true;
  fp.inside = false;
  fp.iterations = it;
  return fp;
}

FootPoint FaceSurface::Project(const Vec3& query, const Vec2* seed) const {
  const Vec2 start = seed && seed->allFinite() ? Confine(*seed) : NearestSeed(query);
  FootPoint fp = NewtonFoot(query, start);
  if (!fp.converged && seed) {  // a poor seed: start again from the sampled nearest point
    FootPoint retry = NewtonFoot(query, NearestSeed(query));
    retry.iterations += fp.iterations;
    fp = retry;
  }
  if (natural_ || (fp.inside && PolygonContains(fp.uv))) return fp;
  return BoundaryFoot(query);
}

std::vector<FootPoint> FaceSurface::ProjectAll(const std::vector<Vec3>& queries) const {
  std::vector<FootPoint> out(queries.size());
  ParallelFor(queries.size(), [&](size_t begin, size_t end) {
    for (size_t i = begin; i < end; ++i) out[i] = Project(queries[i]);
  }, Chunked(1024));
  return out;
}

Mesh FaceSurface::GridMesh(int nu, int nv, std::vector<Vec2>* vertex_uv) const {
  Mesh mesh;
  const Vec2 size = domain_.max - domain_.min;
  std::vector<Vec2> uvs;
  std::vector<char> in;
  for (int j = 0; j <= nv; ++j)
    for (int i = 0; i <= nu; ++i) {
      const Vec2 uv = domain_.min + Vec2(size.x() * i / nu, size.y() * j / nv);
      const Vec2 exact(i == nu ? domain_.max.x() : uv.x(), j == nv ? domain_.max.y() : uv.y());
      uvs.push_back(exact);
      in.push_back(Contains(exact) ? 1 : 0);
    }
  const auto id = [&](int i, int j) { return static_cast<uint32_t>(j * (nu + 1) + i); };
  // Trimmed faces: a grid vertex just outside the trim moves onto it (bisection towards its first
  // inside neighbour), so that the mesh reaches the trim instead of stopping a cell short.
  const std::vector<Vec2> grid_uv = uvs;
  if (!natural_) {
    ParallelFor(uvs.size(), [&](size_t b, size_t e) {
      for (size_t k = b; k < e; ++k) {
        if (in[k]) continue;
        const int i = static_cast<int>(k % (nu + 1)), j = static_cast<int>(k / (nu + 1));
        const int di[4] = {-1, 1, 0, 0}, dj[4] = {0, 0, -1, 1};
        for (int n = 0; n < 4; ++n) {
          const int ni = i + di[n], nj = j + dj[n];
          if (ni < 0 || nj < 0 || ni > nu || nj > nv || in[id(ni, nj)] != 1) continue;
          Vec2 lo = grid_uv[id(ni, nj)], hi = grid_uv[k];
          for (int it = 0; it < 40; ++it) {
            const Vec2 mid = 0.5 * (lo + hi);
            (Contains(mid) ? lo : hi) = mid;
          }
          uvs[k] = lo;
          in[k] = 2;
          break;
        }
      }
    }, Chunked(1024));
  }
  // Vertices: evaluate all (in parallel), then keep those used by a triangle.
  std::vector<Vec3> pos(uvs.size()), nor(uvs.size());
  ParallelFor(uvs.size(), [&](size_t b, size_t e) {
    for (size_t k = b; k < e; ++k) {
      const Derivs d = D2(uvs[k]);
      pos[k] = d.p;
      nor[k] = OrientedNormal(d, uvs[k]);
    }
  }, Chunked(4096));
  std::vector<std::array<uint32_t, 3>> tris;
  for (int j = 0; j < nv; ++j)
    for (int i = 0; i < nu; ++i) {
      const uint32_t a = id(i, j), b = id(i + 1, j), c = id(i + 1, j + 1), e = id(i, j + 1);
      // Split along the shorter diagonal: better shaped triangles, smaller chord error.
      std::array<std::array<uint32_t, 3>, 2> two;
      if ((pos[a] - pos[c]).squaredNorm() <= (pos[b] - pos[e]).squaredNorm())
        two = {{{a, b, c}, {a, c, e}}};
      else
        two = {{{a, b, e}, {b, c, e}}};
      for (auto t : two) {
        if (!in[t[0]] || !in[t[1]] || !in[t[2]]) continue;
        if (in[t[0]] != 1 && in[t[1]] != 1 && in[t[2]] != 1) continue;  // all outside the trim
        const auto uv_area = [&](const std::vector<Vec2>& q) {
          const Vec2 e1 = q[t[1]] - q[t[0]], e2 = q[t[2]] - q[t[0]];
          return e1.x() * e2.y() - e1.y() * e2.x();
        };
        // A snapped triangle that folded over or collapsed in (u, v) is dropped.
        if (uv_area(uvs) * uv_area(grid_uv) <= 1e-6 * uv_area(grid_uv) * uv_area(grid_uv)) continue;
        const Vec3 fn = (pos[t[1]] - pos[t[0]]).cross(pos[t[2]] - pos[t[0]]);
        if (fn.squaredNorm() == 0) continue;  // collapsed at a pole
        if (fn.dot(nor[t[0]] + nor[t[1]] + nor[t[2]]) < 0) std::swap(t[1], t[2]);
        tris.push_back(t);
      }
    }
  std::vector<uint32_t> remap(uvs.size(), UINT32_MAX);
  std::vector<Vec2>& kept_uv = *vertex_uv;
  kept_uv.clear();
  for (auto& t : tris)
    for (uint32_t& v : t) {
      if (remap[v] == UINT32_MAX) {
        remap[v] = static_cast<uint32_t>(mesh.vertices.size());
        mesh.vertices.push_back(pos[v]);
        mesh.normals.push_back(nor[v]);
        kept_uv.push_back(uvs[v]);
      }
      v = remap[v];
    }
  mesh.triangles = std::move(tris);
  return mesh;
}

// Largest distance to the surface over 7 barycentric points per triangle (centroid, edge midpoints,
// and the midpoints between centroid and corners). A point is measured along the surface's normal
// at its triangle's interpolated (u, v), one evaluation where a foot point's Newton iterations
// cost two to four: it lies a tangential offset a from that normal (the parametrisation's
// departure from linear over the cell, second order in the cell size), so the figure differs
// from the exact foot-point distance by at most about kappa a^2 / 2 (`kappa`: the surface's
// largest normal curvature, as the estimate's grid found it). Where twice that bound (a margin for
// a curvature the grid missed) exceeds 1 nm (near a pole, where cells are wedges) the point is
// projected exactly instead.
double FaceSurface::MeasureChord(const Mesh& mesh, const std::vector<Vec2>& uvs,
                                 double kappa) const {
  constexpr double kNormalErrorMm = 1e-6;
  static const double kBary[7][3] = {{1. / 3, 1. / 3, 1. / 3},
                                     {0.5, 0.5, 0},
                                     {0, 0.5, 0.5},
                                     {0.5, 0, 0.5},
                                     {2. / 3, 1. / 6, 1. / 6},
                                     {1. / 6, 2. / 3, 1. / 6},
                                     {1. / 6, 1. / 6, 2. / 3}};
  const size_t n = mesh.triangles.size();
  const size_t chunk = 2048;
  std::vector<double> chunk_max((n + chunk - 1) / chunk, 0.0);
  ParallelFor(n, [&](size_t b, size_t e) {
    double worst = 0;
    for (size_t k = b; k < e; ++k) {
      const auto& t = mesh.triangles[k];
      for (const auto& w : kBary) {
        const Vec3 x =
            w[0] * mesh.vertices[t[0]] + w[1] * mesh.vertices[t[1]] + w[2] * mesh.vertices[t[2]];
        const Vec2 uv = domain_.Clamp(w[0] * uvs[t[0]] + w[1] * uvs[t[1]] + w[2] * uvs[t[2]]);
        const Derivs d = D2(uv);
        const Vec3 r = x - d.p;
        const Vec3 n = OrientedNormal(d, uv);
        const double along = r.dot(n);
        const double tangential_sq = std::max(r.squaredNorm() - along * along, 0.0);
        const double distance = kappa * tangential_sq <= kNormalErrorMm  // twice the bound
                                    ? std::abs(along)
                                    : (NewtonFoot(x, uv).position - x).norm();
        worst = std::max(worst, distance);
      }
    }
    chunk_max[b / chunk] = worst;
  }, Chunked(chunk));
  return chunk_max.empty() ? 0.0 : *std::max_element(chunk_max.begin(), chunk_max.end());
}

Tessellation FaceSurface::Tessellate(double chord_mm) const {
  if (!(chord_mm > 0) || !std::isfinite(chord_mm))
    throw InvalidInputError(
        Str("Tessellate: chord_mm must be positive and finite, got ", chord_mm));
  Timer timer;
  // Estimate: largest normal curvature and largest speeds |Su|, |Sv| over a sample grid. A right
  // triangle of legs h has a chord error of about kappa h^2 / 4 at its hypotenuse midpoint.
  constexpr int kEst = 33;
  const Vec2 size = domain_.max - domain_.min;
  double kappa = 1e-9, speed_u = 0, speed_v = 0;
  for (int j = 0; j < kEst; ++j)
    for (int i = 0; i < kEst; ++i) {
      const Vec2 uv = domain_.min + Vec2(size.x() * i / (kEst - 1), size.y() * j / (kEst - 1));
      const SurfaceCurvature c = Curvature(uv);
      kappa = std::max({kappa, std::abs(c.k1), std::abs(c.k2)});
      const Derivs d = D2(uv);
      speed_u = std::max(speed_u, d.du.norm());
      speed_v = std::max(speed_v, d.dv.norm());
    }
  // A grid of cell size about h (mm), and its measured chord error.
  const auto build = [&](double h) {
    const int nu = std::clamp(static_cast<int>(std::ceil(size.x() * speed_u / h)), 2, 20000);
    const int nv = std::clamp(static_cast<int>(std::ceil(size.y() * speed_v / h)), 2, 20000);
    if (static_cast<double>(nu) * nv > 6e7)
      throw InvalidInputError(
          Str("Tessellate: chord ", chord_mm, " mm needs more than 6e7 cells on ", describe_));
    Tessellation t;
    std::vector<Vec2> uvs;
    t.mesh = GridMesh(nu, nv, &uvs);
    t.achieved_chord_mm = MeasureChord(t.mesh, uvs, kappa);
    LogDebug("tessellate ", chord_mm, " mm: ", nu, "x", nv, " cells, ", t.mesh.NumTriangles(),
             " triangles, measured chord ", t.achieved_chord_mm, " mm");
    return t;
  };
  double h = std::sqrt(4 * 0.8 * chord_mm / kappa);
  // Fine levels: calibrate the estimate on a cheap coarse grid first (the chord error goes with
  // the square of the cell size).
  constexpr double kProbeChordMm = 0.02;
  if (chord_mm < kProbeChordMm) {
    const double h_probe = h * std::sqrt(kProbeChordMm / chord_mm);
    const double probe = build(h_probe).achieved_chord_mm;
    if (probe > 0) h = h_probe * std::sqrt(0.8 * chord_mm / probe);
  }
  // Measure, then refine (too coarse) or coarsen (needlessly fine, below 60 % of the request);
  // keep the coarsest mesh that met the request.
  Tessellation best, tess;
  bool have_valid = false, failed_once = false;
  for (int attempt = 0; attempt < 10; ++attempt) {
    tess = build(h);
    const double ratio = std::max(tess.achieved_chord_mm / chord_mm, 1e-6);
    if (ratio <= 1) {
      if (!have_valid || tess.mesh.NumTriangles() < best.mesh.NumTriangles()) best = tess;
      have_valid = true;
      if (ratio >= 0.6 || failed_once) break;
    } else {
      failed_once = true;
      if (have_valid) break;
    }
    const double next = h * std::sqrt(0.8 / ratio);
    if (std::abs(next - h) < 1e-3 * h) break;
    h = next;
  }
  if (!have_valid) {
    best = tess;
    LogWarning("tessellate: measured chord ", best.achieved_chord_mm, " mm exceeds the requested ",
               chord_mm, " mm after 10 attempts on ", describe_);
  }
  tess = std::move(best);
  tess.requested_chord_mm = chord_mm;
  tess.seconds = timer.Seconds();
  return tess;
}

}  // namespace

std::shared_ptr<const ExactSurface> MakeFaceSurface(const TopoDS_Face& face,
                                                    const std::string& description,
                                                    const Aabb* known_bounds) {
  try {
    return std::make_shared<const FaceSurface>(face, description, known_bounds);
  } catch (const Standard_Failure& e) {
    throw InvalidInputError(
        Str(description, ": OpenCASCADE failed on the face: ", e.GetMessageString()));
  }
}

const TopoDS_Face* FaceOf(const ExactSurface& surface) {
  const auto* fs = dynamic_cast<const FaceSurface*>(&surface);
  return fs ? &fs->face() : nullptr;
}

// 4-point Gauss-Legendre over every knot span within the face's box: exact for polynomials of
// degree 7 in each parameter, and |Su x Sv| is a smooth function within a span. Each span row's
// sums are kept apart and added in order, so that the figures do not depend on the thread count.
std::optional<FaceIntegrals> FaceSurface::NaturalSplineIntegrals() const {
  if (!natural_ || !polynomials_) return std::nullopt;
  static constexpr double kNode[4] = {-0.8611363115940526, -0.3399810435848563,
                                      0.3399810435848563, 0.8611363115940526};
  static constexpr double kWeight[4] = {0.3478548451374538, 0.6521451548625461,
                                        0.6521451548625461, 0.3478548451374538};
  // The knot spans clipped to the face's parameter box (a face may cover part of its surface:
  // a trimmed-rectangle face, or one WriteDesign made over a box), those outside it dropped.
  const auto clipped = [](const KnotBreaks& breaks, double lo, double hi) {
    std::vector<std::pair<double, double>> spans;
    for (size_t i = 0; i < breaks.Spans(); ++i) {
      const double a = std::max(breaks[i], lo), b = std::min(breaks[i + 1], hi);
      if (b > a) spans.emplace_back(a, b);
    }
    return spans;
  };
  const auto us = clipped(polynomials_->UBreaks(), domain_.min.x(), domain_.max.x());
  const auto vs = clipped(polynomials_->VBreaks(), domain_.min.y(), domain_.max.y());
  struct Sums {
    double area = 0, projected = 0;
    Vec3 moment = Vec3::Zero();
  };
  std::vector<Sums> rows(vs.size());
  ParallelOptions per_row;
  per_row.min_items_per_thread = 8;
  per_row.chunk = 1;
  ParallelFor(vs.size(), [&](size_t begin, size_t end) {
    for (size_t j = begin; j < end; ++j) {
      const double vh = 0.5 * (vs[j].second - vs[j].first), vm = 0.5 * (vs[j].second + vs[j].first);
      Sums& row = rows[j];
      for (const auto& [u0, u1] : us) {
        const double uh = 0.5 * (u1 - u0), um = 0.5 * (u1 + u0);
        for (int b = 0; b < 4; ++b)
          for (int a = 0; a < 4; ++a) {
            const Derivs d = D2(Vec2(um + uh * kNode[a], vm + vh * kNode[b]));
            const Vec3 n = d.du.cross(d.dv);
            const double w = kWeight[a] * kWeight[b] * uh * vh;
            const double da = w * n.norm();
            row.area += da;
            row.projected += w * std::abs(n.z());
            row.moment += da * d.p;
          }
      }
    }
  }, per_row);
  Sums total;
  for (const Sums& row : rows) {
    total.area += row.area;
    total.projected += row.projected;
    total.moment += row.moment;
  }
  if (!(total.area > 0)) return std::nullopt;
  return FaceIntegrals{total.area, total.moment / total.area, total.projected};
}

std::optional<FaceIntegrals> NaturalSplineIntegrals(const ExactSurface& surface) {
  const auto* fs = dynamic_cast<const FaceSurface*>(&surface);
  return fs ? fs->NaturalSplineIntegrals() : std::nullopt;
}

double ProjectedAreaXy(const ExactSurface& surface, int n) {
  const UvBox box = surface.Domain();
  const Vec2 cell = (box.max - box.min) / n;
  double area = 0;
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const Vec2 uv = box.min + Vec2((i + 0.5) * cell.x(), (j + 0.5) * cell.y());
      if (!surface.Contains(uv)) continue;
      const SurfacePoint p = surface.Evaluate(uv);
      area += std::abs(p.du.x() * p.dv.y() - p.du.y() * p.dv.x());
    }
  return area * cell.x() * cell.y();
}

bool HasNaturalBoundary(const ExactSurface& surface) {
  const auto* fs = dynamic_cast<const FaceSurface*>(&surface);
  return fs && fs->natural();
}

}  // namespace lensqc::nurbs::internal
