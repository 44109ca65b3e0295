// The offline closed loop of two planar chains coupled over the delayed channel: the right-hand
// side of y' = f(t, y) (eqs. 1, 2, 4, 5, 7 and the Lyapunov-Krasovskii quadratures of
// eqs. 15-18) with every controller kind of law/controller.hpp, and one recorded row. Each robot
// is a Side (side.hpp) with its model and data; the channel is the two delay profiles and the
// delay line. The same arithmetic as bilateral.sim.kernel (closed_loop_rhs, record_row): a
// differential test holds them together.
//
// State y = [q_l (n), qd_l (n), q_r (m), qd_r (m), E_op, E_env, W_l, W1_l, W_r, W1_r], then the
// baseline schemes' [X_rd (z), U_l (z), V_r (z)] and the two-port's [E_ch, E_in_l, E_out_l, E_in_r,
// E_out_r]: both robots (eq. 1) and the quadratures of the Lyapunov-Krasovskii functional,
// E_op = int -Xd_l . F_op and E_env = int -Xd_r . F_env (V2, eq. 16), W_k = int w_k and
// W1_k = int t w_k with w_k = Xd_k^T Phi P(Xd_k) (V4, eq. 18). The delay line keeps at every grid
// time [X_l, X_r, W_l, W1_l, W_r, W1_r], then [q_l, q_r, U_l, V_r, E_in_l, E_in_r], with their exact
// time derivatives (channel/delay_line.hpp).
//
// The flat arrays (the state y, the delay line's columns, the outputs aux and a recorded row)
// keep the layouts of bilateral.sim.layout: its tables are evaluated in Python for the run's
// (n, m, z) and passed in as offsets, read here by slot name (the enums below follow the
// tables' order, which a test checks).
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include "channel/delay.hpp"
#include "channel/delay_line.hpp"
#include "law/controller.hpp"
#include "side.hpp"

namespace bilateral {

enum StateSlot : std::size_t {
  s_local_q, s_local_qd, s_remote_q, s_remote_qd, s_E_op, s_E_env, s_local_W, s_remote_W, s_wave_target, s_wave_sent,
  s_port_energy, kStateSlots
};
enum HistorySlot : std::size_t {
  h_local_position, h_remote_position, h_local_W, h_remote_W, h_local_joint_q, h_remote_joint_q, h_wave_sent,
  h_energy_in, kHistorySlots
};
enum AuxSlot : std::size_t {
  a_local_tau, a_remote_tau, a_local_tau_cmd, a_remote_tau_cmd, a_ste, a_operator_force, a_env_force, a_d_forward,
  a_d_backward, a_coordination_force, a_penetration, a_dissipation_remote, a_local_manip_det, a_remote_manip_det,
  a_channel_energy, a_observed_energy_local, a_observed_energy_remote, a_lyapunov_v1, a_lyapunov_v3, kAuxSlots
};
enum RowSlot : std::size_t {
  r_t, r_local_q, r_local_qd, r_local_position, r_remote_q, r_remote_qd, r_remote_position, r_local_tau,
  r_remote_tau, r_local_tau_cmd, r_remote_tau_cmd, r_ste, r_operator_force, r_env_force, r_d_forward, r_d_backward,
  r_coordination_force, r_penetration, r_dissipation_remote, r_local_manip_det, r_remote_manip_det,
  r_channel_energy, r_observed_energy_local, r_observed_energy_remote, r_lyapunov, r_lyapunov_v1, r_lyapunov_v2,
  r_lyapunov_v3, r_lyapunov_v4, kRowSlots
};

/// The names of the enums above, in order (checked against bilateral.sim.layout's tables).
inline std::vector<std::string> state_slot_names() {
  return {"local_q", "local_qd", "remote_q", "remote_qd", "E_op", "E_env", "local_W", "remote_W", "wave_target",
          "wave_sent", "port_energy"};
}
inline std::vector<std::string> history_slot_names() {
  return {"local_position", "remote_position", "local_W", "remote_W", "local_joint_q", "remote_joint_q",
          "wave_sent", "energy_in"};
}
inline std::vector<std::string> aux_slot_names() {
  return {"local_tau", "remote_tau", "local_tau_cmd", "remote_tau_cmd", "ste", "operator_force", "env_force",
          "d_forward", "d_backward", "coordination_force", "penetration", "dissipation_remote", "local_manip_det",
          "remote_manip_det", "channel_energy", "observed_energy_local", "observed_energy_remote", "lyapunov_v1",
          "lyapunov_v3"};
}
inline std::vector<std::string> row_slot_names() {
  return {"t", "local_q", "local_qd", "local_position", "remote_q", "remote_qd", "remote_position", "local_tau",
          "remote_tau", "local_tau_cmd", "remote_tau_cmd", "ste", "operator_force", "env_force", "d_forward",
          "d_backward", "coordination_force", "penetration", "dissipation_remote", "local_manip_det",
          "remote_manip_det", "channel_energy", "observed_energy_local", "observed_energy_remote", "lyapunov",
          "lyapunov_v1", "lyapunov_v2", "lyapunov_v3", "lyapunov_v4"};
}

/// The first index of every slot of the four layouts, then each buffer's length.
struct Layouts {
  std::vector<std::size_t> state, history, aux, row;

