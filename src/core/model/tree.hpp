// Kinematic trees of revolute and prismatic joints (a URDF robot, parsed in Python by
// Pinocchio): the immutable model and the rigid-body terms of eq. (1) at a state, computed in
// world coordinates body by body (n up to a dozen joints):
// - placements R_i = R_p(i) R0_i Rz(q_i), p_i = p_p(i) + R_p(i) t_i (+ a_i q_i prismatic), axes
//   a_i = R_p(i) R0_i e_z, angular velocities w_i = w_p(i) + a_i qd_i (revolute), origin
//   velocities v_i;
// - the point Jacobian of a point x of body b: column j (an ancestor) a_j x (x - p_j) (revolute)
//   or a_j (prismatic), angular a_j or 0, time derivative with da_j/dt = w_j x a_j;
// - M = sum_b m_b Jv^T Jv + Jw^T I_b Jw, g = -sum_b m_b Jv^T gravity;
// - C = sum_b m_b Jv^T dJv + Jw^T I_b dJw + Jw^T B_b Jw, B_b = (S(w) I - I S(w) - S(I w)) / 2, the
//   Christoffel-consistent factorisation (Echeandia & Wensing 2021): Mdot = C + C^T, equal to
//   Pinocchio's computeCoriolisMatrix.
// The outputs are Pinocchio's layout: X3 the end-effector point [m], J6, Jd6 the 6 x n frame
// Jacobian and its time variation (linear rows 0-2, angular 3-5, world aligned). The same
// arithmetic, in the same order, as bilateral.robots.tree_dynamics.tree_terms_into.
#pragma once

#include <cmath>
#include <cstddef>
#include <stdexcept>
#include <string>
#include <vector>

#include "../matrix.hpp"

namespace bilateral {

/// A tree as bilateral.robots.tree_dynamics.pack_tree packs it: per joint (25 floats) its
/// placement rotation (9, row-major) and translation (3) in the parent's frame, the body's mass
/// [kg], centre of mass (3) [m] and rotational inertia about it (9) [kg m^2]; then the end
/// effector's offset in its body (3) [m] and gravity (3) [m/s^2]. Parents precede children.
struct TreeModel {
  static constexpr std::size_t joint_floats = 25;
  static constexpr std::size_t r0 = 0, t0 = 9, mass = 12, com = 13, inertia = 16;
  Vector constants;
  std::vector<int> parent;    // -1: the base
  std::vector<int> prismatic;  // 0 revolute, 1 prismatic
  int end_body = 0;

  std::size_t dof() const { return parent.size(); }

  void check() const {
    const std::size_t n = dof();
    if (n == 0) throw std::invalid_argument("tree: expected at least one joint");
    if (constants.size() != n * joint_floats + 6)
      throw std::invalid_argument("tree: expected " + std::to_string(n * joint_floats + 6) + " constants, got " +
                                  std::to_string(constants.size()));
    if (prismatic.size() != n) throw std::invalid_argument("tree: expected one kind per joint");
    for (std::size_t i = 0; i < n; ++i) {
      if (parent[i] >= static_cast<int>(i) || parent[i] < -1)
        throw std::invalid_argument("tree: joint " + std::to_string(i) + "'s parent must precede it");
      if (prismatic[i] != 0 && prismatic[i] != 1)
        throw std::invalid_argument("tree: joint kinds are 0 (revolute) or 1 (prismatic)");
    }
    if (end_body < 0 || end_body >= static_cast<int>(n))
      throw std::invalid_argument("tree: the end effector's body is not a joint of the tree");
  }
};

/// The outputs and scratch of one evaluation of a tree's terms.
struct TreeTerms {
  Matrix M, C, J6, Jd6;
  Vector G, X3;
  Vector R, p, a, w, v;  // (n, 3, 3) and (n, 3) row-major
  Matrix jv, jw, jvd, jwd;
  double Iw[3][3], B[3][3], pt[3], ptd[3], tmp[3];

