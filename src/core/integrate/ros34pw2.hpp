// The adaptive default integrator (solver.method = "auto"): the Rosenbrock-W method ROS34PW2
// (J. Rang, L. Angermann, BIT 45 (2005) 761-787, Table 4.1: 4 stages, order 3, embedded order 2,
// L-stable, stiffly accurate, a W-method of order 3) in the transformed variables of Hairer &
// Wanner (Solving ODEs II, IV.7.25), with its embedded error estimate and step control, steps
// landing on breakpoints, contact events located on the step's Hermite interpolant and the step
// retaken up to them, rows recorded on the step's dense output, divergence and step-collapse
// statuses. Written once over any closed loop (closed_loop.hpp). The W-matrix holds exactly the
// stiff terms in closed form: per robot A = [[0, I], [-M^-1 K, -M^-1 D]] with D = Sigma on the
// unsaturated joints (eq. 2) plus the wall damper c J^T n n^T J in contact, K = k J^T n n^T J in
// contact; I - h gamma A is solved through the SPD M / (h gamma) + D + h gamma K (Cholesky).
// The same sequence as bilateral.sim.rosenbrock (its module docstring has the reasons).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>

#include "../law/linear_algebra.hpp"
#include "../matrix.hpp"
#include "events.hpp"

namespace bilateral {

/// ROS34PW2 in transformed variables: a = alpha Gamma^-1, cc = diag(1/gamma) - Gamma^-1 (both
/// strictly lower triangular), the stage times c, m = b Gamma^-1, e = (b - bhat) Gamma^-1, exactly
/// the doubles bilateral.sim.rosenbrock.transformed_coefficients computes (a test checks them).
struct Ros34pw2Tableau {
  static constexpr int stages = 4;
  static constexpr double gamma = 0.435866521508459;
  static constexpr double a[4][4] = {{0.0, 0.0, 0.0, 0.0},
                                     {2.0000000000000004, 0.0, 0.0, 0.0},
                                     {1.4192173174557652, -0.2592322116729698, 0.0, 0.0},
                                     {4.184760482319161, -0.285192017355496, 2.2942803602790423, 0.0}};
  static constexpr double cc[4][4] = {{0.0, 0.0, 0.0, 0.0},
                                      {-4.588560720558084, 0.0, 0.0, 0.0},
                                      {-4.184760482319161, 0.285192017355496, 0.0, 0.0},
                                      {-6.36817920012836, -6.795620944466837, 2.870098604331055, 0.0}};
  static constexpr double c[4] = {0.0, 0.871733043016918, 0.7315799577888524, 1.0};
  static constexpr double m[4] = {4.184760482319163, -0.28519201735549543, 2.2942803602790423, 1.0};
  static constexpr double e[4] = {0.2777499476479686, -1.4032398951759992, 1.772630127667551, 0.5};
};

/// The step controller's constants (bilateral.sim.rosenbrock).
struct StepControl {
  static constexpr double error_order = 3.0;  // the embedded error is O(h^3)
  static constexpr double grow_max = 5.0, shrink_min = 0.2, safety = 0.9;
  static constexpr double knot_stretch = 1.05;  // a step ending within 5 % before a knot lands on it
  // a collapse: more than max_tiny_steps attempts at or below min_step_fraction max(1, t) [s]
  // since the step was last above recovered_fraction max(1, t)
  static constexpr double min_step_fraction = 1e-9, recovered_fraction = 1e-6;
  static constexpr int max_tiny_steps = 1000;
};

/// The counters carried between calls (bilateral.sim.rosenbrock.advance_adaptive's ictl, fctl).
struct AdaptiveCounters {
  double t = 0.0, h = 0.0;
  std::int64_t nstep = 0, rec_ptr = 0, knot = 0, events = 0, nfev = 0, accepted = 0, rejected = 0;
  std::int64_t inside = -1;  // contact regime: 1 inside the wall, 0 outside, -1 not yet known
};

/// One robot's stiff terms and the iteration matrix's factor.
struct StiffTerms {
  Matrix M, D, K, M1, D1, K1, W, L;
  Vector s, x;
  explicit StiffTerms(std::size_t n) : M(n, n), D(n, n), K(n, n), M1(n, n), D1(n, n), K1(n, n), W(n, n), L(n, n),
                                       s(n), x(n) {}
};

template <class Loop>
struct Ros34pw2 {
  using T = Ros34pw2Tableau;
  using S = StepControl;
  Loop& loop;
  double rtol, atol, max_step;
  Vector f0, f1, fs, ys, y1, r, err, aux1, lX1, rX1;
  Matrix stages;
  StiffTerms sl, sr;

