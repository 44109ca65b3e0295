// Locating a contact event inside a step: the root of the penetration's cubic Hermite
// interpolant over the step (bilateral.sim.kernel.hermite_root), shared by the integrators.
#pragma once

namespace bilateral {

/// Root in (0, 1) of the cubic Hermite p(theta) with values p0, p1 and scaled slopes m0, m1
/// (p0, p1 of opposite signs), by bisection to 1e-14.
inline double hermite_root(double p0, double m0, double p1, double m1) {
  double lo = 0.0, hi = 1.0, flo = p0;
  for (int it = 0; it < 60; ++it) {
    const double th = 0.5 * (lo + hi), om = 1.0 - th;
    const double f = ((1.0 + 2.0 * th) * om * om * p0 + th * om * om * m0 + th * th * (3.0 - 2.0 * th) * p1 +
                      th * th * (th - 1.0) * m1);
    if ((f > 0.0) == (flo > 0.0)) {
      lo = th;
      flo = f;
    } else {
      hi = th;
    }
    if (hi - lo < 1e-14) break;
  }
  return 0.5 * (lo + hi);
}

}  // namespace bilateral