  void check(std::size_t n, std::size_t m, std::size_t z) const {
    auto expect = [](const std::vector<std::size_t>& v, std::size_t slots, const char* what) {
      if (v.size() != slots + 1)
        throw std::invalid_argument(std::string(what) + " offsets: expected " + std::to_string(slots + 1) +
                                    " entries, got " + std::to_string(v.size()));
      for (std::size_t k = 1; k < v.size(); ++k)
        if (v[k] < v[k - 1]) throw std::invalid_argument(std::string(what) + " offsets: expected non-decreasing");
    };
    expect(state, kStateSlots, "state");
    expect(history, kHistorySlots, "history");
    expect(aux, kAuxSlots, "aux");
    expect(row, kRowSlots, "row");
    auto width = [](const std::vector<std::size_t>& v, std::size_t slot) { return v[slot + 1] - v[slot]; };
    if (width(state, s_local_q) != n || width(state, s_remote_q) != m || width(history, h_local_position) != z ||
        width(state, s_wave_sent) != 2 * z || width(state, s_port_energy) != 5 ||
        width(history, h_local_joint_q) != n || width(history, h_remote_joint_q) != m ||
        width(aux, a_local_tau) != n || width(aux, a_remote_tau) != m || width(row, r_local_q) != n ||
        width(row, r_remote_q) != m)
      throw std::invalid_argument("layouts: the offsets are not those of this run's (n, m, z)");
  }
};

/// The run's statuses (bilateral.sim.kernel.STATUS_*).
enum Status { running = 0, finished = 1, nonfinite = 2, exploded = 3, step_too_small = 4, needs_room = 5 };

/// The closed loop's model (the two sides, the law's gains, the controller, the channel and the
/// limits) and the data of one right-hand side; planar chains or kinematic trees, in a task space
/// of z = 2 or 3 axes.
struct ClosedLoop {
  SideModel local, remote;
  LawGains local_gains, remote_gains;  // phi, shaping and b shared; sigma per side
  Controller controller;
  DelayProfile forward, backward;   // d_l(t): local -> remote, d_r(t): remote -> local
  double dmax_forward, dmax_backward;  // the profiles' bounds over the run [s] (V4, eq. 18)
  double rate_limit;                   // a joint rate above it [rad/s] stops the run as diverged
  Layouts at;

  std::size_t n, m, z, ny, columns;
  SideData l, r;
  RobotTerms tip;  // the remote end effector at a step's end (contact events of a tree)
  Vector delayed_position, rates, delayed_joints, aux, buf;