  Ros34pw2(Loop& l, double rt, double at, double hmax)
      : loop(l), rtol(rt), atol(at), max_step(hmax), f0(l.ny), f1(l.ny), fs(l.ny), ys(l.ny), y1(l.ny), r(l.ny),
        err(l.ny), aux1(l.aux.size()), lX1(l.z), rX1(l.z), stages(T::stages, l.ny), sl(l.n), sr(l.m) {}

  /// Mc = M, D = Sigma on the joints whose commanded torque is inside its limit plus the wall
  /// damper, Kw = the wall spring (`wall`: the wall pushes); units kg m^2, N m s/rad, N m/rad.
  static void stiff_terms(const SideData& d, const Vector& limit, const Vector& sigma, bool wall,
                          const Vector& env, Matrix& Mc, Matrix& D, Matrix& Kw) {
    const std::size_t n = d.q.size(), z = d.terms.J.rows;
    for (std::size_t i = 0; i < n; ++i) {
      for (std::size_t k = 0; k < n; ++k) {
        Mc(i, k) = d.terms.M(i, k);
        D(i, k) = 0.0;
        Kw(i, k) = 0.0;
      }
      if (std::abs(d.tau_cmd[i]) < limit[i]) D(i, i) = sigma[i];
    }
    if (!wall) return;
    const double stiffness = env[1 + z], damping = env[2 + z];
    for (std::size_t i = 0; i < n; ++i) {
      double ai = 0.0;
      for (std::size_t j = 0; j < z; ++j) ai += env[1 + j] * d.terms.J(j, i);
      for (std::size_t k = 0; k < n; ++k) {
        double ak = 0.0;
        for (std::size_t j = 0; j < z; ++j) ak += env[1 + j] * d.terms.J(j, k);
        D(i, k) += damping * ai * ak;
        Kw(i, k) = stiffness * ai * ak;
      }
    }
  }

  /// The Cholesky factor of W = M / (h gamma) + D + h gamma K; false when it is not SPD.
  static bool factor(double hg, StiffTerms& s) {
    const std::size_t n = s.M.rows;
    for (std::size_t i = 0; i < n; ++i)
      for (std::size_t k = 0; k < n; ++k) s.W(i, k) = s.M(i, k) / hg + s.D(i, k) + hg * s.K(i, k);
    return cholesky_factor(s.W, s.L);
  }

  /// One robot's block of (I/(h gamma) - A) u = rhs: u_qd from (M/(h gamma) + D + h gamma K) u_qd =
  /// M rhs_qd - h gamma K rhs_q, u_q = h gamma (rhs_q + u_qd).
  static void solve_robot(double hg, const double* rhs, double* u, std::size_t q0, std::size_t qd0, StiffTerms& s) {
    const std::size_t n = s.M.rows;
    for (std::size_t i = 0; i < n; ++i) {
      double a = 0.0;
      for (std::size_t k = 0; k < n; ++k) a += s.M(i, k) * rhs[qd0 + k] - hg * s.K(i, k) * rhs[q0 + k];
      s.s[i] = a;
    }
    cholesky_solve(s.L, s.s.data(), s.x.data());
    for (std::size_t i = 0; i < n; ++i) {
      u[qd0 + i] = s.x[i];
      u[q0 + i] = hg * (rhs[q0 + i] + s.x[i]);
    }
  }

