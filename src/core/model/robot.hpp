// One robot of the closed loop, whichever its kind: a planar chain (model/planar.hpp) or a
// kinematic tree from a URDF (model/tree.hpp), with its task rows, and its terms at a state in
// the task space of the run (z = 2 or 3 rows of the end effector's position and Jacobian).
// The kind is fixed when the model is built; nothing else can be constructed.
#pragma once

#include <cstddef>
#include <stdexcept>
#include <string>
#include <vector>

#include "../matrix.hpp"
#include "planar.hpp"
#include "tree.hpp"

namespace bilateral {

enum class RobotKind { planar = 0, tree = 1 };

struct RobotModel {
  RobotKind kind = RobotKind::planar;
  PlanarModel planar;
  TreeModel tree;
  std::vector<std::size_t> task_rows{0, 1};  // the rows of the end effector's (x, y, z) in the task space

  std::size_t dof() const { return kind == RobotKind::planar ? planar.dof() : tree.dof(); }
  std::size_t task_dim() const { return task_rows.size(); }

  void check() const {
    if (kind == RobotKind::planar) {
      planar.check();
      if (task_rows != std::vector<std::size_t>{0, 1})
        throw std::invalid_argument("task rows: a planar chain moves in (x, y): expected [0, 1]");
    } else {
      tree.check();
      if (task_rows.size() < 2 || task_rows.size() > 3)
        throw std::invalid_argument("task rows: expected 2 or 3 of the axes x, y, z");
      for (std::size_t a = 0; a < task_rows.size(); ++a) {
        if (task_rows[a] > 2) throw std::invalid_argument("task rows: expected axes 0 (x), 1 (y) or 2 (z)");
        for (std::size_t b = 0; b < a; ++b)
          if (task_rows[a] == task_rows[b]) throw std::invalid_argument("task rows: expected distinct axes");
      }
    }
  }
};

/// A robot's terms at one state: M, C [kg m^2, kg m^2/s], G [N m], the end effector's X [m],
/// J [m/rad], Jdot in the task rows, and scratch (a tree's full terms in `tree`).
struct RobotTerms {
  Matrix M, C, J, Jdot;
  Vector G, X, work;
  TreeTerms tree;

  RobotTerms(std::size_t n, std::size_t z, bool is_tree)
      : M(n, n), C(n, n), J(z, n), Jdot(z, n), G(n), X(z), work(7 * n), tree(is_tree ? n : 0) {}
};

/// The terms at (q, qd) [rad, rad/s] into `out`.
inline void robot_terms(const RobotModel& model, const double* q, const double* qd, RobotTerms& out) {
  if (model.kind == RobotKind::planar) {
    planar_terms(model.planar, q, qd, out.M, out.C, out.G, out.X, out.J, out.Jdot, out.work);
    return;
  }
  tree_terms(model.tree, q, qd, out.tree);
  const std::size_t n = model.dof(), z = model.task_dim();
  const TreeTerms& t = out.tree;
  for (std::size_t i = 0; i < n; ++i) {
    out.G[i] = t.G[i];
    for (std::size_t k = 0; k < n; ++k) {
      out.M(i, k) = k >= i ? t.M(i, k) : t.M(k, i);  // symmetric from the upper triangle
      out.C(i, k) = t.C(i, k);
    }
  }
  for (std::size_t j = 0; j < z; ++j) {
    const std::size_t r = model.task_rows[j];
    out.X[j] = t.X3[r];
    for (std::size_t i = 0; i < n; ++i) {
      out.J(j, i) = t.J6(r, i);
      out.Jdot(j, i) = t.Jd6(r, i);
    }
  }
}

}  // namespace bilateral
