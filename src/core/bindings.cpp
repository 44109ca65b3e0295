// The core's entry points for Python (nanobind): a side's model, gains, law and simulated
// robot. Arrays cross as NumPy arrays: inputs are copied into the core's own model, outputs
// are views of the core's buffers that keep their owner alive.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/vector.h>

#include <cmath>
#include <stdexcept>
#include <string>

#include "side.hpp"

namespace nb = nanobind;
using namespace bilateral;

namespace {

using In1 = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using In2 = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using Out1 = nb::ndarray<double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using View = nb::ndarray<nb::numpy, double>;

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

SideModel side_model(const In2& geometry, double gravity, bool is_remote, const In1& torque_limit, int subtask_code,
                     const In2& Q, const In1& c, double subtask_gain, int environment, const In1& environment_params,
                     const std::vector<In1>& operator_force) {
  if (geometry.shape(0) != 4) throw std::invalid_argument("geometry: expected 4 rows (length, lever, mass, inertia)");
  SideModel m;
  const std::size_t n = geometry.shape(1);
  const double* g = geometry.data();
  m.robot.length.assign(g, g + n);
  m.robot.lever.assign(g + n, g + 2 * n);
  m.robot.mass.assign(g + 2 * n, g + 3 * n);
  m.robot.inertia.assign(g + 3 * n, g + 4 * n);
  m.robot.gravity = gravity;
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

}  // namespace

NB_MODULE(_core, m) {
  m.doc() = "bilateral's compiled core: everything that runs per time step (C++17)";

  nb::class_<SideModel>(m, "SideModel", "One side's immutable model (planar chain), built from a plan's arrays.")
      .def(nb::new_(&side_model), nb::kw_only(), nb::arg("geometry"), nb::arg("gravity"), nb::arg("is_remote"),
           nb::arg("torque_limit"), nb::arg("subtask_code"), nb::arg("Q"), nb::arg("c"), nb::arg("subtask_gain"),
           nb::arg("environment"), nb::arg("environment_params"), nb::arg("operator_force"))
      .def_prop_ro("dof", &SideModel::dof);

  nb::class_<PlanarLaw>(m, "PlanarLaw", "The law of eq. (7) for one planar side, its gains and last outputs.")
      .def(
          "__init__",
          [](PlanarLaw* self, const SideModel& model, const In1& phi, const In1& sigma, int shaping, double b) {
            LawGains g{vector_of(phi), vector_of(sigma), shaping_of(shaping), b};
            new (self) PlanarLaw(model, g);
          },
          nb::kw_only(), nb::arg("model"), nb::arg("phi"), nb::arg("sigma"), nb::arg("shaping"), nb::arg("b"))
      .def(
          "outputs",
          [](PlanarLaw& s, double t, const In1& y, nb::object peer) {
            check_state("y", y.shape(0), 2 * s.model.dof());
            if (peer.is_none()) return s.outputs(t, y.data(), nullptr, false);
            const In1 p = nb::cast<In1>(peer);
            check_state("peer", p.shape(0), SideModel::task_dim);
            return s.outputs(t, y.data(), p.data(), true);
          },
          nb::arg("t"), nb::arg("y"), nb::arg("peer").none(),
          "Eq. (7) at time t [s] and y = [q, qd] against the peer's position [m] (None: uncoupled); "
          "returns the dissipation term of Remark 5 [N m].")
#define BILATERAL_VIEW(name, expr) \
  .def_prop_ro(name, [](PlanarLaw& s) { return view(expr, nb::find(&s)); }, nb::rv_policy::reference)
      BILATERAL_VIEW("q", s.data.q) BILATERAL_VIEW("qd", s.data.qd) BILATERAL_VIEW("X", s.data.terms.X)
      BILATERAL_VIEW("Xdot", s.data.Xdot) BILATERAL_VIEW("M", s.data.terms.M) BILATERAL_VIEW("C", s.data.terms.C)
      BILATERAL_VIEW("G", s.data.terms.G) BILATERAL_VIEW("J", s.data.terms.J)
      BILATERAL_VIEW("Jdot", s.data.terms.Jdot) BILATERAL_VIEW("e", s.data.e) BILATERAL_VIEW("zeta", s.data.zeta)
      BILATERAL_VIEW("zetad", s.data.zetad) BILATERAL_VIEW("ste", s.data.ste)
      BILATERAL_VIEW("tau_cmd", s.data.tau_cmd) BILATERAL_VIEW("tau", s.data.tau)
      BILATERAL_VIEW("coordination", s.data.coordination) BILATERAL_VIEW("F", s.data.F)
      BILATERAL_VIEW("phi", s.gains.phi) BILATERAL_VIEW("sigma", s.gains.sigma)
#undef BILATERAL_VIEW
      .def(
          "operator_encoding",
          [](PlanarLaw& s, std::size_t axis) {
            if (axis >= s.model.operator_force.size()) throw nb::index_error("operator force axis");
            return view(s.model.operator_force[axis].enc, nb::find(&s));
          },
          nb::arg("axis"), nb::rv_policy::reference,
          "The encoding of an axis' operator force profile (a view: a constant's value may be set in place).");

  nb::class_<SimulatedPlanar>(m, "SimulatedPlanar",
                              "A planar robot integrated by RK4 over a tick with the torque held (eq. 1).")
      .def(nb::init<SideModel>(), nb::arg("model"))
      .def(
          "step",
          [](SimulatedPlanar& s, double t, double h, Out1 y, const In1& tau) {
            check_state("y", y.shape(0), 2 * s.model.dof());
            check_state("tau", tau.shape(0), s.model.dof());
            if (!(h > 0.0) || !std::isfinite(h)) throw std::invalid_argument("h: expected a finite step > 0 [s]");
            s.step(t, h, y.data(), tau.data());
          },
          nb::arg("t"), nb::arg("h"), nb::arg("y").noconvert(), nb::arg("tau"),
          "Advance y = [q, qd] in place by h [s] from t [s] with tau [N m] held.")
      .def(
          "operator_encoding",
          [](SimulatedPlanar& s, std::size_t axis) {
            if (axis >= s.model.operator_force.size()) throw nb::index_error("operator force axis");
            return view(s.model.operator_force[axis].enc, nb::find(&s));
          },
          nb::arg("axis"), nb::rv_policy::reference);

  nb::class_<PlanarTick>(m, "PlanarTick",
                         "A live planar side's tick on its simulated robot: law, passivity observer, plant, law.")
      .def(
          "__init__",
          [](PlanarTick* self, PlanarLaw& law, SimulatedPlanar& plant, double h, bool tdpa, double start_energy) {
            new (self) PlanarTick(&law, &plant, h, tdpa, start_energy);
          },
          nb::kw_only(), nb::arg("law"), nb::arg("plant"), nb::arg("h"), nb::arg("tdpa"), nb::arg("start_energy"),
          nb::keep_alive<1, 2>(), nb::keep_alive<1, 3>())
      .def(
          "step",
          [](PlanarTick& s, double t, Out1 y_side, Out1 y_plant, nb::object peer, double peer_energy) {
            const std::size_t m = 2 * s.law->model.dof();
            check_state("y_side", y_side.shape(0), m);
            check_state("y_plant", y_plant.shape(0), m);
            const bool has_energy = !std::isnan(peer_energy);
            if (peer.is_none()) {
              s.step(t, y_side.data(), y_plant.data(), nullptr, false, has_energy, peer_energy);
              return;
            }
            const In1 p = nb::cast<In1>(peer);
            check_state("peer", p.shape(0), SideModel::task_dim);
            s.step(t, y_side.data(), y_plant.data(), p.data(), true, has_energy, peer_energy);
          },
          nb::arg("t"), nb::arg("y_side").noconvert(), nb::arg("y_plant").noconvert(), nb::arg("peer").none(),
          nb::arg("peer_energy"),
          "One tick from t [s]: y_side and y_plant ([q, qd]) advanced in place by h; peer [m] None "
          "uncoupled; peer_energy [J] NaN when none was received.")
      .def_prop_ro(
          "energy", [](PlanarTick& s) { return view(s.observer.state, nb::find(&s)); }, nb::rv_policy::reference,
          "[energy_in, energy_out, peer_energy_in, observed, damper] (a view): the observer's [J] and its damper "
          "[N s/m].");
}
