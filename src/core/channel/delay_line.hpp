// The delay line of the offline closed loop: at every grid time t_i the transmitted signals
// (values, hist_val) and their exact time derivatives (hist_der), one row per grid time, so a
// delayed signal at s is the cubic Hermite interpolant on the grid interval that holds s
// (error O(h^4): RK4 keeps its order). When s falls inside the current step (a delay shorter
// than the step) the last completed interval's interpolant is extended, still O(h^4). Before
// the first grid time every signal holds its initial value. The same arithmetic as
// bilateral.sim.kernel (history_interval, delayed, history_rate).
#pragma once

#include <algorithm>
#include <cstddef>

namespace bilateral {

struct DelayLine {
  const double* t_grid;   // grid times [s], t_grid[0 .. capacity)
  double* val;            // (capacity, columns) row-major
  double* der;            // (capacity, columns) row-major
  std::size_t columns;
  // the intervals found last (a delayed time moves little between calls, and a right-hand side
  // reads at a few times: t - d_l, t - d_r, t - their bounds): checked before any search
  mutable std::size_t recent[4] = {0, 0, 0, 0};
  mutable std::size_t next_recent = 0;

  double& value_at(std::size_t k, std::size_t c) { return val[k * columns + c]; }
  double& rate_at(std::size_t k, std::size_t c) { return der[k * columns + c]; }
  double value_at(std::size_t k, std::size_t c) const { return val[k * columns + c]; }
  double rate_at(std::size_t k, std::size_t c) const { return der[k * columns + c]; }

  /// The interval k with t_k <= s < t_{k+1}, k <= nstep - 1 (the last completed interval past
  /// t_nstep), for t_grid[0] < s and nstep >= 1.
  std::size_t interval(std::size_t nstep, double s) const {
    if (s >= t_grid[nstep]) return nstep - 1;
    for (std::size_t r : recent)
      if (r + 1 <= nstep && t_grid[r] <= s && s < t_grid[r + 1]) return r;
    const std::size_t u = search(nstep, s);
    recent[next_recent] = u;
    next_recent = (next_recent + 1) % 4;
    return u;
  }

  /// The interval of `interval` without the recent ones: a guess, then bisection.
  std::size_t search(std::size_t nstep, double s) const {
    // a guess from the first step (exact on a uniform grid), then bisection (adaptive steps)
    const double h0 = t_grid[1] - t_grid[0];
    // clamped in floating point first: a cast of a double beyond the integers is undefined
    double guess = std::min((s - t_grid[0]) / h0, static_cast<double>(nstep));
    if (!(guess >= 0.0)) guess = 0.0;  // also NaN
    long k = static_cast<long>(guess);
    k = std::min<long>(k, static_cast<long>(nstep) - 1);
    k = std::max<long>(k, 0);
    std::size_t u = static_cast<std::size_t>(k);
    if (!(t_grid[u] <= s && s < t_grid[u + 1])) {
      if (u > 0 && t_grid[u - 1] <= s && s < t_grid[u]) {
        u -= 1;
      } else if (u + 1 < nstep && t_grid[u + 1] <= s && s < t_grid[u + 2]) {
        u += 1;
      } else {
        std::size_t lo = 0, hi = nstep;  // t_grid[lo] <= s < t_grid[hi]
        while (hi - lo > 1) {
          const std::size_t mid = (lo + hi) / 2;
          if (t_grid[mid] <= s)
            lo = mid;
          else
            hi = mid;
        }
        u = lo;
      }
    }
    return u;
  }

  /// Channels ch0 .. ch0 + nch - 1 at time s [s] into out.
  void delayed(std::size_t nstep, double s, std::size_t ch0, std::size_t nch, double* out) const {
    if (s <= t_grid[0] || nstep == 0) {
      const double ds = std::max(s - t_grid[0], 0.0);
      for (std::size_t c = 0; c < nch; ++c) {
        out[c] = value_at(0, ch0 + c);
        if (nstep == 0) out[c] += rate_at(0, ch0 + c) * ds;
      }
      return;
    }
    const std::size_t k = interval(nstep, s);
    const double t0 = t_grid[k], h = t_grid[k + 1] - t0;
    const double th = (s - t0) / h, om = 1.0 - th;
    const double h00 = (1.0 + 2.0 * th) * om * om, h10 = th * om * om, h01 = th * th * (3.0 - 2.0 * th),
                 h11 = th * th * (th - 1.0);
    for (std::size_t c = 0; c < nch; ++c)
      out[c] = (h00 * value_at(k, ch0 + c) + h10 * h * rate_at(k, ch0 + c) + h01 * value_at(k + 1, ch0 + c) +
                h11 * h * rate_at(k + 1, ch0 + c));
  }

  /// The time derivative at s of the interpolant `delayed` evaluates; 0 before t_grid[0]; past
  /// t_grid[nstep] the last two stored rates extrapolated linearly (extending the cubic's
  /// derivative multiplies them by up to 8 at the step's end: a stiff wave channel diverged).
  void rate(std::size_t nstep, double s, std::size_t ch0, std::size_t nch, double* out) const {
    if (s <= t_grid[0] || nstep == 0) {
      for (std::size_t c = 0; c < nch; ++c) out[c] = s <= t_grid[0] ? 0.0 : rate_at(0, ch0 + c);
      return;
    }
    if (s >= t_grid[nstep]) {
      const double w = (s - t_grid[nstep]) / (t_grid[nstep] - t_grid[nstep - 1]);
      for (std::size_t c = 0; c < nch; ++c)
        out[c] = rate_at(nstep, ch0 + c) + w * (rate_at(nstep, ch0 + c) - rate_at(nstep - 1, ch0 + c));
      return;
    }
    const std::size_t k = interval(nstep, s);
    const double t0 = t_grid[k], h = t_grid[k + 1] - t0;
    const double th = (s - t0) / h;
    const double d00 = (6.0 * th * th - 6.0 * th) / h, d10 = 3.0 * th * th - 4.0 * th + 1.0,
                 d11 = 3.0 * th * th - 2.0 * th;
    for (std::size_t c = 0; c < nch; ++c)
      out[c] = (d00 * (value_at(k, ch0 + c) - value_at(k + 1, ch0 + c)) + d10 * rate_at(k, ch0 + c) +
                d11 * rate_at(k + 1, ch0 + c));
  }
};

}  // namespace bilateral
