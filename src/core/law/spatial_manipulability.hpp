// The manipulability sub-task cost of any serial revolute chain, f = -gain sqrt(det(J J^T)) with
// J = J6[rows] (z = 2 or 3 task rows of the world-aligned frame Jacobian), with its exact gradient
// and Hessian in O(m^3): dv_i/dq_k = w_a x v_b with (a, b) = sorted(i, k) and
// d2v_i/dq_k dq_l = w_a x (w_b x v_c) with (a, b, c) = sorted(i, k, l); the derivation is in
// bilateral.subtask.spatial_manipulability_into, whose arithmetic this follows in the same order.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <vector>

#include "../matrix.hpp"

namespace bilateral {

/// Floats of scratch spatial_manipulability needs for m joints.
inline std::size_t spatial_manipulability_work_size(std::size_t m) { return 6 * m * m + 12 * m + 18; }

/// f(q) [1/m^z gain units], grad and hess (at or below the singular determinant 1e-14 both zero).
inline double spatial_manipulability(double gain, const Matrix& J6, const std::vector<std::size_t>& rows,
                                     double* grad, Matrix& hess, double* work) {
  constexpr double kSingular = 1e-14;
  const std::size_t m = J6.cols, z = rows.size();
  const std::size_t DV = 0, BDV = 3 * m * m, P = 6 * m * m, G = P + 3 * m, AA = G + 9 * m, B3 = AA + 9;
  for (std::size_t a = 0; a < z; ++a)  // A = J J^T
    for (std::size_t b = 0; b < z; ++b) {
      double acc = 0.0;
      for (std::size_t i = 0; i < m; ++i) acc += J6(rows[a], i) * J6(rows[b], i);
      work[AA + 3 * a + b] = acc;
    }
  for (std::size_t c = 0; c < 9; ++c) work[B3 + c] = 0.0;  // B = adj(A) / D, scattered into B3
  double D;
  if (z == 2) {
    const double a00 = work[AA], a01 = work[AA + 1], a11 = work[AA + 4];
    D = a00 * a11 - a01 * a01;
    if (D > kSingular) {
      const std::size_t r0 = rows[0], r1 = rows[1];
      work[B3 + 3 * r0 + r0] = a11 / D;
      work[B3 + 3 * r1 + r1] = a00 / D;
      work[B3 + 3 * r0 + r1] = -a01 / D;
      work[B3 + 3 * r1 + r0] = -a01 / D;
    }
  } else {
    const double a00 = work[AA], a01 = work[AA + 1], a02 = work[AA + 2], a11 = work[AA + 4], a12 = work[AA + 5],
                 a22 = work[AA + 8];
    const double c00 = a11 * a22 - a12 * a12, c01 = a02 * a12 - a01 * a22, c02 = a01 * a12 - a02 * a11,
                 c11 = a00 * a22 - a02 * a02, c12 = a01 * a02 - a00 * a12, c22 = a00 * a11 - a01 * a01;
    D = a00 * c00 + a01 * c01 + a02 * c02;
    if (D > kSingular) {
      const double cof[9] = {c00, c01, c02, c01, c11, c12, c02, c12, c22};
      for (std::size_t a = 0; a < 3; ++a)
        for (std::size_t b = 0; b < 3; ++b) work[B3 + 3 * rows[a] + rows[b]] = cof[3 * a + b] / D;
    }
  }
  const double val = -gain * std::sqrt(std::max(D, 0.0));
  if (!(D > kSingular)) {
    for (std::size_t i = 0; i < m; ++i) {
      grad[i] = 0.0;
      for (std::size_t j = 0; j < m; ++j) hess(i, j) = 0.0;
    }
    return val;
  }
  for (std::size_t k = 0; k < m; ++k)  // dv_i/dq_k = w_a x v_b, (a, b) = sorted(i, k)
    for (std::size_t i = k; i < m; ++i) {
      const double wx = J6(3, k), wy = J6(4, k), wz = J6(5, k), vx = J6(0, i), vy = J6(1, i), vz = J6(2, i);
      const double cx = wy * vz - wz * vy, cy = wz * vx - wx * vz, cz = wx * vy - wy * vx;
      const std::size_t o1 = DV + 3 * (k * m + i), o2 = DV + 3 * (i * m + k);
      work[o1] = cx, work[o1 + 1] = cy, work[o1 + 2] = cz;
      work[o2] = cx, work[o2 + 1] = cy, work[o2 + 2] = cz;
    }
  for (std::size_t nn = 0; nn < m * m; ++nn)  // B3 dv
    for (std::size_t a = 0; a < 3; ++a) {
      double acc = 0.0;
      for (std::size_t b = 0; b < 3; ++b) acc += work[B3 + 3 * a + b] * work[DV + 3 * nn + b];
      work[BDV + 3 * nn + a] = acc;
    }
  for (std::size_t i = 0; i < m; ++i)  // P = B3 v
    for (std::size_t a = 0; a < 3; ++a) {
      double acc = 0.0;
      for (std::size_t b = 0; b < 3; ++b) acc += work[B3 + 3 * a + b] * J6(b, i);
      work[P + 3 * i + a] = acc;
    }
  for (std::size_t k = 0; k < m; ++k) {  // G_k = B3 M_k, M_k = dV_k V^T + V dV_k^T; t_k = tr(G_k)
    for (std::size_t a = 0; a < 3; ++a)
      for (std::size_t b = 0; b < 3; ++b) {
        double acc = 0.0;
        for (std::size_t c = 0; c < 3; ++c) {
          double mcb = 0.0;
          for (std::size_t i = 0; i < m; ++i) {
            const std::size_t o = DV + 3 * (k * m + i);
            mcb += work[o + c] * J6(b, i) + J6(c, i) * work[o + b];
          }
          acc += work[B3 + 3 * a + c] * mcb;
        }
        work[G + 9 * k + 3 * a + b] = acc;
      }
    grad[k] = 0.5 * val * (work[G + 9 * k] + work[G + 9 * k + 4] + work[G + 9 * k + 8]);
  }
  for (std::size_t k = 0; k < m; ++k) {  // the Hessian
    const double tk = work[G + 9 * k] + work[G + 9 * k + 4] + work[G + 9 * k + 8];
    for (std::size_t l = k; l < m; ++l) {
      const double tl = work[G + 9 * l] + work[G + 9 * l + 4] + work[G + 9 * l + 8];
      double s = 0.0;
      for (std::size_t i = 0; i < m; ++i) {
        std::size_t ia, ib, ic;  // sorted (i, k, l) with k <= l
        if (i <= k)
          ia = i, ib = k, ic = l;
        else if (i <= l)
          ia = k, ib = i, ic = l;
        else
          ia = k, ib = l, ic = i;
        double wx = J6(3, ib), wy = J6(4, ib), wz = J6(5, ib);  // u = w_b x v_c, T = w_a x u
        const double ux = wy * J6(2, ic) - wz * J6(1, ic), uy = wz * J6(0, ic) - wx * J6(2, ic),
                     uz = wx * J6(1, ic) - wy * J6(0, ic);
        wx = J6(3, ia), wy = J6(4, ia), wz = J6(5, ia);
        const double tx = wy * uz - wz * uy, ty = wz * ux - wx * uz, tz = wx * uy - wy * ux;
        const std::size_t op = P + 3 * i;
        s += tx * work[op] + ty * work[op + 1] + tz * work[op + 2];
        const std::size_t ok = DV + 3 * (k * m + i), ol = BDV + 3 * (l * m + i);
        s += work[ok] * work[ol] + work[ok + 1] * work[ol + 1] + work[ok + 2] * work[ol + 2];
      }
      double tr = 0.0;
      for (std::size_t a = 0; a < 3; ++a)
        for (std::size_t b = 0; b < 3; ++b) tr += work[G + 9 * l + 3 * a + b] * work[G + 9 * k + 3 * b + a];
      const double dt = 2.0 * s - tr;
      const double h = val * (0.25 * tk * tl + 0.5 * dt);
      hess(k, l) = h;
      hess(l, k) = h;
    }
  }
  return val;
}

}  // namespace bilateral
