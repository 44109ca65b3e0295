// The few dense solves the per-step code needs: Cholesky of the inertia matrix, the inverse
// of the z x z Gram matrix J J^T. The same arithmetic as bilateral.sim.kernel and
// bilateral.subtask.
#pragma once

#include <cmath>
#include <limits>

#include "../matrix.hpp"

namespace bilateral {

/// Lower Cholesky factor L of the symmetric A; false when A is not numerically positive definite.
inline bool cholesky_factor(const Matrix& A, Matrix& L) {
  const std::size_t n = A.rows;
  for (std::size_t i = 0; i < n; ++i) {
    for (std::size_t j = 0; j <= i; ++j) {
      double s = A(i, j);
      for (std::size_t k = 0; k < j; ++k) s -= L(i, k) * L(j, k);
      if (i == j) {
        if (!(s > 0.0)) return false;
        L(i, i) = std::sqrt(s);
      } else {
        L(i, j) = s / L(j, j);
      }
    }
  }
  return true;
}

/// x = (L L^T)^-1 b for the lower Cholesky factor L.
inline void cholesky_solve(const Matrix& L, const double* b, double* x) {
  const std::size_t n = L.rows;
  for (std::size_t i = 0; i < n; ++i) {
    double s = b[i];
    for (std::size_t k = 0; k < i; ++k) s -= L(i, k) * x[k];
    x[i] = s / L(i, i);
  }
  for (std::size_t i = n; i-- > 0;) {
    double s = x[i];
    for (std::size_t k = i + 1; k < n; ++k) s -= L(k, i) * x[k];
    x[i] = s / L(i, i);
  }
}

/// x = A^-1 b for a symmetric positive definite A (L is scratch); x is NaN when A is not.
inline void spd_solve(const Matrix& A, const double* b, double* x, Matrix& L) {
  const std::size_t n = A.rows;
  if (!cholesky_factor(A, L)) {
    for (std::size_t i = 0; i < n; ++i) x[i] = std::numeric_limits<double>::quiet_NaN();
    return;
  }
  cholesky_solve(L, b, x);
}

/// The inverse of a small square matrix by Gauss-Jordan with partial pivoting (A is destroyed);
/// returns the determinant, 0 when singular (out is then undefined).
inline double small_inverse_into(Matrix& A, Matrix& out) {
  const std::size_t z = A.rows;
  if (z == 2) {
    const double det = A(0, 0) * A(1, 1) - A(0, 1) * A(1, 0);
    if (det == 0.0) return 0.0;
    const double a00 = A(0, 0);
    out(0, 0) = A(1, 1) / det;
    out(1, 1) = a00 / det;
    out(0, 1) = -A(0, 1) / det;
    out(1, 0) = -A(1, 0) / det;
    return det;
  }
  for (std::size_t i = 0; i < z; ++i)
    for (std::size_t j = 0; j < z; ++j) out(i, j) = i == j ? 1.0 : 0.0;
  double det = 1.0;
  for (std::size_t col = 0; col < z; ++col) {
    std::size_t piv = col;
    for (std::size_t r = col + 1; r < z; ++r)
      if (std::abs(A(r, col)) > std::abs(A(piv, col))) piv = r;
    if (A(piv, col) == 0.0) return 0.0;
    if (piv != col) {
      det = -det;
      for (std::size_t j = 0; j < z; ++j) {
        std::swap(A(col, j), A(piv, j));
        std::swap(out(col, j), out(piv, j));
      }
    }
    const double p = A(col, col);
    det *= p;
    for (std::size_t j = 0; j < z; ++j) {
      A(col, j) /= p;
      out(col, j) /= p;
    }
    for (std::size_t r = 0; r < z; ++r) {
      if (r == col) continue;
      const double f = A(r, col);
      if (f != 0.0) {
        for (std::size_t j = 0; j < z; ++j) {
          A(r, j) -= f * A(col, j);
          out(r, j) -= f * out(col, j);
        }
      }
    }
  }
  return det;
}

}  // namespace bilateral