  explicit TreeTerms(std::size_t n)
      : M(n, n), C(n, n), J6(6, n), Jd6(6, n), G(n), X3(3), R(9 * n), p(3 * n), a(3 * n), w(3 * n), v(3 * n),
        jv(3, n), jw(3, n), jvd(3, n), jwd(3, n), Iw{}, B{}, pt{}, ptd{}, tmp{} {}
};

namespace tree_detail {

inline void cross_into(double a0, double a1, double a2, double b0, double b1, double b2, Matrix& out, std::size_t k) {
  out(0, k) = a1 * b2 - a2 * b1;
  out(1, k) = a2 * b0 - a0 * b2;
  out(2, k) = a0 * b1 - a1 * b0;
}

/// The point constants[off .. off + 3) of body b in the world (pt) and its velocity (ptd).
inline void body_point(const Vector& tf, std::size_t off, std::size_t b, TreeTerms& d) {
  for (std::size_t r = 0; r < 3; ++r) {
    double s = d.p[3 * b + r];
    for (std::size_t k = 0; k < 3; ++k) s += d.R[9 * b + 3 * r + k] * tf[off + k];
    d.pt[r] = s;
  }
  const double r0 = d.pt[0] - d.p[3 * b], r1 = d.pt[1] - d.p[3 * b + 1], r2 = d.pt[2] - d.p[3 * b + 2];
  const double* w = &d.w[3 * b];
  const double* v = &d.v[3 * b];
  d.ptd[0] = v[0] + w[1] * r2 - w[2] * r1;
  d.ptd[1] = v[1] + w[2] * r0 - w[0] * r2;
  d.ptd[2] = v[2] + w[0] * r1 - w[1] * r0;
}

/// The columns of the point pt (velocity ptd) of `body`: jv, jw and their time derivatives.
inline void point_jacobian(const TreeModel& model, int body, TreeTerms& d) {
  const std::size_t n = model.dof();
  for (std::size_t k = 0; k < n; ++k)
    for (std::size_t r = 0; r < 3; ++r) d.jv(r, k) = d.jw(r, k) = d.jvd(r, k) = d.jwd(r, k) = 0.0;
  int jj = body;
  while (jj >= 0) {
    const std::size_t j = static_cast<std::size_t>(jj);
    const double a0 = d.a[3 * j], a1 = d.a[3 * j + 1], a2 = d.a[3 * j + 2];
    const double* w = &d.w[3 * j];
    const double ad0 = w[1] * a2 - w[2] * a1, ad1 = w[2] * a0 - w[0] * a2, ad2 = w[0] * a1 - w[1] * a0;
    if (model.prismatic[j] == 0) {
      const double r0 = d.pt[0] - d.p[3 * j], r1 = d.pt[1] - d.p[3 * j + 1], r2 = d.pt[2] - d.p[3 * j + 2];
      const double s0 = d.ptd[0] - d.v[3 * j], s1 = d.ptd[1] - d.v[3 * j + 1], s2 = d.ptd[2] - d.v[3 * j + 2];
      cross_into(a0, a1, a2, r0, r1, r2, d.jv, j);
      cross_into(ad0, ad1, ad2, r0, r1, r2, d.jvd, j);
      d.jvd(0, j) += a1 * s2 - a2 * s1;
      d.jvd(1, j) += a2 * s0 - a0 * s2;
      d.jvd(2, j) += a0 * s1 - a1 * s0;
      d.jw(0, j) = a0, d.jw(1, j) = a1, d.jw(2, j) = a2;
      d.jwd(0, j) = ad0, d.jwd(1, j) = ad1, d.jwd(2, j) = ad2;
    } else {
      d.jv(0, j) = a0, d.jv(1, j) = a1, d.jv(2, j) = a2;
      d.jvd(0, j) = ad0, d.jvd(1, j) = ad1, d.jvd(2, j) = ad2;
    }
    jj = model.parent[j];
  }
}

}  // namespace tree_detail

/// M, C, g, X3, J6, Jd6 of the tree at joint positions q [rad or m] and rates qd into d.
inline void tree_terms(const TreeModel& model, const double* q, const double* qd, TreeTerms& d) {
  using namespace tree_detail;
  const Vector& tf = model.constants;
  const std::size_t n = model.dof(), F = TreeModel::joint_floats, end = n * F;
  for (std::size_t i = 0; i < n; ++i) {
    for (std::size_t k = 0; k < n; ++k) d.M(i, k) = d.C(i, k) = 0.0;
    d.G[i] = 0.0;
  }
  // placements and velocities, base to tip (parents come first)
  for (std::size_t i = 0; i < n; ++i) {
    const std::size_t c0 = i * F;
    const int par = model.parent[i];
    const std::size_t pp = par < 0 ? 0 : static_cast<std::size_t>(par);
    const double cq = std::cos(q[i]), sq = std::sin(q[i]);
    const bool prismatic = model.prismatic[i] == 1;
    for (std::size_t r = 0; r < 3; ++r) {
      // the joint frame before its motion: R_par R0_i; its z column is the axis
      double f0 = 0.0, f1 = 0.0, f2 = 0.0, tr = 0.0;
      for (std::size_t k = 0; k < 3; ++k) {
        const double rp = par < 0 ? (r == k ? 1.0 : 0.0) : d.R[9 * pp + 3 * r + k];
        f0 += rp * tf[c0 + TreeModel::r0 + 3 * k];
        f1 += rp * tf[c0 + TreeModel::r0 + 3 * k + 1];
        f2 += rp * tf[c0 + TreeModel::r0 + 3 * k + 2];
        tr += rp * tf[c0 + TreeModel::t0 + k];
      }
      d.a[3 * i + r] = f2;
      d.p[3 * i + r] = tr + (par < 0 ? 0.0 : d.p[3 * pp + r]);
      double* Ri = &d.R[9 * i + 3 * r];
      if (prismatic) {
        Ri[0] = f0, Ri[1] = f1, Ri[2] = f2;
        d.p[3 * i + r] += f2 * q[i];
      } else {  // times Rz(q)
        Ri[0] = f0 * cq + f1 * sq;
        Ri[1] = -f0 * sq + f1 * cq;
        Ri[2] = f2;
      }
    }
    for (std::size_t r = 0; r < 3; ++r) {
      const double wp = par < 0 ? 0.0 : d.w[3 * pp + r];
      d.w[3 * i + r] = wp + (prismatic ? 0.0 : d.a[3 * i + r] * qd[i]);
    }
    if (par < 0) {
      for (std::size_t r = 0; r < 3; ++r) d.v[3 * i + r] = prismatic ? d.a[3 * i + r] * qd[i] : 0.0;
    } else {
      const double d0 = d.p[3 * i] - d.p[3 * pp], d1 = d.p[3 * i + 1] - d.p[3 * pp + 1],
                   d2 = d.p[3 * i + 2] - d.p[3 * pp + 2];
      const double w0 = d.w[3 * pp], w1 = d.w[3 * pp + 1], w2 = d.w[3 * pp + 2];
      d.v[3 * i] = d.v[3 * pp] + w1 * d2 - w2 * d1;
      d.v[3 * i + 1] = d.v[3 * pp + 1] + w2 * d0 - w0 * d2;
      d.v[3 * i + 2] = d.v[3 * pp + 2] + w0 * d1 - w1 * d0;
      if (prismatic)
        for (std::size_t r = 0; r < 3; ++r) d.v[3 * i + r] += d.a[3 * i + r] * qd[i];
    }
  }
  // body by body: M, C and g from the Jacobians of its centre of mass
  for (std::size_t b = 0; b < n; ++b) {
    const std::size_t c0 = b * F;
    const double mb = tf[c0 + TreeModel::mass];
    body_point(tf, c0 + TreeModel::com, b, d);
    point_jacobian(model, static_cast<int>(b), d);
    const double* Rb = &d.R[9 * b];
    for (std::size_t r = 0; r < 3; ++r)  // I_b in world axes: R I R^T
      for (std::size_t c = 0; c < 3; ++c) {
        double s = 0.0;
        for (std::size_t k = 0; k < 3; ++k)
          for (std::size_t l = 0; l < 3; ++l) s += Rb[3 * r + k] * tf[c0 + TreeModel::inertia + 3 * k + l] * Rb[3 * c + l];
        d.Iw[r][c] = s;
      }
    // B = (S(w) I - I S(w) - S(I w)) / 2
    const double w0 = d.w[3 * b], w1 = d.w[3 * b + 1], w2 = d.w[3 * b + 2];
    for (std::size_t r = 0; r < 3; ++r) d.tmp[r] = d.Iw[r][0] * w0 + d.Iw[r][1] * w1 + d.Iw[r][2] * w2;
    for (std::size_t c = 0; c < 3; ++c) {
      // column c of S(w) I and of I S(w) (S(w) e_c = w x e_c)
      const double sw[3] = {w1 * d.Iw[2][c] - w2 * d.Iw[1][c], w2 * d.Iw[0][c] - w0 * d.Iw[2][c],
                            w0 * d.Iw[1][c] - w1 * d.Iw[0][c]};
      double e0, e1, e2;
      if (c == 0)
        e0 = 0.0, e1 = w2, e2 = -w1;
      else if (c == 1)
        e0 = -w2, e1 = 0.0, e2 = w0;
      else
        e0 = w1, e1 = -w0, e2 = 0.0;
      for (std::size_t r = 0; r < 3; ++r) {
        const double isw = d.Iw[r][0] * e0 + d.Iw[r][1] * e1 + d.Iw[r][2] * e2;
        d.B[r][c] = 0.5 * (sw[r] - isw);
      }
      // - S(I w) column c: -(I w) x e_c
      d.B[0][c] -= 0.5 * (d.tmp[1] * (c == 2 ? 1.0 : 0.0) - d.tmp[2] * (c == 1 ? 1.0 : 0.0));
      d.B[1][c] -= 0.5 * (d.tmp[2] * (c == 0 ? 1.0 : 0.0) - d.tmp[0] * (c == 2 ? 1.0 : 0.0));
      d.B[2][c] -= 0.5 * (d.tmp[0] * (c == 1 ? 1.0 : 0.0) - d.tmp[1] * (c == 0 ? 1.0 : 0.0));
    }
    const double g0 = tf[end + 3], g1 = tf[end + 4], g2 = tf[end + 5];
    int jj = static_cast<int>(b);
    while (jj >= 0) {
      const std::size_t j = static_cast<std::size_t>(jj);
      d.G[j] -= mb * (d.jv(0, j) * g0 + d.jv(1, j) * g1 + d.jv(2, j) * g2);
      // row j of Jw^T I and Jw^T B
      const double iw0 = d.jw(0, j) * d.Iw[0][0] + d.jw(1, j) * d.Iw[1][0] + d.jw(2, j) * d.Iw[2][0];
      const double iw1 = d.jw(0, j) * d.Iw[0][1] + d.jw(1, j) * d.Iw[1][1] + d.jw(2, j) * d.Iw[2][1];
      const double iw2 = d.jw(0, j) * d.Iw[0][2] + d.jw(1, j) * d.Iw[1][2] + d.jw(2, j) * d.Iw[2][2];
      const double bw0 = d.jw(0, j) * d.B[0][0] + d.jw(1, j) * d.B[1][0] + d.jw(2, j) * d.B[2][0];
      const double bw1 = d.jw(0, j) * d.B[0][1] + d.jw(1, j) * d.B[1][1] + d.jw(2, j) * d.B[2][1];
      const double bw2 = d.jw(0, j) * d.B[0][2] + d.jw(1, j) * d.B[1][2] + d.jw(2, j) * d.B[2][2];
      int kk = static_cast<int>(b);
      while (kk >= 0) {
        const std::size_t k = static_cast<std::size_t>(kk);
        d.M(j, k) += (mb * (d.jv(0, j) * d.jv(0, k) + d.jv(1, j) * d.jv(1, k) + d.jv(2, j) * d.jv(2, k)) +
                      iw0 * d.jw(0, k) + iw1 * d.jw(1, k) + iw2 * d.jw(2, k));
        d.C(j, k) += (mb * (d.jv(0, j) * d.jvd(0, k) + d.jv(1, j) * d.jvd(1, k) + d.jv(2, j) * d.jvd(2, k)) +
                      iw0 * d.jwd(0, k) + iw1 * d.jwd(1, k) + iw2 * d.jwd(2, k) + bw0 * d.jw(0, k) +
                      bw1 * d.jw(1, k) + bw2 * d.jw(2, k));
        kk = model.parent[k];
      }
      jj = model.parent[j];
    }
  }
  // the end-effector point, its frame Jacobian and time variation
  const std::size_t eb = static_cast<std::size_t>(model.end_body);
  body_point(tf, end, eb, d);
  for (std::size_t r = 0; r < 3; ++r) d.X3[r] = d.pt[r];
  point_jacobian(model, model.end_body, d);
  for (std::size_t k = 0; k < n; ++k)
    for (std::size_t r = 0; r < 3; ++r) {
      d.J6(r, k) = d.jv(r, k);
      d.J6(3 + r, k) = d.jw(r, k);
      d.Jd6(r, k) = d.jvd(r, k);
      d.Jd6(3 + r, k) = d.jwd(r, k);
    }
}

}  // namespace bilateral