  ClosedLoop(SideModel local_model, SideModel remote_model, LawGains lg, LawGains rg, Controller c,
                   DelayProfile fwd, DelayProfile bwd, double dmax_f, double dmax_b, double rate, Layouts layouts)
      : local(std::move(local_model)), remote(std::move(remote_model)), local_gains(std::move(lg)),
        remote_gains(std::move(rg)), controller(c), forward(std::move(fwd)), backward(std::move(bwd)),
        dmax_forward(dmax_f), dmax_backward(dmax_b), rate_limit(rate), at(std::move(layouts)), n(local.dof()),
        m(remote.dof()), z(local.task_dim()), ny(0), columns(0), l(local), r(remote),
        tip(m, z, remote.robot.kind == RobotKind::tree), delayed_position(z), rates(3 * z + 5), delayed_joints(n + m),
        buf(z) {
    if (local.is_remote || !remote.is_remote) throw std::invalid_argument("sides: expected a local and a remote model");
    local.check();
    remote.check();
    if (remote.task_dim() != z) throw std::invalid_argument("sides: expected the same task axes on both sides");
    if (!local.gravity_compensation || !remote.gravity_compensation)
      throw std::invalid_argument("sides: offline the law compensates gravity (gravity_compensation = false is for a "
                                  "live robot that adds it itself)");
    at.check(n, m, z);
    if (local_gains.phi.size() != z || remote_gains.phi.size() != z || local_gains.sigma.size() != n ||
        remote_gains.sigma.size() != m)
      throw std::invalid_argument("gains: expected phi per task axis and sigma per joint of each side");
    if (!(rate_limit > 0.0)) throw std::invalid_argument("rate_limit: expected > 0 [rad/s]");
    ny = at.state[kStateSlots];
    columns = at.history[kHistorySlots];
    aux.assign(at.aux[kAuxSlots], 0.0);
  }

  std::size_t so(StateSlot s) const { return at.state[s]; }
  std::size_t ho(HistorySlot s) const { return at.history[s]; }
  std::size_t ao(AuxSlot s) const { return at.aux[s]; }

  /// The baseline schemes' and the observers' delay-line columns at grid index nstep: the joint
  /// angles with their rates, the sent wave integrals and the input energies. The derivatives of
  /// the last two are known only once the controllers ran; until then they hold the previous
  /// grid time's (read only by a delay shorter than the step).
  void store_baseline_history(const double* y, std::size_t nstep, DelayLine& line) {
    const std::size_t h_in = ho(h_energy_in), y_E = so(s_port_energy);
    line.value_at(nstep, h_in) = y[y_E + 1];
    line.value_at(nstep, h_in + 1) = y[y_E + 3];
    const std::size_t prev = nstep > 0 ? nstep - 1 : 0;
    line.rate_at(nstep, h_in) = line.rate_at(prev, h_in);
    line.rate_at(nstep, h_in + 1) = line.rate_at(prev, h_in + 1);
    if (controller.kind == ControllerKind::npd) return;
    for (std::size_t i = 0; i < n; ++i) {
      line.value_at(nstep, ho(h_local_joint_q) + i) = l.q[i];
      line.rate_at(nstep, ho(h_local_joint_q) + i) = l.qd[i];
    }
    for (std::size_t i = 0; i < m; ++i) {
      line.value_at(nstep, ho(h_remote_joint_q) + i) = r.q[i];
      line.rate_at(nstep, ho(h_remote_joint_q) + i) = r.qd[i];
    }
    const std::size_t h_ws = ho(h_wave_sent), y_ws = so(s_wave_sent);
    for (std::size_t c = 0; c < 2 * z; ++c) {
      line.value_at(nstep, h_ws + c) = y[y_ws + c];
      line.rate_at(nstep, h_ws + c) = line.rate_at(prev, h_ws + c);
    }
  }

