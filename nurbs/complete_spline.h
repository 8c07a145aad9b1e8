// The cubic "complete" spline interpolation shared by the designs nurbs builds itself from node
// values (sag grids, the sample aspheres and progressives): values at equally spaced nodes and
// first derivatives at the two ends as end conditions, so that the error is O(h^4) up to the ends
// (GeomAPI_PointsToBSplineSurface's end conditions leave errors of 0.1 mm and curvatures of 2/mm
// in the last grid cell). Knots are the nodes, the end knots of multiplicity 4.
//
// Internal to lensqc_nurbs: included by its .cc files only (it names OpenCASCADE's
// Geom_BSplineSurface, which no public header of the module does).
#pragma once

#include <Eigen/Core>
#include <Eigen/LU>
#include <Geom_BSplineSurface.hxx>
#include <vector>

namespace lensqc::nurbs::internal {

// The collocation system of one direction, factorised once: poles from node values and the two
// end slopes.
class CompleteSpline {
 public:
  // `nodes` (>= 4) abscissae start + i * step.
  CompleteSpline(double start, double step, int nodes);
  int Poles() const { return nodes_ + 2; }
  const std::vector<double>& Nodes() const { return node_; }

  // Poles of the spline with `values` at the nodes and slopes `d0`, `d1` at the ends.
  Eigen::VectorXd Solve(const Eigen::VectorXd& values, double d0, double d1) const;
  // One-sided four-point differences (error O(h^3)) for the end slopes of node values.
  double StartSlope(const Eigen::VectorXd& f) const;
  double EndSlope(const Eigen::VectorXd& f) const;

 private:
  double step_;
  int nodes_;
  std::vector<double> node_, flat_;
  Eigen::PartialPivLU<Eigen::MatrixXd> lu_;
};

// What a bicubic complete spline interpolates on the nodes of `sx` (i, along x) and `sy` (j,
// along y).
struct BicubicNodeData {
  Eigen::MatrixXd z;    // nx x ny: z at node (i, j)
  Eigen::MatrixXd zx;   // 2 x ny: dz/dx at x's first (row 0) and last (row 1) node, each j
  Eigen::MatrixXd zy;   // nx x 2: dz/dy at y's first (column 0) and last (column 1) node, each i
  Eigen::Matrix2d zxy;  // d2z/dxdy at the corners, (x's end, y's end)
};

// The bicubic surface z = f(x, y) through the data: parameters u = x and v = y in mm (the pole
// abscissae are the spline of x itself). Rows along x first, then every pole column along y.
Handle(Geom_BSplineSurface) CompleteBicubicSurface(const CompleteSpline& sx,
                                                   const CompleteSpline& sy,
                                                   const BicubicNodeData& data);

}  // namespace lensqc::nurbs::internal
