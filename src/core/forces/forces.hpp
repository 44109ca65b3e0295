// The operator's force profiles on the local end effector and the wall on the remote one:
// the encodings of bilateral.forces (one float array per task axis, one for the wall).
#pragma once

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "../matrix.hpp"

namespace bilateral {

/// Linear interpolation in a table [K, t_1..t_K, v_1..v_K], held constant outside.
inline double table_value(const double* p, double t) {
  const int K = static_cast<int>(p[0]);
  if (t <= p[1]) return p[1 + K];
  if (t >= p[K]) return p[2 * K];
  int lo = 0, hi = K - 1;
  while (hi - lo > 1) {
    const int mid = (lo + hi) / 2;
    if (p[1 + mid] <= t)
      lo = mid;
    else
      hi = mid;
  }
  const double t0 = p[1 + lo], t1 = p[1 + hi], v0 = p[1 + K + lo], v1 = p[1 + K + hi];
  return v0 + (v1 - v0) * (t - t0) / (t1 - t0);
}

/// One axis' force profile [N] over time [s]: a sum of terms, each constant (kind 0),
/// piecewise linear (1, a table) or a Hann pulse (2: amplitude sin^2(pi (t - start) / width)
/// inside [start, start + width]).
struct ForceProfile {
  Vector enc;

  explicit ForceProfile(Vector e) : enc(std::move(e)) { check(); }

  void check() const {
    if (enc.empty()) throw std::invalid_argument("force profile: empty encoding");
    const int n = static_cast<int>(enc[0]);
    std::size_t pos = 1;
    for (int k = 0; k < n; ++k) {
      if (pos + 2 > enc.size()) throw std::invalid_argument("force profile: truncated encoding");
      const int kind = static_cast<int>(enc[pos]);
      const std::size_t npar = static_cast<std::size_t>(enc[pos + 1]);
      if (kind < 0 || kind > 2) throw std::invalid_argument("force profile: term kind " + std::to_string(kind) +
                                                            ": expected 0 constant, 1 table or 2 hann");
      pos += 2 + npar;
      if (pos > enc.size()) throw std::invalid_argument("force profile: truncated encoding");
    }
  }

  double value(double t) const {
    const int n = static_cast<int>(enc[0]);
    std::size_t pos = 1;
    double total = 0.0;
    for (int k = 0; k < n; ++k) {
      const int kind = static_cast<int>(enc[pos]);
      const std::size_t npar = static_cast<std::size_t>(enc[pos + 1]);
      const double* p = enc.data() + pos + 2;
      if (kind == 0) {
        total += p[0];
      } else if (kind == 1) {
        total += table_value(p, t);
      } else {
        const double amp = p[0], start = p[1], width = p[2];
        if (start <= t && t <= start + width) {
          const double sv = std::sin(M_PI * (t - start) / width);
          total += amp * sv * sv;
        }
      }
      pos += 2 + npar;
    }
    return total;
  }
};

/// The wall [position, normal_1..normal_z, stiffness, damping]: with penetration
/// delta = position - normal . X > 0 it pushes along the normal with
/// max(0, stiffness delta - damping normal . Xdot) [N]; writes F, returns delta [m].
inline double wall_force(const Vector& params, const double* X, const double* Xd, std::size_t z, double* F) {
  const double pos = params[0], k = params[1 + z], c = params[2 + z];
  double nx = 0.0, nv = 0.0;
  for (std::size_t j = 0; j < z; ++j) {
    nx += params[1 + j] * X[j];
    nv += params[1 + j] * Xd[j];
  }
  const double delta = pos - nx;
  double mag = 0.0;
  if (delta > 0.0) mag = std::max(k * delta - c * nv, 0.0);
  for (std::size_t j = 0; j < z; ++j) F[j] = mag * params[1 + j];
  return delta;
}

}  // namespace bilateral