  /// The torques of a baseline scheme into l.tau_cmd, r.tau_cmd, their task-space coupling forces
  /// into the sides' coordination, the wave scheme's state rates into rates[0 .. 3z) and, with
  /// store, the sent waves' derivatives into the delay line. Returns the ports' powers [W] and the
  /// remote side's Remark 5 term.
  void baseline_torques(double t, const double* y, std::size_t nstep, bool store, DelayLine& line, double d_f,
                        double d_b, double& p_l, double& p_r, double& diss) {
    for (std::size_t a = 0; a < 3 * z; ++a) rates[a] = 0.0;
    p_l = 0.0;
    p_r = 0.0;
    diss = 0.0;
    const Controller& c = controller;
    if (c.kind == ControllerKind::pd_joint) {
      // tau_k = G_k - K (q_k - q_peer(t - d)) - B_k qd_k, every joint coupled
      double* dj = delayed_joints.data();
      line.delayed(nstep, t - d_b, ho(h_remote_joint_q), m, dj);
      for (std::size_t i = 0; i < n; ++i) {
        const double f = c.joint_kp * (l.q[i] - dj[i]);
        l.tau_cmd[i] = l.terms.G[i] - f - local_gains.sigma[i] * l.qd[i];
        p_l += l.qd[i] * f;
      }
      line.delayed(nstep, t - d_f, ho(h_local_joint_q), n, dj);
      for (std::size_t i = 0; i < m; ++i) {
        const double f = c.joint_kp * (r.q[i] - dj[i]);
        r.tau_cmd[i] = r.terms.G[i] - f - remote_gains.sigma[i] * r.qd[i];
        p_r += r.qd[i] * f;
      }
      for (std::size_t j = 0; j < z; ++j) l.coordination[j] = r.coordination[j] = 0.0;
      return;
    }
    if (c.kind == ControllerKind::wave) {
      double s_b = 1.0, s_f = 1.0;
      if (c.wave_scaling) {  // u_r(t) = sqrt(1 - d_l'(t)) u_l(t - d_l(t))
        s_b = std::sqrt(std::max(1.0 - backward.rate(t), 0.0));
        s_f = std::sqrt(std::max(1.0 - forward.rate(t), 0.0));
      }
      const std::size_t h_ws = ho(h_wave_sent), y_target = so(s_wave_target);
      // a delay shorter than the last step reads the waves being computed now: at a stored grid
      // time the two ends are then evaluated twice (a fixed-point correction)
      int passes = 1;
      if (store && nstep > 0 && std::min(d_f, d_b) < t - line.t_grid[nstep - 1]) passes = 2;
      for (int pass = 0; pass < passes; ++pass) {
        p_l = 0.0;
        p_r = 0.0;
        line.rate(nstep, t - d_b, h_ws + z, z, buf.data());  // v_r(t - d_r)
        for (std::size_t j = 0; j < z; ++j) {
          double F, u;
          wave_local(c.wave_impedance, l.Xdot[j], s_b * buf[j], F, u);
          l.coordination[j] = F;  // the robot feels -F
          rates[z + j] = u;
          p_l += l.Xdot[j] * F;
          if (store) line.rate_at(nstep, h_ws + j) = u;
        }
        line.rate(nstep, t - d_f, h_ws, z, buf.data());  // u_l(t - d_l)
        for (std::size_t j = 0; j < z; ++j) {
          const double X_rd = y[y_target + j];
          double F, xd_cmd, v;
          wave_remote(c.wave_impedance, c.remote_kp, c.remote_kd, s_f * buf[j], r.Xdot[j], X_rd - r.terms.X[j], F,
                      xd_cmd, v);
          r.coordination[j] = -F;  // the PD's force on the robot
          // the drift correction: the command drawn to X_l(t - d_l) = X_r - e_r at drift_gain
          const double xd_target = xd_cmd + c.drift_gain * (r.terms.X[j] - r.e[j] - X_rd);
          rates[j] = xd_target;
          rates[2 * z + j] = v;
          p_r -= xd_target * F;  // the channel's remote port is (Xd_rd, F)
          if (store) line.rate_at(nstep, h_ws + z + j) = v;
        }
      }
    } else {  // tdpa: the coupling of eq. (7), observed and damped
      for (std::size_t j = 0; j < z; ++j) {
        l.coordination[j] = local_gains.phi[j] * shape_value(local_gains.shaping, local_gains.b, local_gains.width, l.e[j]);
        r.coordination[j] = local_gains.phi[j] * shape_value(local_gains.shaping, local_gains.b, local_gains.width, r.e[j]);
        p_l += l.Xdot[j] * l.coordination[j];
        p_r += r.Xdot[j] * r.coordination[j];
      }
      const std::size_t h_in = ho(h_energy_in), y_E = so(s_port_energy);
      for (int side = 0; side < 2; ++side) {
        const double p = side == 0 ? p_l : p_r;
        if (!(p < 0.0)) continue;
        // W_l = E_in_r(t - d_r) - E_out_l(t), W_r = E_in_l(t - d_l) - E_out_r(t)
        const double s = side == 0 ? t - d_b : t - d_f;
        line.delayed(nstep, s, h_in + 1 - side, 1, buf.data());
        const double W = buf[0] - y[y_E + 2 + 2 * side];
        const double g = passivity_gate(W, c.energy_margin);
        SideData& d = side == 0 ? l : r;
        double v2 = 0.0;
        for (std::size_t j = 0; j < z; ++j) v2 += d.Xdot[j] * d.Xdot[j];
        if (v2 > 0.0 && g < 1.0) {
          const double alpha = (1.0 - g) * (-p) / v2;  // the variable damper [N s/m]
          for (std::size_t j = 0; j < z; ++j) d.coordination[j] += alpha * d.Xdot[j];
          if (side == 0)
            p_l = g * p;
          else
            p_r = g * p;
        }
      }
    }
    task_space_torque(l, l.zero.data(), l.zero.data(), local_gains.sigma);
    diss = task_space_torque(r, r.zeta.data(), r.zetad.data(), remote_gains.sigma);
  }

