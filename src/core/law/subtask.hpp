// The remote robot's null-space sub-task, eqs. (5) and (45): the cost's gradient and Hessian
// (Psi = -grad f, Psidot = -Hess f qd) and zeta = (I - J+ J) Psi with its derivative and the
// sub-task tracking error. The same arithmetic as bilateral.subtask.
#pragma once

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "../matrix.hpp"
#include "../model/planar.hpp"
#include "../model/robot.hpp"
#include "spatial_manipulability.hpp"
#include "linear_algebra.hpp"

namespace bilateral {

/// det(J J^T) [m^4] at or below which the null-space terms are zero (a singularity).
constexpr double kSingularDet = 1e-14;

/// A sub-task cost: code 0 the quadratic 1/2 q^T Q q + c^T q [1/rad^2, 1/rad] (joint
/// centering and "none" are of this family), code 1 manipulability -gain sqrt(det(J J^T))
/// [1/m^2] of a planar chain.
struct SubtaskModel {
  int code = 0;
  Matrix Q;
  Vector c;
  double gain = 0.0;

  void check(std::size_t m) const {
    if (code != 0 && code != 1)
      throw std::invalid_argument("sub-task code " + std::to_string(code) + ": expected 0 (quadratic) or 1 "
                                  "(manipulability)");
    if (Q.rows != m || Q.cols != m || c.size() != m)
      throw std::invalid_argument("sub-task: Q must be m x m and c of m entries for m joints");
  }
};

/// f(q), its gradient `grad` and Hessian `hess` of a planar chain (work: at least 4m + 4 doubles).
inline double cost_gradient_hessian(const SubtaskModel& s, const PlanarModel& model, const double* q,
                                    const Matrix& J, double* grad, Matrix& hess, double* work) {
  const std::size_t m = J.cols;
  if (s.code == 0) {
    double val = 0.0;
    for (std::size_t i = 0; i < m; ++i) {
      double acc = s.c[i];
      for (std::size_t j = 0; j < m; ++j) {
        acc += s.Q(i, j) * q[j];
        hess(i, j) = s.Q(i, j);
      }
      grad[i] = acc;
      val += q[i] * (0.5 * (acc - s.c[i]) + s.c[i]);
    }
    return val;
  }
  // manipulability: suffix sums S_a of the tip position, dJ/dq_k[:, i] = -S_max(i,k)
  double* sx = work;
  double* sy = work + m + 1;
  double* dD = work + 2 * m + 2;
  double* th = work + 3 * m + 2;
  double acc = 0.0;
  sx[m] = 0.0;
  sy[m] = 0.0;
  for (std::size_t a = 0; a < m; ++a) {
    acc += q[a];
    th[a] = acc;
  }
  for (std::size_t a = m; a-- > 0;) {
    const double L = model.length[a];
    sx[a] = sx[a + 1] + L * std::cos(th[a]);
    sy[a] = sy[a + 1] + L * std::sin(th[a]);
  }
  double a00 = 0.0, a01 = 0.0, a11 = 0.0;
  for (std::size_t i = 0; i < m; ++i) {
    a00 += J(0, i) * J(0, i);
    a01 += J(0, i) * J(1, i);
    a11 += J(1, i) * J(1, i);
  }
  const double D = a00 * a11 - a01 * a01;
  if (D <= 0.0) {
    for (std::size_t i = 0; i < m; ++i) {
      grad[i] = 0.0;
      for (std::size_t j = 0; j < m; ++j) hess(i, j) = 0.0;
    }
    return 0.0;
  }
  const double wv = std::sqrt(D);
  for (std::size_t k = 0; k < m; ++k) {
    double d00 = 0.0, d01 = 0.0, d11 = 0.0;
    for (std::size_t i = 0; i < m; ++i) {
      const std::size_t a = std::max(i, k);
      const double dx = -sx[a], dy = -sy[a];
      d00 += 2.0 * dx * J(0, i);
      d11 += 2.0 * dy * J(1, i);
      d01 += dx * J(1, i) + J(0, i) * dy;
    }
    dD[k] = d00 * a11 + a00 * d11 - 2.0 * a01 * d01;
    grad[k] = -s.gain * dD[k] / (2.0 * wv);
  }
  for (std::size_t k = 0; k < m; ++k) {
    for (std::size_t l = k; l < m; ++l) {
      double dk00 = 0.0, dk01 = 0.0, dk11 = 0.0, dl00 = 0.0, dl01 = 0.0, dl11 = 0.0, e00 = 0.0, e01 = 0.0,
             e11 = 0.0;
      for (std::size_t i = 0; i < m; ++i) {
        const std::size_t ak = std::max(i, k), al = std::max(i, l), akl = std::max(ak, l);
        const double kx = -sx[ak], ky = -sy[ak], lx = -sx[al], ly = -sy[al], hx = sy[akl], hy = -sx[akl];
        const double jx = J(0, i), jy = J(1, i);
        dk00 += 2.0 * kx * jx;
        dk11 += 2.0 * ky * jy;
        dk01 += kx * jy + jx * ky;
        dl00 += 2.0 * lx * jx;
        dl11 += 2.0 * ly * jy;
        dl01 += lx * jy + jx * ly;
        e00 += 2.0 * hx * jx + 2.0 * kx * lx;
        e11 += 2.0 * hy * jy + 2.0 * ky * ly;
        e01 += hx * jy + kx * ly + lx * ky + jx * hy;
      }
      const double d2D = e00 * a11 + dk00 * dl11 + dl00 * dk11 + a00 * e11 - 2.0 * (dk01 * dl01 + a01 * e01);
      const double h = -s.gain * (d2D / (2.0 * wv) - dD[k] * dD[l] / (4.0 * wv * wv * wv));
      hess(k, l) = h;
      hess(l, k) = h;
    }
  }
  return -s.gain * wv;
}

/// Doubles of scratch subtask_cost needs for a robot of m joints.
inline std::size_t subtask_work_size(std::size_t m) { return std::max(4 * m + 4, spatial_manipulability_work_size(m)); }

/// The sub-task cost of any robot at its terms: the quadratic family for every kind, the
/// manipulability of a planar chain in closed form or of a tree from its frame Jacobian.
inline double subtask_cost(const SubtaskModel& s, const RobotModel& robot, const RobotTerms& t, const double* q,
                           double* grad, Matrix& hess, double* work) {
  if (robot.kind == RobotKind::tree && s.code == 1)
    return spatial_manipulability(s.gain, t.tree.J6, robot.task_rows, grad, hess, work);
  return cost_gradient_hessian(s, robot.planar, q, t.J, grad, hess, work);
}

/// Scratch of the null-space terms for a z x m Jacobian.
struct NullSpaceWork {
  Matrix A, Ai;
  Vector work;
  NullSpaceWork(std::size_t z, std::size_t m) : A(z, z), Ai(z, z), work(5 * z + 2 * m) {}
};

/// zeta = Psi - J^T A^-1 J Psi, its derivative and ste = w - J^T A^-1 J w (w = qd - Psi),
/// eqs. (5) and (45), with A = J J^T; returns det(A) [m^4] (zeta, zetad, ste zero at a
/// singularity).
inline double null_space_velocity(const Matrix& J, const Matrix& Jdot, const double* psi, const double* psid,
                                  const double* qd, NullSpaceWork& s, double* zeta, double* zetad, double* ste) {
  const std::size_t z = J.rows, m = J.cols;
  for (std::size_t a = 0; a < z; ++a)
    for (std::size_t b = 0; b < z; ++b) {
      double acc = 0.0;
      for (std::size_t i = 0; i < m; ++i) acc += J(a, i) * J(b, i);
      s.A(a, b) = acc;
    }
  const double det = small_inverse_into(s.A, s.Ai);
  if (det <= kSingularDet) {
    for (std::size_t i = 0; i < m; ++i) zeta[i] = zetad[i] = ste[i] = 0.0;
    return det;
  }
  double* w = s.work.data();
  double* V = w;
  double* VD = w + z;
  double* VW = w + 2 * z;
  double* U = w + 3 * z;
  double* UW = w + 4 * z;
  double* JTU = w + 5 * z;
  double* JDTU = w + 5 * z + m;
  for (std::size_t a = 0; a < z; ++a) {
    double v = 0.0, vd = 0.0, vw = 0.0;
    for (std::size_t i = 0; i < m; ++i) {
      v += J(a, i) * psi[i];
      vd += Jdot(a, i) * psi[i] + J(a, i) * psid[i];
      vw += J(a, i) * (qd[i] - psi[i]);
    }
    V[a] = v;
    VD[a] = vd;
    VW[a] = vw;
  }
  for (std::size_t a = 0; a < z; ++a) {
    double u = 0.0, uw = 0.0;
    for (std::size_t c = 0; c < z; ++c) {
      u += s.Ai(a, c) * V[c];
      uw += s.Ai(a, c) * VW[c];
    }
    U[a] = u;
    UW[a] = uw;
  }
  for (std::size_t i = 0; i < m; ++i) {
    double jtu = 0.0, jdtu = 0.0, jtuw = 0.0;
    for (std::size_t a = 0; a < z; ++a) {
      jtu += J(a, i) * U[a];
      jdtu += Jdot(a, i) * U[a];
      jtuw += J(a, i) * UW[a];
    }
    JTU[i] = jtu;
    JDTU[i] = jdtu;
    zeta[i] = psi[i] - jtu;
    ste[i] = qd[i] - psi[i] - jtuw;
  }
  for (std::size_t a = 0; a < z; ++a) {
    double r = 0.0;
    for (std::size_t i = 0; i < m; ++i) r += Jdot(a, i) * JTU[i] + J(a, i) * JDTU[i];
    VW[a] = VD[a] - r;
  }
  for (std::size_t a = 0; a < z; ++a) {
    double ud = 0.0;
    for (std::size_t c = 0; c < z; ++c) ud += s.Ai(a, c) * VW[c];
    V[a] = ud;
  }
  for (std::size_t i = 0; i < m; ++i) {
    double jtud = 0.0;
    for (std::size_t a = 0; a < z; ++a) jtud += J(a, i) * V[a];
    zetad[i] = psid[i] - JDTU[i] - jtud;
  }
  return det;
}

}  // namespace bilateral
