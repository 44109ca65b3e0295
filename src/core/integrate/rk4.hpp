// Classical RK4 over a closed loop on a given time grid: breakpoints are grid times, a row is
// recorded at chosen grid indices, a wall contact onset or release inside a step splits it at
// the located event, and a diverging state stops the run with a status. Written once over any
// closed loop that offers rhs, record_row, divergence and tip_penetration (closed_loop.hpp).
// The same sequence as bilateral.sim.kernel.advance.
#pragma once

#include <cstddef>
#include <cstdint>

#include "../matrix.hpp"
#include "events.hpp"

namespace bilateral {

/// What one call of Rk4::advance returns.
struct Rk4Outcome {
  int status;           // Status
  long step;            // the grid index reached (of the divergence, when it stopped there)
  std::size_t rec_ptr;  // rows recorded so far
  std::size_t events;   // contact events located
};

template <class Loop>
struct Rk4 {
  Loop& loop;
  Vector k1, k2, k3, k4, ys, y0s;

  explicit Rk4(Loop& l) : loop(l), k1(l.ny), k2(l.ny), k3(l.ny), k4(l.ny), ys(l.ny), y0s(l.ny) {}

  /// Stages 2-4 from (t, y) with stage 1 in k1; updates y.
  void finish(double t, double h, std::size_t i, double* y, DelayLine& line) {
    const std::size_t ny = loop.ny;
    for (std::size_t a = 0; a < ny; ++a) ys[a] = y[a] + 0.5 * h * k1[a];
    loop.rhs(t + 0.5 * h, ys.data(), k2.data(), i, false, line);
    for (std::size_t a = 0; a < ny; ++a) ys[a] = y[a] + 0.5 * h * k2[a];
    loop.rhs(t + 0.5 * h, ys.data(), k3.data(), i, false, line);
    for (std::size_t a = 0; a < ny; ++a) ys[a] = y[a] + h * k3[a];
    loop.rhs(t + h, ys.data(), k4.data(), i, false, line);
    for (std::size_t a = 0; a < ny; ++a) y[a] = y[a] + h / 6.0 * (k1[a] + 2.0 * k2[a] + 2.0 * k3[a] + k4[a]);
  }

  /// Grid steps start .. stop - 1 (with `final` the state at t_grid[stop] is evaluated and
  /// recorded too); a row of `out` (row_size floats each) whenever the grid index equals
  /// record_index[rec_ptr].
  Rk4Outcome advance(std::size_t start, std::size_t stop, bool final, double* y, DelayLine& line,
                     const std::int64_t* record_index, std::size_t records, std::size_t rec_ptr, double* out,
                     std::size_t row_size) {
    const std::size_t ny = loop.ny;
    const bool wall = loop.remote.environment == Environment::wall;
    const Vector& env = loop.remote.environment_params;
    std::size_t events = 0;
    const std::size_t last = final ? stop + 1 : stop;
    for (std::size_t i = start; i < last; ++i) {
      const double t = line.t_grid[i];
      loop.rhs(t, y, k1.data(), i, true, line);
      if (rec_ptr < records && record_index[rec_ptr] == static_cast<std::int64_t>(i)) {
        loop.record_row(t, i, y, out + rec_ptr * row_size, line);
        ++rec_ptr;
      }
      if (i == stop) break;
      const double h = line.t_grid[i + 1] - t;
      for (std::size_t a = 0; a < ny; ++a) y0s[a] = y[a];
      const double pen0 = loop.aux[loop.ao(a_penetration)];
      double pend0 = 0.0;  // stage 1: -n . Xdot_r
      for (std::size_t j = 0; j < loop.z; ++j) pend0 -= env[1 + j] * loop.r.Xdot[j];
      finish(t, h, i, y, line);
      if (wall) {  // a contact event: split the step where the penetration changes sign
        double pen1, pend1;
        loop.tip_penetration(y, pen1, pend1);
        if ((pen0 > 0.0) != (pen1 > 0.0)) {
          const double theta = hermite_root(pen0, pend0 * h, pen1, pend1 * h);
          if (1e-9 < theta && theta < 1.0 - 1e-9) {
            for (std::size_t a = 0; a < ny; ++a) y[a] = y0s[a];
            const double h1 = theta * h;
            finish(t, h1, i, y, line);
            loop.rhs(t + h1, y, k1.data(), i, false, line);
            finish(t + h1, h - h1, i, y, line);
            ++events;
          }
        }
      }
      const Status health = loop.divergence(y);
      if (health != Status::running) return {health, static_cast<long>(i) + 1, rec_ptr, events};
    }
    return {final ? Status::finished : Status::running, static_cast<long>(last) - 1, rec_ptr, events};
  }
};

}  // namespace bilateral
