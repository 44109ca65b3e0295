// The bounded shaping functions P(e) of the nP+D law, eq. (7), and the linear one of P+D:
// the same registry as bilateral.shaping (0 atan, 1 tanh, 2 linear).
#pragma once

#include <cmath>
#include <stdexcept>
#include <string>

namespace bilateral {

enum class Shaping { atan = 0, tanh = 1, linear = 2 };

inline Shaping shaping_of(int code) {
  switch (code) {
    case 0: return Shaping::atan;
    case 1: return Shaping::tanh;
    case 2: return Shaping::linear;
    default:
      throw std::invalid_argument("shaping code " + std::to_string(code) +
                                  ": expected 0 (atan), 1 (tanh) or 2 (linear)");
  }
}

/// p(e) [m] of amplitude b and width 1 m (the paper's b atan(e)) for an error e [m].
inline double unit_shape_value(Shaping s, double b, double e) {
  switch (s) {
    case Shaping::atan: return b * std::atan(e);
    case Shaping::linear: return b * e;
    case Shaping::tanh: return b * std::tanh(e);
  }
  return std::nan("");
}

/// The integral from 0 to x [m^2] of unit_shape_value (the integrand of V3, eq. 17), non-negative.
inline double unit_shape_integral(Shaping s, double b, double x) {
  const double ax = std::fabs(x);
  switch (s) {
    case Shaping::atan:
      if (ax > 1.0)  // 1/2 log(1 + x^2) = log|x| + 1/2 log1p(1/x^2): no overflow for huge x
        return b * (ax * std::atan(ax) - std::log(ax) - 0.5 * std::log1p(1.0 / (ax * ax)));
      return b * (x * std::atan(x) - 0.5 * std::log1p(x * x));
    case Shaping::linear: return 0.5 * b * x * x;
    case Shaping::tanh: return b * (ax + std::log1p(std::exp(-2.0 * ax)) - std::log(2.0));  // log cosh, overflow-safe
  }
  return std::nan("");
}

/// p(e) [m] of amplitude b and width w [m] for an error e [m]: p(e) = w p1(e / w), p1 the function of
/// width 1 m above (the linear one does not depend on w). The width is the error at which the
/// coupling bends: every property the paper asks of p (Section 3: odd, increasing, bounded by
/// N = w N1, concave for e > 0, |p(e)| <= |e|) holds for each w > 0 (docs/shaping-width.md).
inline double shape_value(Shaping s, double b, double w, double e) {
  return w == 1.0 ? unit_shape_value(s, b, e) : w * unit_shape_value(s, b, e / w);
}

/// The integral of p from 0 to x [m^2] for width w [m]: w^2 times the unit integral at x / w.
inline double shape_integral(Shaping s, double b, double w, double x) {
  return w == 1.0 ? unit_shape_integral(s, b, x) : w * w * unit_shape_integral(s, b, x / w);
}

}  // namespace bilateral
