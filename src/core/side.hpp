// One robot's half of the closed loop, a planar chain or a kinematic tree (the live side's
// path, and each robot of the offline closed loop, closed_loop.hpp): its model (immutable), the law of eq. (7) evaluated at
// a state against the peer's received position, and the simulated plant of eq. (1) stepped
// over a tick with the torque held (a digital controller's zero-order hold).
//
// The same arithmetic as bilateral.live.side (side_rhs, plant_step): a differential test holds
// them together to round-off.
#pragma once

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

#include "forces/forces.hpp"
#include "law/linear_algebra.hpp"
#include "law/passivity.hpp"
#include "law/shaping.hpp"
#include "law/subtask.hpp"
#include "matrix.hpp"
#include "model/robot.hpp"

namespace bilateral {

/// The environment of the remote side: none, or the wall of forces/forces.hpp.
enum class Environment { none = 0, wall = 1 };

/// Everything that describes one side and never changes while it runs: its robot, which side
/// it is, its torque limits B [N m] (eq. 2), its sub-task (the remote's, eqs. 5 and 45), its
/// environment (remote) and its operator's force profile per task axis (local).
struct SideModel {
  RobotModel robot;
  bool is_remote = false;
  Vector torque_limit;
  SubtaskModel subtask;
  Environment environment = Environment::none;
  Vector environment_params;
  std::vector<ForceProfile> operator_force;
  bool gravity_compensation = true;  // false: the robot compensates gravity itself (a Franka arm)

  std::size_t dof() const { return robot.dof(); }
  std::size_t task_dim() const { return robot.task_dim(); }

  void check() const {
    robot.check();
    const std::size_t n = dof();
    if (torque_limit.size() != n) throw std::invalid_argument("torque_limit: expected one per joint");
    for (double b : torque_limit)
      if (!(b > 0.0)) throw std::invalid_argument("torque_limit: expected every entry > 0 [N m]");
    if (is_remote) subtask.check(n);  // the local robot has no sub-task
    if (environment == Environment::wall && environment_params.size() != 3 + task_dim())
      throw std::invalid_argument("wall: expected [position, normal (" + std::to_string(task_dim()) +
                                  "), stiffness, damping]");
    if (operator_force.size() != task_dim())
      throw std::invalid_argument("operator force: expected one profile per task axis (" +
                                  std::to_string(task_dim()) + ")");
  }
};

/// The law's gains, which a console may change while it runs: Phi's diagonal [N/m] per task
/// axis, Sigma's [N m s/rad] per joint, the shaping function and its amplitude b.
struct LawGains {
  Vector phi, sigma;
  Shaping shaping = Shaping::atan;
  double b = 1.0;
  double width = 1.0;  // [m], the shaping's width (law/shaping.hpp)
};

/// The outputs and scratch of one evaluation of a side (the Data of its Model).
struct SideData {
  RobotTerms terms;
  Vector q, qd, Xdot, e, psi, psid, grad, zeta, zetad, ste, tau_cmd, tau, coordination, F, rhs, qdd, zero,
      cost_work;
  Matrix hess, chol;
  NullSpaceWork null_space;

  explicit SideData(const SideModel& model)
      : SideData(model.dof(), model.task_dim(), model.robot.kind == RobotKind::tree) {}