  /// V1 (eq. 15) and V3 (eq. 17) into aux from the data of the last right-hand side [J].
  void lyapunov_v1_v3() {
    double v1 = 0.0;
    for (std::size_t i = 0; i < n; ++i)
      for (std::size_t k = 0; k < n; ++k) v1 += 0.5 * l.qd[i] * l.terms.M(i, k) * l.qd[k];
    for (std::size_t i = 0; i < m; ++i)
      for (std::size_t k = 0; k < m; ++k) v1 += 0.5 * (r.qd[i] - r.zeta[i]) * r.terms.M(i, k) * (r.qd[k] - r.zeta[k]);
    double v3 = 0.0;
    for (std::size_t j = 0; j < z; ++j)
      v3 += local_gains.phi[j] * shape_integral(local_gains.shaping, local_gains.b, local_gains.width, l.terms.X[j] - r.terms.X[j]);
    aux[ao(a_lyapunov_v1)] = v1;
    aux[ao(a_lyapunov_v3)] = v3;
  }

  /// The right-hand side dy at (t, y); nstep is the last grid index whose history is known and,
  /// with store, the transmitted signals of y are first written to the delay line at nstep (the
  /// first RK4 stage is evaluated at the grid time). The outputs go to aux.
  void rhs(double t, const double* y, double* dy, std::size_t nstep, bool store, DelayLine& line) {
    // both robots' terms (eqs. 1, 3), Xdot = J qd
    side_terms(local, y + so(s_local_q), l);
    side_terms(remote, y + so(s_remote_q), r);
    // the V4 integrands w_k = Xd_k^T Phi P(Xd_k) (eq. 18)
    double wl = 0.0, wr = 0.0;
    for (std::size_t j = 0; j < z; ++j) {
      wl += local_gains.phi[j] * l.Xdot[j] * shape_value(local_gains.shaping, local_gains.b, local_gains.width, l.Xdot[j]);
      wr += local_gains.phi[j] * r.Xdot[j] * shape_value(local_gains.shaping, local_gains.b, local_gains.width, r.Xdot[j]);
    }
    const std::size_t h_Xl = ho(h_local_position), h_Xr = ho(h_remote_position);
    if (store) {
      for (std::size_t j = 0; j < z; ++j) {
        line.value_at(nstep, h_Xl + j) = l.terms.X[j];
        line.rate_at(nstep, h_Xl + j) = l.Xdot[j];
        line.value_at(nstep, h_Xr + j) = r.terms.X[j];
        line.rate_at(nstep, h_Xr + j) = r.Xdot[j];
      }
      const std::size_t y_Wl = so(s_local_W), y_Wr = so(s_remote_W), h_Wl = ho(h_local_W), h_Wr = ho(h_remote_W);
      line.value_at(nstep, h_Wl) = y[y_Wl];
      line.rate_at(nstep, h_Wl) = wl;
      line.value_at(nstep, h_Wl + 1) = y[y_Wl + 1];
      line.rate_at(nstep, h_Wl + 1) = t * wl;
      line.value_at(nstep, h_Wr) = y[y_Wr];
      line.rate_at(nstep, h_Wr) = wr;
      line.value_at(nstep, h_Wr + 1) = y[y_Wr + 1];
      line.rate_at(nstep, h_Wr + 1) = t * wr;
      store_baseline_history(y, nstep, line);
    }
    // delays and errors, eq. (4)
    const double d_f = forward.value(t), d_b = backward.value(t);
    double* xdel = delayed_position.data();
    line.delayed(nstep, t - d_b, h_Xr, z, xdel);  // X_r(t - d_r)
    for (std::size_t j = 0; j < z; ++j) l.e[j] = l.terms.X[j] - xdel[j];
    line.delayed(nstep, t - d_f, h_Xl, z, xdel);  // X_l(t - d_l)
    for (std::size_t j = 0; j < z; ++j) r.e[j] = r.terms.X[j] - xdel[j];
    // the remote sub-task, eqs. (5), (45)
    const double det_r = remote_subtask(remote, r);
    // the controllers, eq. (7) or a baseline scheme, then saturation, eq. (2)
    double p_l = 0.0, p_r = 0.0, diss = 0.0;
    if (controller.kind == ControllerKind::npd) {
      for (std::size_t j = 0; j < z; ++j) {
        l.coordination[j] = local_gains.phi[j] * shape_value(local_gains.shaping, local_gains.b, local_gains.width, l.e[j]);
      }
      task_space_torque(l, l.zero.data(), l.zero.data(), local_gains.sigma);
      for (std::size_t j = 0; j < z; ++j) {
        r.coordination[j] = remote_gains.phi[j] * shape_value(remote_gains.shaping, remote_gains.b, remote_gains.width, r.e[j]);
      }
      diss = task_space_torque(r, r.zeta.data(), r.zetad.data(), remote_gains.sigma);
      for (std::size_t a = 0; a < 3 * z; ++a) rates[a] = 0.0;
      for (std::size_t j = 0; j < z; ++j) {
        p_l += l.Xdot[j] * l.coordination[j];
        p_r += r.Xdot[j] * r.coordination[j];
      }
    } else {
      baseline_torques(t, y, nstep, store, line, d_f, d_b, p_l, p_r, diss);
    }
    port_energy_rates(t, y, nstep, store, line, p_l, p_r, d_f, d_b);
    saturate(local.torque_limit, l);
    saturate(remote.torque_limit, r);
    // the operator's force and the wall
    for (std::size_t j = 0; j < z; ++j) l.F[j] = local.operator_force[j].value(t);
    double pen = 0.0;
    if (remote.environment == Environment::wall) {
      pen = wall_force(remote.environment_params, r.terms.X.data(), r.Xdot.data(), z, r.F.data());
    } else {
      for (std::size_t j = 0; j < z; ++j) r.F[j] = 0.0;
    }
    // the dynamics, eq. (1), and the quadratures
    plant_acceleration(local, l.tau.data(), l, dy + so(s_local_q));
    plant_acceleration(remote, r.tau.data(), r, dy + so(s_remote_q));
    double pop = 0.0, penv = 0.0;
    for (std::size_t j = 0; j < z; ++j) {
      pop += l.Xdot[j] * l.F[j];
      penv += r.Xdot[j] * r.F[j];
    }
    dy[so(s_E_op)] = -pop;
    dy[so(s_E_env)] = -penv;
    dy[so(s_local_W)] = wl;
    dy[so(s_local_W) + 1] = t * wl;
    dy[so(s_remote_W)] = wr;
    dy[so(s_remote_W) + 1] = t * wr;
    std::copy(rates.begin(), rates.end(), dy + so(s_wave_target));  // wave_target, wave_sent, port_energy
    // outputs
    double* ax = aux.data();
    std::copy(l.tau.begin(), l.tau.end(), ax + ao(a_local_tau));
    std::copy(r.tau.begin(), r.tau.end(), ax + ao(a_remote_tau));
    std::copy(l.tau_cmd.begin(), l.tau_cmd.end(), ax + ao(a_local_tau_cmd));
    std::copy(r.tau_cmd.begin(), r.tau_cmd.end(), ax + ao(a_remote_tau_cmd));
    std::copy(r.ste.begin(), r.ste.end(), ax + ao(a_ste));
    std::copy(l.F.begin(), l.F.end(), ax + ao(a_operator_force));
    std::copy(r.F.begin(), r.F.end(), ax + ao(a_env_force));
    ax[ao(a_d_forward)] = d_f;
    ax[ao(a_d_backward)] = d_b;
    std::copy(r.coordination.begin(), r.coordination.end(), ax + ao(a_coordination_force));
    ax[ao(a_penetration)] = pen;
    ax[ao(a_dissipation_remote)] = diss;
    ax[ao(a_local_manip_det)] = gram_determinant(l.terms.J);
    ax[ao(a_remote_manip_det)] = det_r;
    if (store) lyapunov_v1_v3();
  }

