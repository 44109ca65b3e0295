// The controller registry of the offline closed loop: one kind per scheme, its parameters by
// name, built from the encoding of bilateral.controllers.baselines.encode_controller
// ([code, ...]); an unknown code cannot be constructed. The laws themselves:
// - npd (and pd, its linear shaping): eq. (7), law/shaping.hpp and side.hpp;
// - wave: the wave variables of Niemeyer & Slotine (1991) with the remote PD and the optional
//   time-varying scaling of Lozano, Chopra & Spong (2002) and drift correction of Chopra,
//   Spong & Lozano (2006);
// - tdpa: eq. (7)'s coupling observed and damped by the time-domain passivity approach (Ryu,
//   Artigas & Preusche 2010);
// - pd_joint: joint-space P+d (Nuno et al. 2008).
#pragma once

#include <cmath>
#include <stdexcept>
#include <string>

#include "../matrix.hpp"

namespace bilateral {

enum class ControllerKind { npd = 0, wave = 1, tdpa = 2, pd_joint = 3 };

struct Controller {
  ControllerKind kind = ControllerKind::npd;
  double wave_impedance = 0.0;  // b [N s/m]
  double drift_gain = 0.0;      // lambda [1/s]
  double remote_kp = 0.0;       // [N/m]
  double remote_kd = 0.0;       // [N s/m]
  bool wave_scaling = false;    // sqrt(1 - d') scaling of the received waves
  double energy_margin = 0.0;   // TDPA's eps [J]
  double joint_kp = 0.0;        // joint-space P+d stiffness [N m/rad]

  Controller() = default;

  /// From the encoding [code, ...] (bilateral.controllers.baselines.encode_controller).
  explicit Controller(const Vector& enc) {
    if (enc.empty()) throw std::invalid_argument("controller encoding: empty");
    const double code = enc[0];
    if (!(code == 0.0 || code == 1.0 || code == 2.0 || code == 3.0))
      throw std::invalid_argument("controller code " + std::to_string(code) +
                                  ": expected 0 (npd, pd), 1 (wave), 2 (tdpa) or 3 (pd-joint)");
    kind = static_cast<ControllerKind>(static_cast<int>(code));
    auto need = [&](std::size_t k) {
      if (enc.size() < k) throw std::invalid_argument("controller encoding: expected " + std::to_string(k) +
                                                      " numbers for this kind");
    };
    if (kind == ControllerKind::wave) {
      need(6);
      wave_impedance = enc[1];
      drift_gain = enc[2];
      remote_kp = enc[3];
      remote_kd = enc[4];
      wave_scaling = enc[5] != 0.0;
      if (!(wave_impedance > 0.0)) throw std::invalid_argument("wave_impedance: expected > 0 [N s/m]");
    } else if (kind == ControllerKind::tdpa) {
      need(2);
      energy_margin = enc[1];
    } else if (kind == ControllerKind::pd_joint) {
      need(2);
      joint_kp = enc[1];
    }
  }
};

/// The local end of the wave channel on one axis: from the measured Xd [m/s] and the received
/// wave v, the force F [N] the robot applies to the channel (it feels -F) and the sent wave u.
inline void wave_local(double b, double Xd, double v, double& F, double& u) {
  const double r = std::sqrt(2.0 * b);
  F = b * Xd - r * v;
  u = r * Xd - v;
}

/// The remote end on one axis with the PD that tracks its velocity command: from the received
/// u, the robot's Xd [m/s] and X_rd - X_r [m], the PD force F [N], the command Xd_rd [m/s] and
/// the sent wave v. F = kp (X_rd - X_r) + kd (Xd_rd - Xd), Xd_rd = (sqrt(2 b) u - F) / b, solved for F.
inline void wave_remote(double b, double kp, double kd, double u, double Xd, double position_error, double& F,
                        double& Xd_cmd, double& v) {
  const double s = std::sqrt(2.0 / b);
  F = (kp * position_error + kd * (s * u - Xd)) / (1.0 + kd / b);
  Xd_cmd = (std::sqrt(2.0 * b) * u - F) / b;
  v = u - s * F;
}

/// The fraction in [0, 1] of a port's output power the passivity controller lets through at
/// the observed energy W [J] with the margin eps [J].
inline double passivity_gate(double W, double eps) {
  if (eps <= W) return 1.0;
  if (W <= 0.0) return 0.0;
  return W / eps;
}

}  // namespace bilateral
