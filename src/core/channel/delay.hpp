// The delay profiles d(t) of the communication channel (eq. 4, Assumption 1), as
// bilateral.channel encodes them: a sum of sinusoids [offset, n, (a, w, p) * n] (constant,
// sinusoid, random), a linear table [K, t_1..t_K, d_1..d_K] (piecewise-linear, trace, the
// packet network channel) or an expression program. Times and delays in s, w in rad/s.
#pragma once

#include <algorithm>
#include <stdexcept>
#include <string>

#include "../forces/forces.hpp"
#include "../matrix.hpp"
#include "expression.hpp"

namespace bilateral {

enum class DelayKind { sinusoids = 0, table = 1, expression = 2 };

/// The central difference step of delay_rate [s] (bilateral.controllers.baselines.DELAY_RATE_STEP).
constexpr double kDelayRateStep = 1e-6;

struct DelayProfile {
  DelayKind kind = DelayKind::sinusoids;
  Vector params;

  DelayProfile() : params{0.0, 0.0} {}

  /// From the encoding (code, params); an unknown code or a malformed encoding is refused.
  DelayProfile(int code, Vector p) : params(std::move(p)) {
    if (code < 0 || code > 2)
      throw std::invalid_argument("delay code " + std::to_string(code) +
                                  ": expected 0 (sinusoids), 1 (table) or 2 (expression)");
    kind = static_cast<DelayKind>(code);
    if (kind == DelayKind::sinusoids) {
      if (params.size() < 2 || params[1] < 0.0 || params.size() != 2 + 3 * static_cast<std::size_t>(params[1]))
        throw std::invalid_argument("delay sinusoids: expected [offset, n, (a, w, p) * n]");
    } else if (kind == DelayKind::table) {
      if (params.empty() || !(params[0] >= 1.0) || params.size() != 1 + 2 * static_cast<std::size_t>(params[0]))
        throw std::invalid_argument("delay table: expected [K, t_1..t_K, d_1..d_K] with K >= 1");
    } else {
      check_program(params);
    }
  }

  /// d(t) [s], clipped at 0.
  double value(double t) const {
    double d;
    if (kind == DelayKind::sinusoids) {
      d = params[0];
      const int n = static_cast<int>(params[1]);
      for (int i = 0; i < n; ++i) d += params[2 + 3 * i] * std::sin(params[3 + 3 * i] * t + params[4 + 3 * i]);
    } else if (kind == DelayKind::table) {
      d = table_value(params.data(), t);
    } else {
      d = evaluate_program(params, t);
    }
    return std::max(0.0, d);
  }

  /// d'(t) [s/s] by a central difference of kDelayRateStep (one-sided at t = 0).
  double rate(double t) const {
    const double h = kDelayRateStep, lo = std::max(t - h, 0.0);
    return (value(t + h) - value(lo)) / (t + h - lo);
  }
};

}  // namespace bilateral