  /// det(J J^T) of a 2 x n or 3 x n Jacobian [m^4] or [m^6].
  static double gram_determinant(const Matrix& J) {
    double g00 = 0.0, g01 = 0.0, g02 = 0.0, g11 = 0.0, g12 = 0.0, g22 = 0.0;
    const bool three = J.rows == 3;
    for (std::size_t i = 0; i < J.cols; ++i) {
      g00 += J(0, i) * J(0, i);
      g01 += J(0, i) * J(1, i);
      g11 += J(1, i) * J(1, i);
      if (three) {
        g02 += J(0, i) * J(2, i);
        g12 += J(1, i) * J(2, i);
        g22 += J(2, i) * J(2, i);
      }
    }
    if (!three) return g00 * g11 - g01 * g01;
    return (g00 * (g11 * g22 - g12 * g12) - g01 * (g01 * g22 - g12 * g02) + g02 * (g01 * g12 - g11 * g02));
  }

  /// The two-port's energy bookkeeping, every scheme: the rates of [E_ch, E_in_l, E_out_l,
  /// E_in_r, E_out_r] into rates[3z ..) from the port powers [W]; with store the input powers
  /// into the delay line and the observed energies into aux.
  void port_energy_rates(double t, const double* y, std::size_t nstep, bool store, DelayLine& line, double p_l,
                         double p_r, double d_f, double d_b) {
    const std::size_t e0 = rates.size() - 5;
    rates[e0] = p_l + p_r;
    rates[e0 + 1] = std::max(p_l, 0.0);
    rates[e0 + 2] = std::max(-p_l, 0.0);
    rates[e0 + 3] = std::max(p_r, 0.0);
    rates[e0 + 4] = std::max(-p_r, 0.0);
    if (!store) return;
    const std::size_t h_in = ho(h_energy_in);
    line.rate_at(nstep, h_in) = rates[e0 + 1];
    line.rate_at(nstep, h_in + 1) = rates[e0 + 3];
    observed_energies(t, y, nstep, line, d_f, d_b);
  }

