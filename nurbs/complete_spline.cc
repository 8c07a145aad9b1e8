#include "nurbs/complete_spline.h"

#include <TColStd_Array1OfInteger.hxx>
#include <TColStd_Array1OfReal.hxx>
#include <TColgp_Array2OfPnt.hxx>
#include <algorithm>

#include "nurbs/cubic_basis.h"

namespace lensqc::nurbs::internal {

CompleteSpline::CompleteSpline(double start, double step, int nodes) : step_(step), nodes_(nodes) {
  for (int i = 0; i < nodes; ++i) node_.push_back(start + i * step);
  for (int k = 0; k < 3; ++k) flat_.push_back(node_.front());
  flat_.insert(flat_.end(), node_.begin(), node_.end());
  for (int k = 0; k < 3; ++k) flat_.push_back(node_.back());
  // Collocation rows: value at node 0, slope at node 0, values at the interior nodes, slope and
  // value at the last node.
  const int poles = nodes + 2;
  Eigen::MatrixXd a = Eigen::MatrixXd::Zero(poles, poles);
  a(0, 0) = 1;
  a(1, 0) = -3 / step;
  a(1, 1) = 3 / step;
  for (int i = 1; i + 1 < nodes; ++i)
    for (int j = std::max(0, i - 1); j <= std::min(poles - 1, i + 3); ++j)
      a(i + 1, j) = CubicBasis(flat_, j, node_[static_cast<size_t>(i)]);
  a(poles - 2, poles - 2) = -3 / step;
  a(poles - 2, poles - 1) = 3 / step;
  a(poles - 1, poles - 1) = 1;
  lu_.compute(a);
}

Eigen::VectorXd CompleteSpline::Solve(const Eigen::VectorXd& values, double d0, double d1) const {
  Eigen::VectorXd b(Poles());
  b(0) = values(0);
  b(1) = d0;
  for (int i = 1; i + 1 < nodes_; ++i) b(i + 1) = values(i);
  b(Poles() - 2) = d1;
  b(Poles() - 1) = values(nodes_ - 1);
  return lu_.solve(b);
}

double CompleteSpline::StartSlope(const Eigen::VectorXd& f) const {
  return (-11 * f(0) + 18 * f(1) - 9 * f(2) + 2 * f(3)) / (6 * step_);
}

double CompleteSpline::EndSlope(const Eigen::VectorXd& f) const {
  const Eigen::Index n = f.size();
  return (11 * f(n - 1) - 18 * f(n - 2) + 9 * f(n - 3) - 2 * f(n - 4)) / (6 * step_);
}

Handle(Geom_BSplineSurface) CompleteBicubicSurface(const CompleteSpline& sx,
                                                   const CompleteSpline& sy,
                                                   const BicubicNodeData& data) {
  const int ny = static_cast<int>(sy.Nodes().size());
  // Along x for every node row, and for the y-slopes of the two end rows.
  Eigen::MatrixXd q(sx.Poles(), ny), qy(sx.Poles(), 2);
  for (int j = 0; j < ny; ++j) q.col(j) = sx.Solve(data.z.col(j), data.zx(0, j), data.zx(1, j));
  for (int end = 0; end < 2; ++end)
    qy.col(end) = sx.Solve(data.zy.col(end), data.zxy(0, end), data.zxy(1, end));
  // Pole abscissae: the spline of x itself (slope 1) is x, so the parameters are x and y in mm.
  const auto coords = [](const CompleteSpline& s) {
    Eigen::VectorXd v(static_cast<Eigen::Index>(s.Nodes().size()));
    for (size_t i = 0; i < s.Nodes().size(); ++i) v(static_cast<Eigen::Index>(i)) = s.Nodes()[i];
    return s.Solve(v, 1.0, 1.0);
  };
  const Eigen::VectorXd cx = coords(sx), cy = coords(sy);
  // Along y for every pole column.
  TColgp_Array2OfPnt poles(1, sx.Poles(), 1, sy.Poles());
  for (int k = 0; k < sx.Poles(); ++k) {
    const Eigen::VectorXd col = sy.Solve(q.row(k).transpose(), qy(k, 0), qy(k, 1));
    for (int l = 0; l < sy.Poles(); ++l) poles(k + 1, l + 1) = gp_Pnt(cx(k), cy(l), col(l));
  }
  const auto knots = [](const CompleteSpline& s, TColStd_Array1OfReal& k,
                        TColStd_Array1OfInteger& m) {
    const int n = static_cast<int>(s.Nodes().size());
    for (int i = 0; i < n; ++i) {
      k(i + 1) = s.Nodes()[static_cast<size_t>(i)];
      m(i + 1) = (i == 0 || i == n - 1) ? 4 : 1;
    }
  };
  const int nx = static_cast<int>(sx.Nodes().size());
  TColStd_Array1OfReal uk(1, nx), vk(1, ny);
  TColStd_Array1OfInteger um(1, nx), vm(1, ny);
  knots(sx, uk, um);
  knots(sy, vk, vm);
  return new Geom_BSplineSurface(poles, uk, vk, um, vm, 3, 3);
}

}  // namespace lensqc::nurbs::internal