  SideData(std::size_t n, std::size_t z, bool tree)
      : terms(n, z, tree), q(n), qd(n), Xdot(z), e(z), psi(n), psid(n), grad(n), zeta(n), zetad(n), ste(n), tau_cmd(n),
        tau(n), coordination(z), F(z), rhs(n), qdd(n), zero(n), cost_work(subtask_work_size(n)), hess(n, n), chol(n, n),
        null_space(z, n) {}
};

/// The robot's terms at y = [q, qd] and Xdot = J qd.
inline void side_terms(const SideModel& model, const double* y, SideData& d) {
  const std::size_t n = model.dof();
  for (std::size_t i = 0; i < n; ++i) {
    d.q[i] = y[i];
    d.qd[i] = y[n + i];
  }
  robot_terms(model.robot, d.q.data(), d.qd.data(), d.terms);
  for (std::size_t j = 0; j < model.task_dim(); ++j) {
    double a = 0.0;
    for (std::size_t i = 0; i < n; ++i) a += d.terms.J(j, i) * d.qd[i];
    d.Xdot[j] = a;
  }
}

/// The side's external force [N] at t [s]: the operator's (local) or the wall's (remote).
inline void side_force(const SideModel& model, double t, SideData& d) {
  const std::size_t z = model.task_dim();
  if (!model.is_remote) {
    for (std::size_t j = 0; j < z; ++j) d.F[j] = model.operator_force[j].value(t);
  } else if (model.environment == Environment::wall) {
    wall_force(model.environment_params, d.terms.X.data(), d.Xdot.data(), z, d.F.data());
  } else {
    for (std::size_t j = 0; j < z; ++j) d.F[j] = 0.0;
  }
}

/// Eq. (1): M qdd = tau + J^T F - C qd - G, solved for qdd; dy = [qd, qdd].
inline void plant_acceleration(const SideModel& model, const double* tau, SideData& d, double* dy) {
  const std::size_t n = model.dof(), z = model.task_dim();
  for (std::size_t i = 0; i < n; ++i) {
    double a = tau[i] - d.terms.G[i];
    for (std::size_t j = 0; j < z; ++j) a += d.terms.J(j, i) * d.F[j];
    for (std::size_t k = 0; k < n; ++k) a -= d.terms.C(i, k) * d.qd[k];
    d.rhs[i] = a;
  }
  spd_solve(d.terms.M, d.rhs.data(), d.qdd.data(), d.chol);
  for (std::size_t i = 0; i < n; ++i) {
    dy[i] = d.qd[i];
    dy[n + i] = d.qdd[i];
  }
}

/// The remote robot's null-space velocity (eqs. 5, 45) at the terms and state in d, its cost's
/// gradient and Hessian first: Psi = -grad f, Psidot = -Hess f qd. Returns det(J J^T) [m^4].
inline double remote_subtask(const SideModel& model, SideData& d) {
  const std::size_t n = model.dof();
  subtask_cost(model.subtask, model.robot, d.terms, d.q.data(), d.grad.data(), d.hess, d.cost_work.data());
  for (std::size_t i = 0; i < n; ++i) {
    d.psi[i] = -d.grad[i];
    double a = 0.0;
    for (std::size_t k = 0; k < n; ++k) a += d.hess(i, k) * d.qd[k];
    d.psid[i] = -a;
  }
  return null_space_velocity(d.terms.J, d.terms.Jdot, d.psi.data(), d.psid.data(), d.qd.data(), d.null_space,
                             d.zeta.data(), d.zetad.data(), d.ste.data());
}

/// tau_cmd = -Theta - J^T coordination - Sigma (qd - zeta), eqs. (6), (7), with any task-space
/// coupling force `coordination` [N] (Phi P(e) for nP+D, a baseline scheme's own otherwise) and
/// -Theta = M zetadot + C zeta + G. Returns max_i |(M zetadot + C zeta)_i| [N m] (Remark 5).
inline double task_space_torque(SideData& d, const double* zeta, const double* zetad, const Vector& sigma,
                                bool gravity = true) {
  const std::size_t n = d.q.size(), z = d.coordination.size();
  double diss = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    double mz = 0.0;
    for (std::size_t a = 0; a < n; ++a) mz += d.terms.M(i, a) * zetad[a] + d.terms.C(i, a) * zeta[a];
    diss = std::max(diss, std::abs(mz));
    double jf = 0.0;
    for (std::size_t j = 0; j < z; ++j) jf += d.terms.J(j, i) * d.coordination[j];
    d.tau_cmd[i] = mz + (gravity ? d.terms.G[i] : 0.0) - jf - sigma[i] * (d.qd[i] - zeta[i]);
  }
  return diss;
}

/// Eq. (2): tau = S(tau_cmd), each joint clipped to +-B [N m].
inline void saturate(const Vector& torque_limit, SideData& d) {
  for (std::size_t i = 0; i < d.tau.size(); ++i) {
    const double b = torque_limit[i];
    double v = d.tau_cmd[i];
    if (v > b)
      v = b;
    else if (v < -b)
      v = -b;
    d.tau[i] = v;
  }
}

/// Eq. (7) at y against the peer's position `peer` [m] (ignored unless `coupled`): the error
/// (eq. 4), the remote's null-space velocity (eqs. 5, 45), the torque, its saturation (eq. 2)
/// and the side's force, into d. Returns the dissipation term of Remark 5 [N m].
inline double side_law(const SideModel& model, const LawGains& g, double t, const double* y, const double* peer,
                       bool coupled, SideData& d) {
  const std::size_t z = model.task_dim();
  side_terms(model, y, d);
  for (std::size_t j = 0; j < z; ++j) d.e[j] = coupled ? d.terms.X[j] - peer[j] : 0.0;
  const double* zeta = d.zero.data();
  const double* zetad = d.zero.data();
  if (model.is_remote) {
    remote_subtask(model, d);
    zeta = d.zeta.data();
    zetad = d.zetad.data();
  }
  for (std::size_t j = 0; j < z; ++j) d.coordination[j] = g.phi[j] * shape_value(g.shaping, g.b, g.width, d.e[j]);
  const double diss = task_space_torque(d, zeta, zetad, g.sigma, model.gravity_compensation);
  saturate(model.torque_limit, d);
  side_force(model, t, d);
  return diss;
}