  /// The outputs channel_energy and the observed energies E_in,r(t - d_r) - E_out,l(t),
  /// E_in,l(t - d_l) - E_out,r(t) [J] into aux.
  void observed_energies(double t, const double* y, std::size_t nstep, const DelayLine& line, double d_f,
                         double d_b) {
    const std::size_t h_in = ho(h_energy_in), y_E = so(s_port_energy);
    aux[ao(a_channel_energy)] = y[y_E];
    line.delayed(nstep, t - d_b, h_in + 1, 1, buf.data());
    aux[ao(a_observed_energy_local)] = buf[0] - y[y_E + 2];
    line.delayed(nstep, t - d_f, h_in, 1, buf.data());
    aux[ao(a_observed_energy_remote)] = buf[0] - y[y_E + 4];
  }

  /// One recorded row from the state y and the outputs of the right-hand side at t, with
  /// V = V1 + V2 + V3 + V4 (eqs. 15-18).
  void record_row(double t, std::size_t i, const double* y, double* row, const DelayLine& line) {
    record_row(t, i, y, row, line, aux.data(), l.terms.X.data(), r.terms.X.data());
  }

  /// The same from given outputs ax (an aux) and end-effector positions lX, rX [m].
  void record_row(double t, std::size_t i, const double* y, double* row, const DelayLine& line, const double* ax,
                  const double* lX, const double* rX) {
    const auto& ro = at.row;
    row[ro[r_t]] = t;
    std::copy(y + so(s_local_q), y + so(s_local_q) + n, row + ro[r_local_q]);
    std::copy(y + so(s_local_qd), y + so(s_local_qd) + n, row + ro[r_local_qd]);
    std::copy(lX, lX + z, row + ro[r_local_position]);
    std::copy(y + so(s_remote_q), y + so(s_remote_q) + m, row + ro[r_remote_q]);
    std::copy(y + so(s_remote_qd), y + so(s_remote_qd) + m, row + ro[r_remote_qd]);
    std::copy(rX, rX + z, row + ro[r_remote_position]);
    // V4, eq. (18): 2 (W1_k(t) - W1_k(t - d) - (t - d) (W_k(t) - W_k(t - d))), d the bound of the
    // channel each side's signal travels
    double v4 = 0.0, w[2];
    for (int side = 0; side < 2; ++side) {
      const double d = side == 0 ? dmax_forward : dmax_backward;
      const std::size_t h_W = side == 0 ? ho(h_local_W) : ho(h_remote_W);
      const std::size_t y_W = side == 0 ? so(s_local_W) : so(s_remote_W);
      line.delayed(i, t - d, h_W, 2, w);
      v4 += 2.0 * (y[y_W + 1] - w[1] - (t - d) * (y[y_W] - w[0]));
    }
    const double v1 = ax[ao(a_lyapunov_v1)], v3 = ax[ao(a_lyapunov_v3)];
    const double v2 = y[so(s_E_op)] + y[so(s_E_env)];
    // the recorded outputs lead aux and follow the positions in a row, in one order
    std::copy(ax + ao(a_local_tau), ax + ao(a_lyapunov_v1), row + ro[r_local_tau]);
    row[ro[r_lyapunov]] = v1 + v2 + v3 + v4;
    row[ro[r_lyapunov_v1]] = v1;
    row[ro[r_lyapunov_v2]] = v2;
    row[ro[r_lyapunov_v3]] = v3;
    row[ro[r_lyapunov_v4]] = v4;
  }

