// The expression program evaluator: a postfix program of (opcode, argument) pairs, the format
// bilateral.expression's parser writes (a delay profile d(t) of kind "expression"). A program
// is checked once, when a profile is built (unknown opcodes, stack under- or overflow, not
// exactly one result are refused by name); evaluating a checked program cannot fail.
#pragma once

#include <cmath>
#include <stdexcept>
#include <string>

#include "../matrix.hpp"

namespace bilateral {

/// The opcodes of bilateral.expression (OP_CONST .. OP_ATAN2), in its order.
enum class Op {
  constant = 0, t, add, sub, mul, div, pow, neg, sin, cos, tan, asin, acos, atan, sinh, cosh, tanh, exp, log, sqrt,
  abs, min, max, atan2
};

/// The deepest stack a program may use (bilateral.expression.MAX_STACK).
constexpr std::size_t kMaxStack = 64;

inline bool is_binary(int op) {
  return (op >= static_cast<int>(Op::add) && op <= static_cast<int>(Op::pow)) ||
         (op >= static_cast<int>(Op::min) && op <= static_cast<int>(Op::atan2));
}

inline bool is_unary(int op) { return op >= static_cast<int>(Op::neg) && op <= static_cast<int>(Op::abs); }

/// Throws std::invalid_argument unless `program` is a well-formed program.
inline void check_program(const Vector& program) {
  if (program.size() % 2 != 0 || program.empty())
    throw std::invalid_argument("expression program: expected (opcode, argument) pairs, got " +
                                std::to_string(program.size()) + " numbers");
  std::size_t sp = 0;
  for (std::size_t k = 0; k < program.size() / 2; ++k) {
    const double code = program[2 * k];
    if (!(code >= 0.0 && code <= static_cast<double>(Op::atan2)) || code != std::floor(code))
      throw std::invalid_argument("expression program: opcode " + std::to_string(code) + " at " + std::to_string(k) +
                                  " is not one of 0.." + std::to_string(static_cast<int>(Op::atan2)));
    const int op = static_cast<int>(code);
    if (op == static_cast<int>(Op::constant) || op == static_cast<int>(Op::t)) {
      if (++sp > kMaxStack) throw std::invalid_argument("expression program: deeper than the stack of 64");
    } else if (is_binary(op)) {
      if (sp < 2) throw std::invalid_argument("expression program: a binary operation without two operands");
      --sp;
    } else if (sp < 1) {
      throw std::invalid_argument("expression program: a unary operation without an operand");
    }
  }
  if (sp != 1) throw std::invalid_argument("expression program: leaves " + std::to_string(sp) + " results, not 1");
}

inline double apply_unary(Op op, double a) {
  switch (op) {
    case Op::neg: return -a;
    case Op::sin: return std::sin(a);
    case Op::cos: return std::cos(a);
    case Op::tan: return std::tan(a);
    case Op::asin: return std::asin(a);
    case Op::acos: return std::acos(a);
    case Op::atan: return std::atan(a);
    case Op::sinh: return std::sinh(a);
    case Op::cosh: return std::cosh(a);
    case Op::tanh: return std::tanh(a);
    case Op::exp: return std::exp(a);
    case Op::log: return std::log(a);
    case Op::sqrt: return std::sqrt(a);
    case Op::abs: return std::fabs(a);
    default: return std::nan("");
  }
}

inline double apply_binary(Op op, double a, double b) {
  switch (op) {
    case Op::add: return a + b;
    case Op::sub: return a - b;
    case Op::mul: return a * b;
    case Op::div: return a / b;
    case Op::pow: return std::pow(a, b);
    case Op::min:  // NaN propagates; the first argument on ties
      if (std::isnan(a) || std::isnan(b)) return std::nan("");
      return a <= b ? a : b;
    case Op::max:
      if (std::isnan(a) || std::isnan(b)) return std::nan("");
      return a >= b ? a : b;
    case Op::atan2: return std::atan2(a, b);
    default: return std::nan("");
  }
}

/// The value of a checked program at time t [s].
inline double evaluate_program(const Vector& program, double t) {
  double stack[kMaxStack];
  std::size_t sp = 0;
  for (std::size_t k = 0; k < program.size() / 2; ++k) {
    const Op op = static_cast<Op>(static_cast<int>(program[2 * k]));
    if (op == Op::constant) {
      stack[sp++] = program[2 * k + 1];
    } else if (op == Op::t) {
      stack[sp++] = t;
    } else if (is_binary(static_cast<int>(op))) {
      --sp;
      stack[sp - 1] = apply_binary(op, stack[sp - 1], stack[sp]);
    } else {
      stack[sp - 1] = apply_unary(op, stack[sp - 1]);
    }
  }
  return stack[0];
}

}  // namespace bilateral
