// Small dense row-major matrices and vectors of doubles, the core's only containers.
#pragma once

#include <cstddef>
#include <vector>

namespace bilateral {

using Vector = std::vector<double>;

/// A dense row-major matrix, sized once (rows x cols), its storage never reallocated.
struct Matrix {
  std::size_t rows = 0, cols = 0;
  Vector v;

  Matrix() = default;
  Matrix(std::size_t r, std::size_t c) : rows(r), cols(c), v(r * c, 0.0) {}
  double& operator()(std::size_t i, std::size_t j) { return v[i * cols + j]; }
  double operator()(std::size_t i, std::size_t j) const { return v[i * cols + j]; }
  double* data() { return v.data(); }
  const double* data() const { return v.data(); }
};

}  // namespace bilateral