/// The simulated robot: eq. (1) integrated by classical RK4 over h [s] with tau [N m] held, its
/// operator force or wall acting at every stage; y = [q, qd] is updated.
struct SimulatedPlant {
  SideModel model;
  SideData data;
  Vector k1, k2, k3, k4, ys;

  explicit SimulatedPlant(SideModel m)
      : model(std::move(m)), data(model), k1(2 * model.dof()), k2(2 * model.dof()), k3(2 * model.dof()),
        k4(2 * model.dof()), ys(2 * model.dof()) {
    model.check();
  }

  void rhs(double t, const double* y, const double* tau, double* dy) {
    side_terms(model, y, data);
    side_force(model, t, data);
    plant_acceleration(model, tau, data, dy);
  }

  void step(double t, double h, double* y, const double* tau) {
    const std::size_t m = 2 * model.dof();
    rhs(t, y, tau, k1.data());
    for (std::size_t a = 0; a < m; ++a) ys[a] = y[a] + 0.5 * h * k1[a];
    rhs(t + 0.5 * h, ys.data(), tau, k2.data());
    for (std::size_t a = 0; a < m; ++a) ys[a] = y[a] + 0.5 * h * k2[a];
    rhs(t + 0.5 * h, ys.data(), tau, k3.data());
    for (std::size_t a = 0; a < m; ++a) ys[a] = y[a] + h * k3[a];
    rhs(t + h, ys.data(), tau, k4.data());
    for (std::size_t a = 0; a < m; ++a) y[a] = y[a] + h / 6.0 * (k1[a] + 2.0 * k2[a] + 2.0 * k3[a] + k4[a]);
  }
};

/// The law of one side (eq. 7), with its gains and the outputs of its last evaluation.
struct SideLaw {
  SideModel model;
  LawGains gains;
  SideData data;

  SideLaw(SideModel m, LawGains g) : model(std::move(m)), gains(std::move(g)), data(model) {
    model.check();
    if (gains.phi.size() != model.task_dim() || gains.sigma.size() != model.dof())
      throw std::invalid_argument("gains: expected phi per task axis and sigma per joint");
  }

  double outputs(double t, const double* y, const double* peer, bool coupled) {
    return side_law(model, gains, t, y, peer, coupled, data);
  }
};

}  // namespace bilateral

namespace bilateral {

/// One tick of a live side on its simulated robot, in one call: the law at the state
/// against the peer's position (none: uncoupled, the watchdog's safe mode), coupled the passivity
/// observer (and TDPA's damper), the torque held over h [s] on the robot, the law again at the
/// new state. The same sequence as bilateral.live.side.Side.step.
struct SideTick {
  SideLaw* law;
  SimulatedPlant* plant;
  PassivityObserver observer;
  double h;
  Vector tau_held;

  SideTick(SideLaw* l, SimulatedPlant* p, double step, bool tdpa, double energy_margin, double start_energy)
      : law(l), plant(p), observer(tdpa, energy_margin, start_energy), h(step), tau_held(l->model.dof()) {
    if (!(h > 0.0) || !std::isfinite(h)) throw std::invalid_argument("h: expected a finite tick > 0 [s]");
    if (plant->model.dof() != law->model.dof())
      throw std::invalid_argument("the law and the simulated robot must have the same joints");
  }

  void step(double t, double* y_side, double* y_plant, const double* peer, bool coupled, bool has_peer_energy,
            double peer_energy) {
    const std::size_t m = 2 * law->model.dof();
    law->outputs(t, y_side, peer, coupled);
    if (coupled) observer.step(h, law->model.torque_limit, law->data, has_peer_energy, peer_energy);
    tau_held = law->data.tau;
    plant->step(t, h, y_plant, tau_held.data());
    for (std::size_t a = 0; a < m; ++a) y_side[a] = y_plant[a];
    law->outputs(t + h, y_side, peer, coupled);
  }
};

}  // namespace bilateral
