// The sampled time-domain passivity approach of a live side (Ryu, Artigas & Preusche 2010,
// eqs. 10-12): the port's input and output energies, the observer W and, for a TDPA side, the
// passivity controller. Its law is the offline closed loop's (closed_loop.hpp, the tdpa branch of
// baseline_torques): with the observer W = E_in,peer - E_out [J] and the port power
// p = Xdot . coordination < 0 [W], the output is let through at the gate g = passivity_gate(W,
// eps) and the rest damped, alpha = (1 - g)(-p) / |Xdot|^2 [N s/m]; so at a common state a live
// side and the offline loop command the same torque, the energy margin eps included. A sampled
// loop adds the one guarantee the continuous law does not need: the energy let out in a tick never
// exceeds max(W, 0), so W stays >= 0 at every tick (the damper is raised to what makes it 0).
#pragma once

#include <algorithm>

#include "../matrix.hpp"
#include "controller.hpp"

namespace bilateral {

/// The observer's state [J] and its damper of the last tick [N s/m], in one vector (the view a
/// Python side reads): energy_in, energy_out, peer_energy_in, observed, damper.
struct PassivityObserver {
  enum Slot { energy_in = 0, energy_out = 1, peer_energy_in = 2, observed = 3, damper = 4 };
  Vector state = Vector(5, 0.0);
  bool control = false;  // the passivity controller acts (controller.kind = "tdpa")
  double margin = 0.0;   // eps [J] (controller.energy_margin)

  PassivityObserver(bool acts, double energy_margin, double start) : control(acts), margin(energy_margin) {
    state[energy_in] = start;
    state[peer_energy_in] = start;
    state[observed] = start;
  }

  /// One tick of h [s] after the law filled Xdot, coordination, J and the torques of `d`; the
  /// peer's newest input energy [J] when `has_peer_energy`. With the damper acting the torque is
  /// saturated again within `torque_limit` (eq. 2).
  template <class Data>
  void step(double h, const Vector& torque_limit, Data& d, bool has_peer_energy, double peer_energy) {
    double* s = state.data();
    if (has_peer_energy) s[peer_energy_in] = peer_energy;
    const std::size_t z = d.Xdot.size(), n = d.tau.size();
    double p = 0.0, v2 = 0.0;
    for (std::size_t j = 0; j < z; ++j) {
      p += d.Xdot[j] * d.coordination[j];
      v2 += d.Xdot[j] * d.Xdot[j];
    }
    const double W = s[peer_energy_in] - s[energy_out];  // before this tick's output
    s[damper] = 0.0;
    if (control && p < 0.0 && v2 > 0.0) {
      double alpha = 0.0;
      const double g = passivity_gate(W, margin);
      if (g < 1.0) alpha = (1.0 - g) * (-p) / v2;  // the continuous law
      const double allowed = std::max(W, 0.0);     // the sampled guarantee: out <= max(W, 0)
      const double out = -(p + alpha * v2) * h;
      if (out > allowed) alpha += (out - allowed) / (h * v2);
      if (alpha > 0.0) {
        s[damper] = alpha;
        for (std::size_t j = 0; j < z; ++j) d.coordination[j] += alpha * d.Xdot[j];
        for (std::size_t i = 0; i < n; ++i) {
          double jtx = 0.0;
          for (std::size_t j = 0; j < z; ++j) jtx += d.terms.J(j, i) * d.Xdot[j];
          d.tau_cmd[i] -= alpha * jtx;
          d.tau[i] = std::clamp(d.tau_cmd[i], -torque_limit[i], torque_limit[i]);
        }
        p += alpha * v2;
      }
    }
    s[energy_out] += std::max(-p, 0.0) * h;
    s[energy_in] += std::max(p, 0.0) * h;
    s[observed] = s[peer_energy_in] - s[energy_out];
  }
};

}  // namespace bilateral