  /// u = (I/(h gamma) - A)^-1 rhs for the whole state (the quadratures have A = 0).
  void solve_stage(double hg, const double* rhs, double* u) {
    for (std::size_t a = 0; a < loop.ny; ++a) u[a] = hg * rhs[a];
    solve_robot(hg, rhs, u, loop.so(s_local_q), loop.so(s_local_qd), sl);
    solve_robot(hg, rhs, u, loop.so(s_remote_q), loop.so(s_remote_qd), sr);
  }

  /// The weighted RMS of the error over both robots' joint angles and rates and the wave scheme's
  /// states where they move, scale atol + rtol max(|y0|, |y1|).
  double error_norm(const double* y0) const {
    double total = 0.0;
    for (int side = 0; side < 2; ++side) {
      const std::size_t first = side == 0 ? loop.so(s_local_q) : loop.so(s_remote_q);
      const std::size_t count = 2 * (side == 0 ? loop.n : loop.m);
      for (std::size_t a = first; a < first + count; ++a) {
        const double sc = atol + rtol * std::max(std::abs(y0[a]), std::abs(y1[a]));
        const double v = err[a] / sc;
        total += v * v;
      }
    }
    std::size_t count = 2 * (loop.n + loop.m);
    for (std::size_t a = loop.so(s_wave_target); a < loop.so(s_port_energy); ++a) {
      if (y1[a] != y0[a]) {
        const double sc = atol + rtol * std::max(std::abs(y0[a]), std::abs(y1[a]));
        const double v = err[a] / sc;
        total += v * v;
        ++count;
      }
    }
    return std::sqrt(total / static_cast<double>(count));
  }

  static bool finite(const Vector& v) {
    bool ok = true;
    for (double x : v) ok = ok && std::isfinite(x);
    return ok;
  }

  bool wall_on() const {
    bool on = false;
    for (double f : loop.r.F) on = on || f != 0.0;
    return on;
  }

  double penetration_rate() const {
    const Vector& env = loop.remote.environment_params;
    double rate = 0.0;
    for (std::size_t j = 0; j < loop.z; ++j) rate -= env[1 + j] * loop.r.Xdot[j];
    return rate;
  }

