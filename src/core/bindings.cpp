// The core's entry points for Python (nanobind): a side's model, gains, law and simulated
// robot. Arrays cross as NumPy arrays: inputs are copied into the core's own model, outputs
// are views of the core's buffers that keep their owner alive.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/pair.h>
#include <nanobind/stl/tuple.h>
#include <nanobind/stl/vector.h>

#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <string>

#include "closed_loop.hpp"
#include "integrate/rk4.hpp"
#include "integrate/ros34pw2.hpp"
#include "side.hpp"

namespace nb = nanobind;
using namespace bilateral;

namespace {

using In1 = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using In2 = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using Out1 = nb::ndarray<double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using View = nb::ndarray<nb::numpy, double>;
using Out2 = nb::ndarray<double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using Index1 = nb::ndarray<const std::int64_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using Counters1 = nb::ndarray<std::int64_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;

Vector vector_of(const In1& a) { return Vector(a.data(), a.data() + a.shape(0)); }

Matrix matrix_of(const In2& a) {
  Matrix m(a.shape(0), a.shape(1));
  for (std::size_t i = 0; i < m.v.size(); ++i) m.v[i] = a.data()[i];
  return m;
}

View view(Vector& v, nb::handle owner) {
  std::size_t shape[1] = {v.size()};
  return View(v.data(), 1, shape, owner);
}

View view(Matrix& m, nb::handle owner) {
  std::size_t shape[2] = {m.rows, m.cols};
  return View(m.data(), 2, shape, owner);
}

using IndexIn1 = nb::ndarray<const std::int64_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;

/// A side's model: a planar chain from `geometry` (4 x n: length, lever, mass, inertia) and
/// `gravity`, or a kinematic tree from `tree_constants` and `tree_indices` (the packing of
/// bilateral.robots.tree_dynamics.pack_tree: [n, end body, parents..., kinds...]) with its task rows.
SideModel side_model(nb::object geometry, double gravity, bool is_remote, const In1& torque_limit, int subtask_code,
                     const In2& Q, const In1& c, double subtask_gain, int environment, const In1& environment_params,
                     const std::vector<In1>& operator_force, nb::object tree_constants, nb::object tree_indices,
                     nb::object task_rows, bool gravity_compensation) {
  SideModel m;
  m.gravity_compensation = gravity_compensation;
  if (!tree_constants.is_none()) {
    if (!geometry.is_none()) throw std::invalid_argument("geometry and tree_constants: expected one robot, not both");
    const In1 tf = nb::cast<In1>(tree_constants);
    const IndexIn1 ti = nb::cast<IndexIn1>(tree_indices);
    const std::int64_t* t = ti.data();
    if (ti.shape(0) < 2 || t[0] < 1 || ti.shape(0) != static_cast<std::size_t>(2 + 2 * t[0]))
      throw std::invalid_argument("tree_indices: expected [n, end body, n parents, n kinds]");
    const std::size_t n = static_cast<std::size_t>(t[0]);
    m.robot.kind = RobotKind::tree;
    m.robot.tree.constants = vector_of(tf);
    m.robot.tree.end_body = static_cast<int>(t[1]);
    for (std::size_t i = 0; i < n; ++i) {
      m.robot.tree.parent.push_back(static_cast<int>(t[2 + i]));
      m.robot.tree.prismatic.push_back(static_cast<int>(t[2 + n + i]));
    }
    const IndexIn1 rows = nb::cast<IndexIn1>(task_rows);
    m.robot.task_rows.clear();
    for (std::size_t j = 0; j < rows.shape(0); ++j) {
      if (rows.data()[j] < 0) throw std::invalid_argument("task_rows: expected axes 0, 1 or 2");
      m.robot.task_rows.push_back(static_cast<std::size_t>(rows.data()[j]));
    }
  } else {
    const In2 geo = nb::cast<In2>(geometry);
    if (geo.shape(0) != 4) throw std::invalid_argument("geometry: expected 4 rows (length, lever, mass, inertia)");
    const std::size_t n = geo.shape(1);
    const double* g = geo.data();
    PlanarModel& p = m.robot.planar;
    p.length.assign(g, g + n);
    p.lever.assign(g + n, g + 2 * n);
    p.mass.assign(g + 2 * n, g + 3 * n);
    p.inertia.assign(g + 3 * n, g + 4 * n);
    p.gravity = gravity;
  }
  m.is_remote = is_remote;
  m.torque_limit = vector_of(torque_limit);
  m.subtask.code = subtask_code;
  m.subtask.Q = matrix_of(Q);
  m.subtask.c = vector_of(c);
  m.subtask.gain = subtask_gain;
  if (environment != 0 && environment != 1)
    throw std::invalid_argument("environment code " + std::to_string(environment) + ": expected 0 none or 1 wall");
  m.environment = static_cast<Environment>(environment);
  m.environment_params = vector_of(environment_params);
  for (const auto& op : operator_force) m.operator_force.emplace_back(vector_of(op));
  m.check();
  return m;
}

void check_state(const char* what, std::size_t size, std::size_t expected) {
  if (size != expected)
    throw std::invalid_argument(std::string(what) + ": expected " + std::to_string(expected) + " entries, got " +
                                std::to_string(size));
}

std::vector<std::size_t> offsets_of(const Index1& a, const char* what) {
  std::vector<std::size_t> out(a.shape(0));
  for (std::size_t k = 0; k < out.size(); ++k) {
    if (a.data()[k] < 0) throw std::invalid_argument(std::string(what) + " offsets: expected entries >= 0");
    out[k] = static_cast<std::size_t>(a.data()[k]);
  }
  return out;
}

/// The delay line over the caller's arrays, checked against the loop's columns and the steps used.
DelayLine delay_line(const ClosedLoop& loop, const In1& t_grid, Out2& hist_val, Out2& hist_der,
                     std::size_t last_index) {
  if (hist_val.shape(0) != hist_der.shape(0) || hist_val.shape(1) != hist_der.shape(1))
    throw std::invalid_argument("hist_val and hist_der: expected the same shape");
  check_state("hist_val columns", hist_val.shape(1), loop.columns);
  if (t_grid.shape(0) < 2 || last_index >= t_grid.shape(0) || last_index >= hist_val.shape(0))
    throw std::invalid_argument("t_grid, hist_val: expected at least 2 grid times and rows up to index " +
                                std::to_string(last_index));
  return DelayLine{t_grid.data(), hist_val.data(), hist_der.data(), loop.columns};
}

/// The shaping's width [m]: finite and > 0 (law/shaping.hpp divides by it).
double checked_width(double width) {
  if (!(std::isfinite(width) && width > 0.0))
    throw std::invalid_argument("width " + std::to_string(width) + ": expected the shaping's width, a finite number > 0 m");
  return width;
}

ClosedLoop closed_loop(const SideModel& local, const SideModel& remote, const In1& phi,
                                    const In1& local_sigma, const In1& remote_sigma, int shaping, double b,
                                    double width, const In1& controller, int forward_code, const In1& forward_params,
                                    int backward_code, const In1& backward_params, double dmax_forward,
                                    double dmax_backward, double rate_limit, const Index1& state_offsets,
                                    const Index1& history_offsets, const Index1& aux_offsets,
                                    const Index1& row_offsets) {
  LawGains lg{vector_of(phi), vector_of(local_sigma), shaping_of(shaping), b, checked_width(width)};
  LawGains rg{vector_of(phi), vector_of(remote_sigma), shaping_of(shaping), b, width};
  Layouts at{offsets_of(state_offsets, "state"), offsets_of(history_offsets, "history"),
             offsets_of(aux_offsets, "aux"), offsets_of(row_offsets, "row")};
  return ClosedLoop(local, remote, lg, rg, Controller(vector_of(controller)),
                          DelayProfile(forward_code, vector_of(forward_params)),
                          DelayProfile(backward_code, vector_of(backward_params)), dmax_forward, dmax_backward,
                          rate_limit, at);
}

}  // namespace

