#include "qc/lens/frame_outline.h"

#include <cmath>

#include "metrology/deviation_field.h"

namespace lensqc::qc {
namespace {

std::vector<Vec2> Polygon(const DcsTrace& trace, double margin_mm, const Vec2& offset) {
  std::vector<Vec2> p;
  p.reserve(trace.radius_mm.size());
  for (size_t i = 0; i < trace.radius_mm.size(); ++i) {
    const double a = trace.angle_deg[i] * M_PI / 180.0;
    const double r = trace.radius_mm[i] + margin_mm;
    p.push_back(offset + Vec2(r * std::cos(a), r * std::sin(a)));
  }
  return p;
}

}  // namespace

std::vector<Vec2> TracePolygon(const DcsTrace& trace) { return Polygon(trace, 0.0, Vec2::Zero()); }

Vec2 TraceBoxCentre(const DcsTrace& trace) {
  const std::vector<Vec2> p = TracePolygon(trace);
  if (p.empty()) return Vec2::Zero();
  Vec2 lo = p[0], hi = p[0];
  for (const Vec2& v : p) lo = lo.cwiseMin(v), hi = hi.cwiseMax(v);
  return 0.5 * (lo + hi);
}

double Outline::AreaMm2() const { return metrology::PolygonArea(vertices_mm); }

bool Outline::Contains(const Vec2& p_mm) const {
  return metrology::InsidePolygon(vertices_mm, p_mm);
}

Outline PlaceOutline(const DcsTrace& trace, const OutlinePlacement& placement) {
  Outline o;
  o.edge_margin_mm = placement.edge_margin_mm;
  const Vec2 box_centre = placement.fitting_mm - placement.fitting_from_box_centre_mm;
  o.centre_mm = box_centre - TraceBoxCentre(trace);
  o.vertices_mm = Polygon(trace, placement.edge_margin_mm, o.centre_mm);
  return o;
}

std::optional<Vec2> FittingFromBoxCentre(const DcsJob& job) {
  const DcsEyeValues& v = job.values;
  const std::optional<double> height = v.segment_height_mm ? v.segment_height_mm : v.oc_height_mm;
  if (!v.box_width_mm || !v.box_height_mm || !v.distance_pd_mm || !job.bridge_mm || !height)
    return std::nullopt;
  const double inset = 0.5 * (*v.box_width_mm + *job.bridge_mm) - *v.distance_pd_mm;
  return Vec2(job.eye == 'R' ? inset : -inset, *height - 0.5 * *v.box_height_mm);
}

}  // namespace lensqc::qc