  /// running, or nonfinite when y is not finite, or exploded when a joint rate exceeds rate_limit.
  Status divergence(const double* y) const {
    for (std::size_t a = 0; a < ny; ++a)
      if (!std::isfinite(y[a])) return Status::nonfinite;
    for (std::size_t a = 0; a < n; ++a)
      if (std::abs(y[so(s_local_qd) + a]) > rate_limit) return Status::exploded;
    for (std::size_t a = 0; a < m; ++a)
      if (std::abs(y[so(s_remote_qd) + a]) > rate_limit) return Status::exploded;
    return Status::running;
  }

  /// The wall penetration position - n . X_r [m] and its rate -n . Xdot_r [m/s] at the state y.
  void tip_penetration(const double* y, double& pen, double& pend) {
    const Vector& e = remote.environment_params;
    if (remote.robot.kind == RobotKind::planar) {  // the tip in closed form
      const PlanarModel& g = remote.robot.planar;
      double th = 0.0, om = 0.0, x = 0.0, yy = 0.0, vx = 0.0, vy = 0.0;
      for (std::size_t a = 0; a < m; ++a) {
        th += y[so(s_remote_q) + a];
        om += y[so(s_remote_qd) + a];
        const double L = g.length[a], c = std::cos(th), s = std::sin(th);
        x += L * c;
        yy += L * s;
        vx -= L * s * om;
        vy += L * c * om;
      }
      pen = e[0] - (e[1] * x + e[2] * yy);
      pend = -(e[1] * vx + e[2] * vy);
      return;
    }
    const double* q = y + so(s_remote_q);
    const double* qd = y + so(s_remote_qd);
    robot_terms(remote.robot, q, qd, tip);
    double nx = 0.0, nv = 0.0;
    for (std::size_t j = 0; j < z; ++j) {
      double xd = 0.0;
      for (std::size_t i = 0; i < m; ++i) xd += tip.J(j, i) * qd[i];
      nx += e[1 + j] * tip.X[j];
      nv += e[1 + j] * xd;
    }
    pen = e[0] - nx;
    pend = -nv;
  }
};

}  // namespace bilateral