NB_MODULE(_core, m) {
  m.doc() = "bilateral's compiled core: everything that runs per time step (C++17)";

  nb::class_<SideModel>(m, "SideModel", "One side's immutable model (planar chain), built from a plan's arrays.")
      .def(nb::new_(&side_model), nb::kw_only(), nb::arg("geometry").none(), nb::arg("gravity"), nb::arg("is_remote"),
           nb::arg("torque_limit"), nb::arg("subtask_code"), nb::arg("Q"), nb::arg("c"), nb::arg("subtask_gain"),
           nb::arg("environment"), nb::arg("environment_params"), nb::arg("operator_force"),
           nb::arg("tree_constants").none() = nb::none(), nb::arg("tree_indices").none() = nb::none(),
           nb::arg("task_rows").none() = nb::none(), nb::arg("gravity_compensation") = true)
      .def_prop_ro("dof", &SideModel::dof);

  nb::class_<SideLaw>(m, "SideLaw", "The law of eq. (7) for one planar side, its gains and last outputs.")
      .def(
          "__init__",
          [](SideLaw* self, const SideModel& model, const In1& phi, const In1& sigma, int shaping, double b,
             double width) {
            LawGains g{vector_of(phi), vector_of(sigma), shaping_of(shaping), b, checked_width(width)};
            new (self) SideLaw(model, g);
          },
          nb::kw_only(), nb::arg("model"), nb::arg("phi"), nb::arg("sigma"), nb::arg("shaping"), nb::arg("b"),
          nb::arg("width"))
      .def(
          "outputs",
          [](SideLaw& s, double t, const In1& y, nb::object peer) {
            check_state("y", y.shape(0), 2 * s.model.dof());
            if (peer.is_none()) return s.outputs(t, y.data(), nullptr, false);
            const In1 p = nb::cast<In1>(peer);
            check_state("peer", p.shape(0), s.model.task_dim());
            return s.outputs(t, y.data(), p.data(), true);
          },
          nb::arg("t"), nb::arg("y"), nb::arg("peer").none(),
          "Eq. (7) at time t [s] and y = [q, qd] against the peer's position [m] (None: uncoupled); "
          "returns the dissipation term of Remark 5 [N m].")
#define BILATERAL_VIEW(name, expr) \
  .def_prop_ro(name, [](SideLaw& s) { return view(expr, nb::find(&s)); }, nb::rv_policy::reference)
      BILATERAL_VIEW("q", s.data.q) BILATERAL_VIEW("qd", s.data.qd) BILATERAL_VIEW("X", s.data.terms.X)
      BILATERAL_VIEW("Xdot", s.data.Xdot) BILATERAL_VIEW("M", s.data.terms.M) BILATERAL_VIEW("C", s.data.terms.C)
      BILATERAL_VIEW("G", s.data.terms.G) BILATERAL_VIEW("J", s.data.terms.J)
      BILATERAL_VIEW("Jdot", s.data.terms.Jdot) BILATERAL_VIEW("e", s.data.e) BILATERAL_VIEW("zeta", s.data.zeta)
      BILATERAL_VIEW("zetad", s.data.zetad) BILATERAL_VIEW("ste", s.data.ste)
      BILATERAL_VIEW("tau_cmd", s.data.tau_cmd) BILATERAL_VIEW("tau", s.data.tau)
      BILATERAL_VIEW("coordination", s.data.coordination) BILATERAL_VIEW("F", s.data.F)
      BILATERAL_VIEW("phi", s.gains.phi) BILATERAL_VIEW("sigma", s.gains.sigma)
      BILATERAL_VIEW("torque_limit", s.model.torque_limit)
#undef BILATERAL_VIEW
      .def(
          "operator_encoding",
          [](SideLaw& s, std::size_t axis) {
            if (axis >= s.model.operator_force.size()) throw nb::index_error("operator force axis");
            return view(s.model.operator_force[axis].enc, nb::find(&s));
          },
          nb::arg("axis"), nb::rv_policy::reference,
          "The encoding of an axis' operator force profile (a view: a constant's value may be set in place).");

  nb::class_<SimulatedPlant>(m, "SimulatedPlant",
                              "A planar robot integrated by RK4 over a tick with the torque held (eq. 1).")
      .def(nb::init<SideModel>(), nb::arg("model"))
      .def(
          "step",
          [](SimulatedPlant& s, double t, double h, Out1 y, const In1& tau) {
            check_state("y", y.shape(0), 2 * s.model.dof());
            check_state("tau", tau.shape(0), s.model.dof());
            if (!(h > 0.0) || !std::isfinite(h)) throw std::invalid_argument("h: expected a finite step > 0 [s]");
            s.step(t, h, y.data(), tau.data());
          },
          nb::arg("t"), nb::arg("h"), nb::arg("y").noconvert(), nb::arg("tau"),
          "Advance y = [q, qd] in place by h [s] from t [s] with tau [N m] held.")
      .def(
          "operator_encoding",
          [](SimulatedPlant& s, std::size_t axis) {
            if (axis >= s.model.operator_force.size()) throw nb::index_error("operator force axis");
            return view(s.model.operator_force[axis].enc, nb::find(&s));
          },
          nb::arg("axis"), nb::rv_policy::reference);

  nb::class_<PassivityObserver>(m, "PassivityObserver",
                                 "A live side's passivity observer and, for TDPA, its controller (law/passivity.hpp).")
      .def(
          "__init__",
          [](PassivityObserver* self, bool tdpa, double energy_margin, double start_energy) {
            if (!(energy_margin >= 0.0)) throw std::invalid_argument("energy_margin: expected >= 0 [J]");
            new (self) PassivityObserver(tdpa, energy_margin, start_energy);
          },
          nb::kw_only(), nb::arg("tdpa"), nb::arg("energy_margin"), nb::arg("start_energy"))
      .def(
          "step",
          [](PassivityObserver& o, double h, SideLaw& law, double peer_energy) {
            if (!(h > 0.0) || !std::isfinite(h)) throw std::invalid_argument("h: expected a finite tick > 0 [s]");
            o.step(h, law.model.torque_limit, law.data, !std::isnan(peer_energy), peer_energy);
          },
          nb::arg("h"), nb::arg("law"), nb::arg("peer_energy"),
          "One tick of h [s] after law.outputs (its coordination and torques changed in place when the damper "
          "acts); peer_energy [J] NaN when none was received.")
      .def_prop_ro(
          "energy", [](PassivityObserver& o) { return view(o.state, nb::find(&o)); }, nb::rv_policy::reference,
          "[energy_in, energy_out, peer_energy_in, observed, damper] (a view) [J], [N s/m].");

  nb::class_<SideTick>(m, "SideTick",
                       "A live side's tick on its simulated robot: law, passivity observer, plant, law.")
      .def(
          "__init__",
          [](SideTick* self, SideLaw& law, SimulatedPlant& plant, double h, bool tdpa, double energy_margin,
             double start_energy) {
            if (!(energy_margin >= 0.0)) throw std::invalid_argument("energy_margin: expected >= 0 [J]");
            new (self) SideTick(&law, &plant, h, tdpa, energy_margin, start_energy);
          },
          nb::kw_only(), nb::arg("law"), nb::arg("plant"), nb::arg("h"), nb::arg("tdpa"), nb::arg("energy_margin"),
          nb::arg("start_energy"), nb::keep_alive<1, 2>(), nb::keep_alive<1, 3>())
      .def(
          "step",
          [](SideTick& s, double t, Out1 y_side, Out1 y_plant, nb::object peer, double peer_energy) {
            const std::size_t m = 2 * s.law->model.dof();
            check_state("y_side", y_side.shape(0), m);
            check_state("y_plant", y_plant.shape(0), m);
            const bool has_energy = !std::isnan(peer_energy);
            if (peer.is_none()) {
              s.step(t, y_side.data(), y_plant.data(), nullptr, false, has_energy, peer_energy);
              return;
            }
            const In1 p = nb::cast<In1>(peer);
            check_state("peer", p.shape(0), s.law->model.task_dim());
            s.step(t, y_side.data(), y_plant.data(), p.data(), true, has_energy, peer_energy);
          },
          nb::arg("t"), nb::arg("y_side").noconvert(), nb::arg("y_plant").noconvert(), nb::arg("peer").none(),
          nb::arg("peer_energy"),
          "One tick from t [s]: y_side and y_plant ([q, qd]) advanced in place by h; peer [m] None "
          "uncoupled; peer_energy [J] NaN when none was received.")
      .def_prop_ro(
          "energy", [](SideTick& s) { return view(s.observer.state, nb::find(&s)); }, nb::rv_policy::reference,
          "[energy_in, energy_out, peer_energy_in, observed, damper] (a view): the observer's [J] and its damper "
          "[N s/m].");

  m.def(
      "planar_terms",
      [](const In2& geometry, double gravity, const In2& q, const In2& qd) {
        if (geometry.shape(0) != 4) throw std::invalid_argument("geometry: expected 4 rows (length, lever, mass, inertia)");
        const std::size_t n = geometry.shape(1), k = q.shape(0);
        if (n == 0 || q.shape(1) != n || qd.shape(0) != k || qd.shape(1) != n)
          throw std::invalid_argument("q, qd: expected (samples, " + std::to_string(n) + ") each");
        PlanarModel model;
        const double* g = geometry.data();
        model.length.assign(g, g + n);
        model.lever.assign(g + n, g + 2 * n);
        model.mass.assign(g + 2 * n, g + 3 * n);
        model.inertia.assign(g + 3 * n, g + 4 * n);
        model.gravity = gravity;
        model.check();
        RobotTerms t(n, 2, false);
        auto* out = new Vector(k * (2 * n * n + n + 2 + 4 * n));
        double* o = out->data();
        double *M = o, *C = M + k * n * n, *G = C + k * n * n, *X = G + k * n, *J = X + k * 2, *Jd = J + k * 2 * n;
        for (std::size_t s = 0; s < k; ++s) {
          planar_terms(model, q.data() + s * n, qd.data() + s * n, t.M, t.C, t.G, t.X, t.J, t.Jdot, t.work);
          std::copy(t.M.v.begin(), t.M.v.end(), M + s * n * n);
          std::copy(t.C.v.begin(), t.C.v.end(), C + s * n * n);
          std::copy(t.G.begin(), t.G.end(), G + s * n);
          std::copy(t.X.begin(), t.X.end(), X + s * 2);
          std::copy(t.J.v.begin(), t.J.v.end(), J + s * 2 * n);
          std::copy(t.Jdot.v.begin(), t.Jdot.v.end(), Jd + s * 2 * n);
        }
        nb::capsule owner(out, [](void* p) noexcept { delete static_cast<Vector*>(p); });
        const std::size_t sm[3] = {k, n, n}, sv[2] = {k, n}, sx[2] = {k, 2}, sj[3] = {k, 2, n};
        return std::make_tuple(View(M, 3, sm, owner), View(C, 3, sm, owner), View(G, 2, sv, owner),
                               View(X, 2, sx, owner), View(J, 3, sj, owner), View(Jd, 3, sj, owner));
      },
      nb::arg("geometry"), nb::arg("gravity"), nb::arg("q"), nb::arg("qd"),
      "A planar chain's terms at each row of q, qd (samples x n) [rad, rad/s]: (M, C, G, X, J, Jdot) with a "
      "leading samples axis (eqs. 1, 3).");
  m.def(
      "tree_terms",
      [](const In1& tree_constants, const IndexIn1& tree_indices, const In2& q, const In2& qd) {
        const std::int64_t* t = tree_indices.data();
        if (tree_indices.shape(0) < 2 || t[0] < 1 || tree_indices.shape(0) != static_cast<std::size_t>(2 + 2 * t[0]))
          throw std::invalid_argument("tree_indices: expected [n, end body, n parents, n kinds]");
        const std::size_t n = static_cast<std::size_t>(t[0]), k = q.shape(0);
        TreeModel model;
        model.constants = vector_of(tree_constants);
        model.end_body = static_cast<int>(t[1]);
        for (std::size_t i = 0; i < n; ++i) {
          model.parent.push_back(static_cast<int>(t[2 + i]));
          model.prismatic.push_back(static_cast<int>(t[2 + n + i]));
        }
        model.check();
        if (q.shape(1) != n || qd.shape(0) != k || qd.shape(1) != n)
          throw std::invalid_argument("q, qd: expected (samples, " + std::to_string(n) + ") each");
        TreeTerms d(n);
        auto* out = new Vector(k * (2 * n * n + n + 3 + 12 * n));
        double* o = out->data();
        double *M = o, *C = M + k * n * n, *G = C + k * n * n, *X = G + k * n, *J = X + k * 3, *Jd = J + k * 6 * n;
        for (std::size_t s = 0; s < k; ++s) {
          tree_terms(model, q.data() + s * n, qd.data() + s * n, d);
          std::copy(d.M.v.begin(), d.M.v.end(), M + s * n * n);
          std::copy(d.C.v.begin(), d.C.v.end(), C + s * n * n);
          std::copy(d.G.begin(), d.G.end(), G + s * n);
          std::copy(d.X3.begin(), d.X3.end(), X + s * 3);
          std::copy(d.J6.v.begin(), d.J6.v.end(), J + s * 6 * n);
          std::copy(d.Jd6.v.begin(), d.Jd6.v.end(), Jd + s * 6 * n);
        }
        nb::capsule owner(out, [](void* p) noexcept { delete static_cast<Vector*>(p); });
        const std::size_t sm[3] = {k, n, n}, sv[2] = {k, n}, sx[2] = {k, 3}, sj[3] = {k, 6, n};
        return std::make_tuple(View(M, 3, sm, owner), View(C, 3, sm, owner), View(G, 2, sv, owner),
                               View(X, 2, sx, owner), View(J, 3, sj, owner), View(Jd, 3, sj, owner));
      },
      nb::arg("tree_constants"), nb::arg("tree_indices"), nb::arg("q"), nb::arg("qd"),
      "A kinematic tree's terms (bilateral.robots.tree_dynamics.pack_tree) at each row of q, qd: (M, C, g, X3, "
      "J6, Jd6) with a leading samples axis, Pinocchio's layout (J6 linear rows 0-2, angular 3-5, world aligned).");
  m.def(
      "delay_values",
      [](int code, const In1& params, const In1& t) {
        const DelayProfile profile(code, vector_of(params));
        auto* out = new Vector(t.shape(0));
        for (std::size_t k = 0; k < t.shape(0); ++k) (*out)[k] = profile.value(t.data()[k]);
        nb::capsule owner(out, [](void* p) noexcept { delete static_cast<Vector*>(p); });
        const std::size_t shape[1] = {t.shape(0)};
        return View(out->data(), 1, shape, owner);
      },
      nb::arg("code"), nb::arg("params"), nb::arg("t"), "d(t) [s] of an encoded delay profile at each time, clipped at 0.");
  m.def(
      "status_codes",
      []() {
        return std::vector<std::pair<std::string, int>>{{"running", Status::running},
                                                        {"finished", Status::finished},
                                                        {"nonfinite", Status::nonfinite},
                                                        {"exploded", Status::exploded},
                                                        {"step_too_small", Status::step_too_small},
                                                        {"needs_room", Status::needs_room}};
      },
      "The integrators' statuses (name, code).");
  m.def("state_slot_names", &state_slot_names, "The core's state slots, in order (bilateral.sim.layout.STATE).");
  m.def("history_slot_names", &history_slot_names, "The delay line's slots (bilateral.sim.layout.HISTORY).");
  m.def("aux_slot_names", &aux_slot_names, "The outputs' slots (bilateral.sim.layout.AUX).");
  m.def("row_slot_names", &row_slot_names, "A recorded row's slots (bilateral.sim.layout.ROW).");
  m.def(
      "delay_value",
      [](int code, const In1& params, double t) { return DelayProfile(code, vector_of(params)).value(t); },
      nb::arg("code"), nb::arg("params"), nb::arg("t"), "d(t) [s] of an encoded delay profile, clipped at 0.");

  nb::class_<ClosedLoop>(m, "ClosedLoop",
                         "The offline closed loop of two robots (planar chains or kinematic trees) over the delayed "
                         "channel.")
      .def(nb::new_(&closed_loop), nb::kw_only(), nb::arg("local"), nb::arg("remote"), nb::arg("phi"),
           nb::arg("local_sigma"), nb::arg("remote_sigma"), nb::arg("shaping"), nb::arg("b"), nb::arg("width"),
           nb::arg("controller"),
           nb::arg("forward_code"), nb::arg("forward_params"), nb::arg("backward_code"), nb::arg("backward_params"),
           nb::arg("dmax_forward"), nb::arg("dmax_backward"), nb::arg("rate_limit"), nb::arg("state_offsets"),
           nb::arg("history_offsets"), nb::arg("aux_offsets"), nb::arg("row_offsets"))
      .def_prop_ro("state_size", [](const ClosedLoop& s) { return s.ny; })
      .def_prop_ro("history_columns", [](const ClosedLoop& s) { return s.columns; })
      .def_prop_ro(
          "aux", [](ClosedLoop& s) { return view(s.aux, nb::find(&s)); }, nb::rv_policy::reference,
          "The outputs of the last right-hand side (a view; bilateral.sim.layout.AUX).")
      .def(
          "rhs",
          [](ClosedLoop& s, double t, const In1& y, std::size_t nstep, bool store, const In1& t_grid,
             Out2 hist_val, Out2 hist_der) {
            check_state("y", y.shape(0), s.ny);
            DelayLine line = delay_line(s, t_grid, hist_val, hist_der, nstep);
            Vector dy(s.ny);
            s.rhs(t, y.data(), dy.data(), nstep, store, line);
            std::size_t shape[1] = {s.ny};
            auto* owned = new Vector(std::move(dy));
            nb::capsule owner(owned, [](void* p) noexcept { delete static_cast<Vector*>(p); });
            return View(owned->data(), 1, shape, owner);
          },
          nb::arg("t"), nb::arg("y"), nb::arg("nstep"), nb::arg("store"), nb::arg("t_grid"),
          nb::arg("hist_val").noconvert(), nb::arg("hist_der").noconvert(),
          "dy/dt at (t [s], y); with store the signals of y are written to the delay line at nstep first.")
      .def(
          "record_row",
          [](ClosedLoop& s, double t, std::size_t i, const In1& y, const In1& aux, const In1& x_local,
             const In1& x_remote, const In1& t_grid, Out2 hist_val, Out2 hist_der) {
            check_state("y", y.shape(0), s.ny);
            check_state("aux", aux.shape(0), s.aux.size());
            check_state("x_local", x_local.shape(0), s.z);
            check_state("x_remote", x_remote.shape(0), s.z);
            DelayLine line = delay_line(s, t_grid, hist_val, hist_der, i);
            const std::size_t size = s.at.row[kRowSlots];
            auto* row = new Vector(size, std::nan(""));
            s.record_row(t, i, y.data(), row->data(), line, aux.data(), x_local.data(), x_remote.data());
            nb::capsule owner(row, [](void* p) noexcept { delete static_cast<Vector*>(p); });
            const std::size_t shape[1] = {size};
            return View(row->data(), 1, shape, owner);
          },
          nb::arg("t"), nb::arg("i"), nb::arg("y"), nb::arg("aux"), nb::arg("x_local"), nb::arg("x_remote"),
          nb::arg("t_grid"), nb::arg("hist_val").noconvert(), nb::arg("hist_der").noconvert(),
          "The row recorded at time t [s] (grid index i) from the state y, the outputs aux and both end effectors' "
          "positions [m], with V = V1 + V2 + V3 + V4 (eqs. 15-18).")
      .def(
          "advance_rk4",
          [](ClosedLoop& s, std::size_t start, std::size_t stop, bool final, Out1 y, const In1& t_grid,
             Out2 hist_val, Out2 hist_der, const Index1& record_index, std::size_t rec_ptr, Out2 out) {
            check_state("y", y.shape(0), s.ny);
            if (start > stop) throw std::invalid_argument("start: expected <= stop");
            DelayLine line = delay_line(s, t_grid, hist_val, hist_der, stop);
            const std::size_t row_size = s.at.row[kRowSlots];
            if (out.shape(0) != record_index.shape(0)) throw std::invalid_argument("out: expected one row per record");
            check_state("out columns", out.shape(1), row_size);
            if (rec_ptr > record_index.shape(0)) throw std::invalid_argument("rec_ptr: beyond the records");
            Rk4<ClosedLoop> rk4(s);
            Rk4Outcome o;
            {
              nb::gil_scoped_release release;
              o = rk4.advance(start, stop, final, y.data(), line, record_index.data(), record_index.shape(0),
                              rec_ptr, out.data(), row_size);
            }
            return std::make_tuple(o.status, o.step, o.rec_ptr, o.events);
          },
          nb::arg("start"), nb::arg("stop"), nb::arg("final"), nb::arg("y").noconvert(), nb::arg("t_grid"),
          nb::arg("hist_val").noconvert(), nb::arg("hist_der").noconvert(), nb::arg("record_index"),
          nb::arg("rec_ptr"), nb::arg("out").noconvert(),
          "Classical RK4 over grid steps start .. stop - 1 (with final the state at t_grid[stop] too), y and the "
          "delay line in place, a row of out at each grid index of record_index; returns (status, step, rec_ptr, "
          "events).")
      .def(
          "advance_adaptive",
          [](ClosedLoop& s, Out1 y, Out1 fctl, Counters1 ictl, Out1 t_grid, Out2 hist_val, Out2 hist_der,
             const In1& record_times, Out2 out, const In1& knots, double t_pause, double rtol, double atol,
             double max_step) {
            check_state("y", y.shape(0), s.ny);
            check_state("fctl", fctl.shape(0), 2);
            check_state("ictl", ictl.shape(0), 8);
            const std::size_t capacity = t_grid.shape(0);
            if (hist_val.shape(0) != capacity || hist_der.shape(0) != capacity)
              throw std::invalid_argument("t_grid, hist_val, hist_der: expected the same number of rows");
            check_state("hist_val columns", hist_val.shape(1), s.columns);
            check_state("hist_der columns", hist_der.shape(1), s.columns);
            if (capacity < 2) throw std::invalid_argument("t_grid: expected room for at least 2 steps");
            if (knots.shape(0) < 1) throw std::invalid_argument("knots: expected at least the end time");
            const std::size_t row_size = s.at.row[kRowSlots];
            if (out.shape(0) != record_times.shape(0)) throw std::invalid_argument("out: expected one row per record");
            check_state("out columns", out.shape(1), row_size);
            if (!(rtol > 0.0) || !(atol > 0.0) || !(max_step > 0.0))
              throw std::invalid_argument("rtol, atol, max_step: expected > 0");
            const std::int64_t* c = ictl.data();
            AdaptiveCounters k{fctl.data()[0], fctl.data()[1], c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]};
            if (k.nstep < 0 || static_cast<std::size_t>(k.nstep) >= capacity || k.rec_ptr < 0 ||
                static_cast<std::size_t>(k.rec_ptr) > record_times.shape(0) || k.knot < 0 ||
                static_cast<std::size_t>(k.knot) >= knots.shape(0))
              throw std::invalid_argument("ictl: the counters do not fit the history, the records or the knots");
            if (!(k.h > 0.0) || !std::isfinite(k.t)) throw std::invalid_argument("fctl: expected [t, h > 0]");
            DelayLine line{t_grid.data(), hist_val.data(), hist_der.data(), s.columns};
            Ros34pw2<ClosedLoop> method(s, rtol, atol, max_step);
            int status;
            {
              nb::gil_scoped_release release;
              status = method.advance(y.data(), k, t_grid.data(), line, capacity, record_times.data(),
                                      record_times.shape(0), out.data(), row_size, knots.data(), knots.shape(0),
                                      t_pause);
            }
            fctl.data()[0] = k.t;
            fctl.data()[1] = k.h;
            std::int64_t* w = ictl.data();
            w[0] = k.nstep, w[1] = k.rec_ptr, w[2] = k.knot, w[3] = k.events, w[4] = k.nfev, w[5] = k.accepted,
            w[6] = k.rejected, w[7] = k.inside;
            return status;
          },
          nb::arg("y").noconvert(), nb::arg("fctl").noconvert(), nb::arg("ictl").noconvert(),
          nb::arg("t_grid").noconvert(), nb::arg("hist_val").noconvert(), nb::arg("hist_der").noconvert(),
          nb::arg("record_times"), nb::arg("out").noconvert(), nb::arg("knots"), nb::arg("t_pause"),
          nb::arg("rtol"), nb::arg("atol"), nb::arg("max_step"),
          "Adaptive ROS34PW2 steps from t = fctl[0] (proposed step fctl[1]) until t >= t_pause, the end, a "
          "divergence or a full history (status 5: enlarge it and call again); ictl = [step index, rows, knot "
          "index, contact events, right-hand sides, accepted, rejected, contact regime] carries the counters.")
      .def_prop_ro_static(
          "ros34pw2_tableau",
          [](nb::handle) {
            using T = Ros34pw2Tableau;
            std::vector<std::vector<double>> a, cc;
            for (int i = 0; i < 4; ++i) {
              a.emplace_back(T::a[i], T::a[i] + 4);
              cc.emplace_back(T::cc[i], T::cc[i] + 4);
            }
            return std::make_tuple(a, cc, std::vector<double>(T::c, T::c + 4), std::vector<double>(T::m, T::m + 4),
                                   std::vector<double>(T::e, T::e + 4), T::gamma);
          },
          "(a, cc, c, m, e, gamma): the transformed ROS34PW2 coefficients the core uses.");;
}
