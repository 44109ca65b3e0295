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

/// p(e) [m] of amplitude b for an error e [m].
inline double shape_value(Shaping s, double b, double e) {
  switch (s) {
    case Shaping::atan: return b * std::atan(e);
    case Shaping::linear: return b * e;
    case Shaping::tanh: return b * std::tanh(e);
  }
  return std::nan("");
}

}  // namespace bilateral