  /// From c.t with the proposed step c.h until t >= t_pause after an accepted step, the last knot
  /// (the end), a divergence, or a full history (needs_room: the caller enlarges it and calls
  /// again, which continues bit for bit). The delay line has `capacity` rows; rec_t are the
  /// output times of the rows of `out`, knots the breakpoints ending with the duration.
  int advance(double* y, AdaptiveCounters& c, double* t_grid, DelayLine& line, std::size_t capacity,
              const double* rec_t, std::size_t nrec, double* out, std::size_t row_size, const double* knots,
              std::size_t nk, double t_pause) {
    const std::size_t ny = loop.ny;
    const bool has_wall = loop.remote.environment == Environment::wall;
    const Vector& env = loop.remote.environment_params;
    const std::size_t a_pen = loop.ao(a_penetration);
    const double t_end = knots[nk - 1];
    double t = c.t, h = c.h;
    std::size_t nstep = static_cast<std::size_t>(c.nstep), rec_ptr = static_cast<std::size_t>(c.rec_ptr),
                kp = static_cast<std::size_t>(c.knot);
    std::int64_t events = c.events, nfev = c.nfev, accepted = c.accepted, rejected = c.rejected;
    const double hg_of = T::gamma;
    const double tol_t = 1e-12 * std::max(1.0, std::abs(t_end));
    // stage 1 at (t, y), stored in the history at nstep (again, on a call that continues a run)
    t_grid[nstep] = t;
    loop.rhs(t, y, f0.data(), nstep, true, line);
    ++nfev;
    bool wall = has_wall && wall_on();
    stiff_terms(loop.l, loop.local.torque_limit, loop.local_gains.sigma, false, env, sl.M, sl.D, sl.K);
    stiff_terms(loop.r, loop.remote.torque_limit, loop.remote_gains.sigma, wall, env, sr.M, sr.D, sr.K);
    double pen0 = loop.aux[a_pen];
    double pend0 = penetration_rate();
    bool inside = c.inside >= 0 ? c.inside != 0 : pen0 > 0.0;
    while (rec_ptr < nrec && rec_t[rec_ptr] <= t + tol_t) {
      loop.record_row(t, nstep, y, out + rec_ptr * row_size, line);
      ++rec_ptr;
    }
    int status = loop.divergence(y);
    if (status == Status::running && !finite(f0)) status = Status::nonfinite;
    bool split = false, after_reject = false;
    int tiny_run = 0;  // attempts with a tiny step since the step was last normal (within one call)
    while (status == Status::running) {
      if (t >= t_end - tol_t) {
        status = Status::finished;
        break;
      }
      if (t >= t_pause) break;
      if (nstep + 1 >= capacity) {
        status = Status::needs_room;
        break;
      }
      // the step to try: capped, then cut (or stretched) to land on the next knot
      while (kp < nk - 1 && knots[kp] <= t + tol_t) ++kp;
      h = std::min(h, max_step);
      const double wanted = h;
      bool land = false;
      if (t + S::knot_stretch * h >= knots[kp] - tol_t) {
        h = knots[kp] - t;
        land = true;
      }
      const double scale = std::max(1.0, std::abs(t));
      if (wanted <= S::min_step_fraction * scale)
        ++tiny_run;
      else if (wanted > S::recovered_fraction * scale)
        tiny_run = 0;
      if (h <= 1e-14 * scale || wanted <= 1e-14 * scale || tiny_run > S::max_tiny_steps) {
        status = Status::step_too_small;
        break;
      }
      const double hg = h * hg_of;
      if (!(factor(hg, sl) && factor(hg, sr))) {
        h *= S::shrink_min;
        ++rejected;
        after_reject = true;
        continue;
      }
      // the four stages in transformed variables
      solve_stage(hg, f0.data(), &stages(0, 0));
      for (int i = 1; i < T::stages; ++i) {
        for (std::size_t a = 0; a < ny; ++a) {
          double v = y[a];
          for (int j = 0; j < i; ++j) v += T::a[i][j] * stages(static_cast<std::size_t>(j), a);
          ys[a] = v;
        }
        loop.rhs(t + T::c[i] * h, ys.data(), fs.data(), nstep, false, line);
        ++nfev;
        for (std::size_t a = 0; a < ny; ++a) {
          double v = fs[a];
          for (int j = 0; j < i; ++j) v += T::cc[i][j] / h * stages(static_cast<std::size_t>(j), a);
          r[a] = v;
        }
        solve_stage(hg, r.data(), &stages(static_cast<std::size_t>(i), 0));
      }
      for (std::size_t a = 0; a < ny; ++a) {
        double v = y[a], e = 0.0;
        for (int i = 0; i < T::stages; ++i) {
          v += T::m[i] * stages(static_cast<std::size_t>(i), a);
          e += T::e[i] * stages(static_cast<std::size_t>(i), a);
        }
        y1[a] = v;
        err[a] = e;
      }
      const double en = error_norm(y);
      if (!(en <= 1.0)) {  // also NaN: a stage left the finite numbers
        h *= std::isfinite(en) ? std::max(S::shrink_min, S::safety * std::pow(en, -1.0 / S::error_order))
                               : S::shrink_min;
        ++rejected;
        after_reject = true;
        continue;
      }
      const double t1 = land ? knots[kp] : t + h;
      t_grid[nstep + 1] = t1;
      loop.rhs(t1, y1.data(), f1.data(), nstep + 1, true, line);
      ++nfev;
      if (has_wall && !split) {
        // a contact onset or release inside the step: retake it up to the located root (the
        // regime is `inside`, the side a located event led to, so one crossing splits one step)
        const double pen1 = loop.aux[a_pen];
        if ((pen1 > 0.0) != inside && (pen0 > 0.0) == inside) {
          const double pend1 = penetration_rate();
          const double theta = hermite_root(pen0, pend0 * h, pen1, pend1 * h);
          if (1e-9 < theta && theta < 1.0 - 1e-9) {
            h = theta * h;
            split = true;
            continue;
          }
        }
      }
      int health = loop.divergence(y1.data());
      if (health == Status::running && !finite(f1)) health = Status::nonfinite;  // M singular there
      if (health != Status::running) {
        std::copy(y1.begin(), y1.end(), y);
        t = t1;
        ++nstep;
        status = health;
        break;
      }
      ++accepted;
      if (split) {
        ++events;
        inside = !inside;
      } else if (has_wall) {
        inside = loop.aux[a_pen] > 0.0;
      }
      // what the next step needs from the data at (t1, y1), before outputs overwrite it
      wall = has_wall && wall_on();
      stiff_terms(loop.l, loop.local.torque_limit, loop.local_gains.sigma, false, env, sl.M1, sl.D1, sl.K1);
      stiff_terms(loop.r, loop.remote.torque_limit, loop.remote_gains.sigma, wall, env, sr.M1, sr.D1, sr.K1);
      pen0 = loop.aux[a_pen];
      pend0 = penetration_rate();
      std::copy(loop.aux.begin(), loop.aux.end(), aux1.begin());
      std::copy(loop.l.terms.X.begin(), loop.l.terms.X.end(), lX1.begin());
      std::copy(loop.r.terms.X.begin(), loop.r.terms.X.end(), rX1.begin());
      // rows inside the step: the step's cubic Hermite interpolant, the right-hand side there
      const double hs = t1 - t;
      while (rec_ptr < nrec && rec_t[rec_ptr] < t1 - tol_t) {
        const double tau = rec_t[rec_ptr];
        const double th = (tau - t) / hs, om = 1.0 - th;
        const double h00 = (1.0 + 2.0 * th) * om * om, h10 = th * om * om * hs, h01 = th * th * (3.0 - 2.0 * th),
                     h11 = th * th * (th - 1.0) * hs;
        for (std::size_t a = 0; a < ny; ++a) ys[a] = h00 * y[a] + h10 * f0[a] + h01 * y1[a] + h11 * f1[a];
        loop.rhs(tau, ys.data(), fs.data(), nstep + 1, false, line);
        ++nfev;
        loop.lyapunov_v1_v3();
        loop.observed_energies(tau, ys.data(), nstep + 1, line, loop.aux[loop.ao(a_d_forward)],
                               loop.aux[loop.ao(a_d_backward)]);
        loop.record_row(tau, nstep + 1, ys.data(), out + rec_ptr * row_size, line);
        ++rec_ptr;
      }
      if (rec_ptr < nrec && rec_t[rec_ptr] <= t1 + tol_t) {
        loop.record_row(t1, nstep + 1, y1.data(), out + rec_ptr * row_size, line, aux1.data(), lX1.data(),
                        rX1.data());
        ++rec_ptr;
      }
      // the next step: grown by at most grow_max, not right after a rejection, and after a step
      // that landed on a knot at least the step the control wanted before the landing
      double fac = en == 0.0 ? S::grow_max
                             : std::min(S::grow_max, std::max(S::shrink_min, S::safety * std::pow(en, -1.0 / S::error_order)));
      if (after_reject) fac = std::min(fac, 1.0);
      double h_next = hs * fac;
      if (land && !split) h_next = std::max(h_next, std::min(wanted, hs * S::grow_max));
      std::copy(y1.begin(), y1.end(), y);
      f0 = f1;
      sl.M = sl.M1;
      sl.D = sl.D1;
      sl.K = sl.K1;
      sr.M = sr.M1;
      sr.D = sr.D1;
      sr.K = sr.K1;
      t = t1;
      h = h_next;
      ++nstep;
      split = false;
      after_reject = false;
    }
    c.t = t;
    c.h = h;
    c.nstep = static_cast<std::int64_t>(nstep);
    c.rec_ptr = static_cast<std::int64_t>(rec_ptr);
    c.knot = static_cast<std::int64_t>(kp);
    c.events = events;
    c.nfev = nfev;
    c.accepted = accepted;
    c.rejected = rejected;
    c.inside = inside ? 1 : 0;
    return status;
  }
};

}  // namespace bilateral
