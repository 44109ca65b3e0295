// n-link planar revolute chains in a vertical plane (gravity along -Y), eqs. (1) and (3):
// the model (immutable) and its terms at a state (a data block of one computation).
//
// Joint i rotates link i; link a has length L_a and one mass m_a at r_a from its joint with
// inertia I_a about it. M = sum_a m_a J_a^T J_a + I_a 1_a 1_a^T, C = sum_a m_a J_a^T Jdot_a
// (Christoffel form: Mdot - 2C skew), G the gradient of the potential, X, J, Jdot of the tip.
// The same arithmetic, in the same order, as bilateral.robots.planar.planar_terms.
#pragma once

#include <cmath>
#include <cstddef>
#include <stdexcept>

#include "../matrix.hpp"

namespace bilateral {

/// A planar chain: per link its length [m], lever r [m], mass [kg], inertia about the mass
/// point [kg m^2]; gravity [m/s^2] along -Y.
struct PlanarModel {
  Vector length, lever, mass, inertia;
  double gravity = 9.81;

  std::size_t dof() const { return length.size(); }
  void check() const {
    const std::size_t n = length.size();
    if (n == 0 || lever.size() != n || mass.size() != n || inertia.size() != n)
      throw std::invalid_argument("planar model: expected 4 rows of one entry per link");
  }
};

/// The terms at (q, qd) [rad, rad/s]: M, C [kg m^2, kg m^2/s], G [N m], the tip's X [m], J [m/rad],
/// Jdot [m/(rad s)] (2 rows); work holds 7 n doubles.
inline void planar_terms(const PlanarModel& model, const double* q, const double* qd, Matrix& M, Matrix& C, Vector& G,
                         Vector& X, Matrix& J, Matrix& Jdot, Vector& work) {
  const std::size_t n = model.dof();
  double* w = work.data();
  double* cs = w;
  double* sn = w + n;
  double* om = w + 2 * n;
  double* jx = w + 3 * n;
  double* jy = w + 4 * n;
  double* jdx = w + 5 * n;
  double* jdy = w + 6 * n;
  double th = 0.0, omega = 0.0;
  for (std::size_t a = 0; a < n; ++a) {
    th += q[a];
    omega += qd[a];
    cs[a] = std::cos(th);
    sn[a] = std::sin(th);
    om[a] = omega;
  }
  for (std::size_t i = 0; i < n; ++i) {
    G[i] = 0.0;
    for (std::size_t j = 0; j < n; ++j) {
      M(i, j) = 0.0;
      C(i, j) = 0.0;
    }
  }
  for (std::size_t k = 0; k < n; ++k) {  // the mass points: columns i <= k of their Jacobians
    const double r = model.lever[k];
    double ax = -r * sn[k], ay = r * cs[k], adx = -r * cs[k] * om[k], ady = -r * sn[k] * om[k];
    for (std::size_t ii = k + 1; ii-- > 0;) {
      if (ii < k) {
        const double L = model.length[ii];
        ax -= L * sn[ii];
        ay += L * cs[ii];
        adx -= L * cs[ii] * om[ii];
        ady -= L * sn[ii] * om[ii];
      }
      jx[ii] = ax;
      jy[ii] = ay;
      jdx[ii] = adx;
      jdy[ii] = ady;
    }
    const double mk = model.mass[k], ik = model.inertia[k];
    for (std::size_t i = 0; i <= k; ++i) {
      G[i] += model.gravity * mk * jy[i];
      for (std::size_t j = 0; j <= k; ++j) {
        M(i, j) += mk * (jx[i] * jx[j] + jy[i] * jy[j]) + ik;
        C(i, j) += mk * (jx[i] * jdx[j] + jy[i] * jdy[j]);
      }
    }
  }
  double ex = 0.0, ey = 0.0, ax = 0.0, ay = 0.0, adx = 0.0, ady = 0.0;
  for (std::size_t ii = n; ii-- > 0;) {  // the end effector
    const double L = model.length[ii];
    ex += L * cs[ii];
    ey += L * sn[ii];
    ax -= L * sn[ii];
    ay += L * cs[ii];
    adx -= L * cs[ii] * om[ii];
    ady -= L * sn[ii] * om[ii];
    J(0, ii) = ax;
    J(1, ii) = ay;
    Jdot(0, ii) = adx;
    Jdot(1, ii) = ady;
  }
  X[0] = ex;
  X[1] = ey;
}

}  // namespace bilateral
