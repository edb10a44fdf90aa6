"""Linearised stability of any controller on any scenario, with python-control.

The closed loop is the controller's sample-to-sample map (the zero-order
hold of :mod:`micbench.sim`, assumption A3)::

    z_k = (q_k, v_k, s_k, u_(k-1), d_k)  ->  z_(k+1)

with q, v the plant's coordinates and rates, s the controller's explicit
state (estimator ring, filter states), u_(k-1) the held command the
sensors read under and d the sensors' delay line (the measurements still in
it; empty without a delay). :func:`linearize` differentiates that map by central
finite differences around an operating point and returns a discrete
``control.StateSpace`` with ``dt`` equal to the control period. Nothing here
knows a particular controller: a user's plug-in is analysed the same way.

Constraints. Exact grasps remove directions from (q, v): c(q) = 0 and
J_c(q) v = 0. Perturbations off that manifold are pulled back by Baumgarte
stabilisation, which would show as spurious fast modes, and its neutral
directions would masquerade as marginal ones. The analysis therefore works
in the manifold's tangent space: an orthonormal basis T of the null space of
[[J_c, 0], [d(J_c v)/dq, J_c]] (the position and velocity constraints,
linearised), and A_reduced = T^T A T.

Finite-difference step (scale-aware): along each basis direction the step
is ``delta`` times the direction's scale: 1 (m, rad, m/s, rad/s) for the
plant and the controller state, the actuator limit for the held command.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from scipy.linalg import block_diag, null_space

from micbench.errors import ControllerError, MicbenchError, ScenarioError
from micbench.plant import make_plant
from micbench.scenario.loading import load_scenario
from micbench.scenario.overrides import grid_points
from micbench.sim.loop import simulate
from micbench.sim.records import command_names, momentum_conserved
from micbench.sim.sensors import SensorModel
from micbench.sim.steps import build_controller, control_sample, integrate_sample

__all__ = ["ClosedLoop", "closed_loop", "linearize", "StabilityReport", "stability_report", "DEFAULT_TOLERANCE",
           "stability_sweep", "modes_report", "CONTINUOUS_TOLERANCE", "Mode", "equilibrium", "saturated_actuators",
           "linearize_continuous", "state_matrix", "loop_stability", "port_matrices", "WRENCH_SCALE", "input_output_matrices"]

#: |spectral radius - 1| below this is "marginal"
DEFAULT_TOLERANCE = 1e-4


class ClosedLoop:
    """The sampled closed loop of one controller on one scenario, frozen at one sample time.

    Parameters
    ----------
    scenario : Scenario
    controller : str
    at : float, optional
        Operating point: the loop's state reached at this time of a run
        (default: the end of the scenario's run).
    """

    def __init__(self, scenario, controller="mic", *, loop_state=None, source=None, plant=None):
        # noise-free sensors (their biases and delay kept): the linearisation is of the deterministic loop
        spec = scenario.sensors
        quiet = dataclasses.replace(scenario, sensors=dataclasses.replace(
            spec, pose_noise=(0.0,) * len(spec.pose_noise), rate_noise=(0.0,) * len(spec.rate_noise), wrench_noise=0.0))
        self.scenario = quiet
        # any plant the loop can run (PlantInterface); by default the scenario's own
        self.plant = make_plant(quiet, source=source) if plant is None else plant
        self.controller_name = controller
        self.ctrl = build_controller(quiet, controller, source=source)
        self.sensors = SensorModel(quiet.sensors, quiet.simulation.control_rate, quiet.seed)
        q0, v0 = self.plant.initial_state()
        # initial_state fixes the task's grasp offsets from the t = 0 measurement
        first = control_sample(self.plant, self.ctrl, self.sensors, 0.0, q0, v0, None, np.zeros(self.plant.nu))
        own_state = self.ctrl.initial_state(first.measurement)
        self.native_state_size = len(own_state)
        # the sensors' delay line (if any) is loop state too: after the first read it holds the t = 0 sample
        delay_line = self.sensors.get_state()
        if loop_state is None:
            self.t0 = 0.0
            q, v, s, u = q0, v0, own_state, np.zeros(self.plant.nu)
        else:
            self.t0 = loop_state["t"]
            q, v, s, u = loop_state["q"], loop_state["v"], loop_state["controller_state"], loop_state["u_held"]
            if self.sensors.delay:
                if loop_state.get("sensor_state") is None:
                    raise ScenarioError("the run's state has no sensor delay line to start from (it stopped before its "
                                        "second sample)", source=source or scenario.name, field="sensors.delay")
                delay_line = np.asarray(loop_state["sensor_state"], float)
        self.nq, self.ns, self.nu, self.nd = len(q), len(s), len(u), len(delay_line)
        self.z0 = np.concatenate([q, v, s, u, delay_line])
        self.period = quiet.simulation.control_period
        names = self.plant.coordinate_names()  # one per coordinate, in order (PlantInterface)
        self.labels = (names + [f"{n} rate" for n in names]
                       + [f"controller state {i}" for i in range(self.ns)] + [f"held command {i}" for i in range(self.nu)]
                       + [f"sensor delay line {i}" for i in range(self.nd)])
        self.scales = np.concatenate([np.ones(2 * self.nq + self.ns), self.plant.command_limit, np.ones(self.nd)])

    @classmethod
    def from_result(cls, result, controller=None):
        """The loop at the last sample of a finished run (no second simulation)."""
        return cls(result.scenario, controller or result.controller, loop_state=result.extras["loop_state"])

    def split(self, z):
        """``(q, v, controller state, held command)`` of ``z`` (the sensor delay line, if any, is ``z[-nd:]``)."""
        nq, ns, nu = self.nq, self.ns, self.nu
        return z[:nq], z[nq:2 * nq], z[2 * nq:2 * nq + ns], z[2 * nq + ns:2 * nq + ns + nu]

    def delay_line(self, z):
        return z[len(z) - self.nd:]

    def loop_state(self, z=None):
        """The loop state at ``z`` (default the operating point) as a dict another :class:`ClosedLoop` starts from
        (``loop_state=``): the time, q, v, the controller's state, the held command and the sensors' delay line."""
        z = self.z0 if z is None else z
        q, v, s, u = self.split(z)
        return {"t": self.t0, "q": q, "v": v, "controller_state": s, "u_held": u,
                "sensor_state": self.delay_line(z) if self.nd else None}

    def sample(self, z, wrench=None):
        """:func:`~micbench.sim.control_sample` at ``z`` (the sensors' delay line set from it first)."""
        q, v, s, u_held = self.split(z)
        self.sensors.set_state(self.delay_line(z))
        return control_sample(self.plant, self.ctrl, self.sensors, self.t0, q, v, s, u_held, wrench)

    def step(self, z):
        """z_(k+1) = F(z_k) at the frozen sample time, shape (n,)."""
        return self.evaluate(z)[0]

    @property
    def ports(self):
        """The plant's ports (:meth:`micbench.plant.Plant.ports`): where :func:`linearize` can push and read."""
        return self.plant.ports()

    def port_reference(self, port, z=None):
        """The port frame's placement at ``z`` (default the operating point): ``(position, rotation)``, what
        :meth:`evaluate`'s displacement output is measured from."""
        q, v, _, _ = self.split(self.z0 if z is None else z)
        p, R, _ = self.plant.port_motion(q, v, port)
        return p, R

    def evaluate(self, z, port=None, wrench=None, reference=None, *, open_at=None, applied=None):
        """One sample with an external wrench held at ``port``: ``(z_(k+1), y_k)``.

        ``y_k`` (with a ``port``) is :meth:`output_labels`' signals at sample k: the port's displacement
        from ``reference`` (:meth:`port_reference`; position, then the angle in the plane or the rotation vector of
        R R_ref^T in space), its twist (world axes), the command applied over the sample and the contact force the
        sensors read (which counts a wrench at the object port: the environment touching the object).

        ``open_at`` (an actuator's index) breaks the loop there: the plant receives ``applied`` in that entry instead
        of the controller's command, and ``y_k`` (without a port) is the controller's command in it, clipped to the
        limit as the plant would: the loop a margin is measured on (:func:`micbench.analysis.margins.actuator_loop`).
        """
        q, v, _, _ = self.split(z)
        pw = None if port is None else self.plant.port_wrench(port, np.zeros(self.plant.geometry.pose_size) if wrench is None else wrench)
        cs = self.sample(z, pw)
        y = None
        if open_at is not None:
            commanded = cs.u[open_at]
            u = cs.u.copy()
            u[open_at] = applied
            cs = dataclasses.replace(cs, u=u, after=self.plant.evaluate(q, v, u, pw))
            if port is None:
                y = np.array([commanded])
        if port is not None:
            p0, R0 = self.port_reference(port) if reference is None else reference
            p, R, twist = self.plant.port_motion(q, v, port)
            if self.plant.geometry.name == "planar":
                turn = [math.remainder(math.atan2(R[1, 0], R[0, 0]) - math.atan2(R0[1, 0], R0[0, 0]), 2 * math.pi)]
            else:
                turn = pin.log3(R @ R0.T)
            y = np.concatenate([p - p0, turn, twist, cs.u, cs.sensed.contact_force])
        q1, v1 = integrate_sample(self.plant, self.scenario.simulation, q, v, cs.u, cs.after.qdd, pw)
        return np.concatenate([q1, v1, cs.state, cs.u, self.sensors.get_state()]), y

    def input_labels(self, port):
        """The names of a port's wrench inputs: ``<port>_f_x``, ``<port>_f_y`` and ``<port>_n`` in the plane (in space
        ``<port>_f_x`` .. ``<port>_f_z``, ``<port>_n_x`` .. ``<port>_n_z``)."""
        if self.plant.geometry.name == "planar":
            return [f"{port}_f_x", f"{port}_f_y", f"{port}_n"]
        return [f"{port}_{c}" for c in ("f_x", "f_y", "f_z", "n_x", "n_y", "n_z")]

    def output_labels(self, port):
        """The names of :meth:`evaluate`'s outputs: the port's displacement (``<port>_x``, ``<port>_y``,
        ``<port>_theta``; in space ``<port>_x`` .. ``<port>_z``, ``<port>_rot_x`` .. ``<port>_rot_z``), its twist
        (``<port>_v_x`` .., ``<port>_omega``), the commands (``tau_<arm>_<joint>``, a free-flying base's wrench
        first) and the contact force (``f_c_x``, ``f_c_y``, ``f_c_n``; in space to ``f_c_nz``)."""
        if self.plant.geometry.name == "planar":
            motion = ["x", "y", "theta", "v_x", "v_y", "omega"]
        else:
            motion = ["x", "y", "z", "rot_x", "rot_y", "rot_z", "v_x", "v_y", "v_z", "omega_x", "omega_y", "omega_z"]
        commands, _ = command_names(self.scenario, self.plant)
        return ([f"{port}_{m}" for m in motion] + list(commands)
                + [f"f_c_{c}" for c in self.plant.geometry.wrench_labels])

    def project(self, z):
        """``z`` moved back onto the grasp constraints: c(q) = 0, then J_c v = 0 (least-norm changes).

        A Newton step along the tangent space violates the constraints at
        second order; left there, Baumgarte stabilisation would answer with a
        residual no tangent step can remove.
        """
        q, v, s, u = self.split(z)
        Jc = self.plant.prepare(q, v)[1]
        if Jc.shape[0]:
            for _ in range(5):  # Gauss-Newton on c(q) = 0 (least-norm steps)
                c = self.plant.constraint_residual(q)
                if np.max(np.abs(c)) < 1e-14:
                    break
                q = q - np.linalg.pinv(self.plant.prepare(q, v)[1]) @ c
            Jc = self.plant.prepare(q, v)[1]
            v = v - np.linalg.pinv(Jc) @ (Jc @ v)
        return np.concatenate([q, v, s, u, self.delay_line(z)])

    def tangent_basis(self, z=None, delta=1e-6):
        """Orthonormal basis T (n x r) of the constraint manifold's tangent space at ``z``."""
        z = self.z0 if z is None else z
        q, v, _, _ = self.split(z)
        Jc = self.plant.prepare(q, v)[1]
        m, nq = Jc.shape
        rows = []
        if m:
            dg = np.empty((m, nq))
            for i in range(nq):
                e = np.zeros(nq)
                e[i] = delta
                dg[:, i] = (self.plant.prepare(q + e, v)[1] @ v - self.plant.prepare(q - e, v)[1] @ v) / (2 * delta)
            rows.append(np.block([[Jc, np.zeros((m, nq))], [dg, Jc]]))
        if self.conserved_momentum(z):
            # perturbations that change the conserved momentum only drift (a Jordan block at z = 1, which
            # finite differences split into a spurious 1 +- sqrt(error)): stay on the momentum's level set
            x0 = np.concatenate([q, v])
            h0 = self.plant.momentum(q, v)
            dh = np.empty((len(h0), 2 * nq))
            for i in range(2 * nq):
                e = np.zeros(2 * nq)
                e[i] = delta
                dh[:, i] = (self.plant.momentum((x0 + e)[:nq], (x0 + e)[nq:]) - self.plant.momentum((x0 - e)[:nq], (x0 - e)[nq:])) / (2 * delta)
            rows.append(dh)
        if not rows:
            return np.eye(len(z))
        return block_diag(null_space(np.vstack(rows)), np.eye(self.ns + self.nu + self.nd))

    def conserved_momentum(self, z=None):
        """Whether the plant's total momentum is conserved at ``z``: a free-floating base, no external or contact force, no gravity."""
        z = self.z0 if z is None else z
        q, v, _, _ = self.split(z)
        if not momentum_conserved(self.scenario):  # (the scenario's half: the record's test, one place)
            return False
        prepared = self.plant.prepare(q, v)
        return not np.any(self.plant.solve(prepared, np.zeros(self.nu)).contact_force)


def closed_loop(scenario, controller="mic", *, at=None, source=None):
    """The :class:`ClosedLoop` of ``controller`` on ``scenario`` at the state a run reaches at ``at`` s.

    ``at`` defaults to the end of the scenario's run; ``at = 0`` is the initial state.
    """
    sim = scenario.simulation
    at = sim.duration if at is None else float(at)
    if not 0.0 <= at <= sim.duration + 1e-12:
        raise ScenarioError(f"must be within the run, 0..{sim.duration:g} s; got {at:g}", source=source or scenario.name, field="--at")
    if at == 0.0:
        return ClosedLoop(scenario, controller, source=source)
    run_scn = dataclasses.replace(scenario, simulation=dataclasses.replace(sim, duration=at))
    result = simulate(run_scn, controller, source=source)
    if result.status != "ok":
        raise ScenarioError(f"the run to the operating point did not finish: {result.message}", source=source or scenario.name)
    return ClosedLoop(scenario, controller, loop_state=result.extras["loop_state"], source=source)


def linearize(loop, *, port="object", delta=1e-6, reduce=True):
    """The linearised sample-to-sample map with a port's wrench as input, as a discrete ``control.StateSpace``.

    ``x[k+1] = A x[k] + B w[k]``, ``y[k] = C x[k] + D w[k]``: ``w`` the external wrench held over sample k at ``port``
    (unknown to the controller: an estimator sees a wrench on the object as contact), ``y`` the port's displacement
    and twist, the applied commands and the contact force (:meth:`ClosedLoop.output_labels`), all named, so
    python-control's functions take the model as it is (``sys[["object_x"], ["object_f_x"]]``, ``frequency_response``,
    ``bode_plot``, ``stability_margins``).

    Parameters
    ----------
    loop : ClosedLoop
    port : str or None
        One of ``loop.ports`` (``"object"``, ``"ee<i>"``, ``"base"`` on a moving base); None: no input and the states as
        outputs (the model :func:`stability_report` needs, one dummy input column).
    delta : float
        Relative finite-difference step (times each direction's scale; a wrench's scale is 100 N or N m).
    reduce : bool
        Work in the constraint manifold's tangent space (see the module notes).

    Returns
    -------
    sys : control.StateSpace
        ``dt`` = the control period; states ``z0`` .. in the basis ``T``.
    T : ndarray, shape (n, r)
        The basis: full perturbation = T @ reduced state.
    """
    import control  # noqa: PLC0415 (python-control costs seconds to import: a comparison's workers need only A)

    if port is None:
        A, T = state_matrix(loop, delta=delta, reduce=reduce)
        r = T.shape[1]
        return control.ss(A, np.zeros((r, 1)), np.eye(r), np.zeros((r, 1)), dt=loop.period), T
    A, B, C, D, T = port_matrices(loop, port, delta=delta, reduce=reduce)
    sys = control.ss(A, B, C, D, dt=loop.period, inputs=loop.input_labels(port), outputs=loop.output_labels(port),
                     states=[f"z{i}" for i in range(A.shape[0])], name=f"{loop.scenario.name} {loop.controller_name} {port}")
    return sys, T


#: the scale of a port wrench's finite-difference step (N, N m): the step is ``delta`` times it
WRENCH_SCALE = 100.0


def port_matrices(loop, port, *, delta=1e-6, reduce=True):
    """A, B, C, D of :func:`linearize` as arrays, and the basis T (no python-control model).

    Returns
    -------
    A : ndarray, shape (r, r)
    B : ndarray, shape (r, m)
        m = the wrench's size (3 in the plane, 6 in space).
    C : ndarray, shape (p, r)
    D : ndarray, shape (p, m)
    T : ndarray, shape (n, r)
    """
    reference = loop.port_reference(port)  # (an unknown port: the plant's ScenarioError, naming the ports it has)
    m = loop.plant.geometry.pose_size

    def evaluate(z, w):
        return loop.evaluate(z, port, np.zeros(m) if w is None else w, reference)

    return input_output_matrices(loop, evaluate, m, delta * WRENCH_SCALE, delta=delta, reduce=reduce)


def input_output_matrices(loop, evaluate, m, input_step, *, delta=1e-6, reduce=True):
    """A, B, C, D and T of the sampled loop around ``loop.z0`` by central differences, for inputs and outputs of one's
    own: ``evaluate(z, w)`` returns ``(z_(k+1), y_k)`` with ``w`` (shape (m,), or None for no input) held over the
    sample; each input is stepped by ``input_step`` (a number or shape (m,)), each basis direction by ``delta`` times
    its scale (1 for q, v and the controller's state, the actuator limit for the held command). The one
    finite-difference linearisation: :func:`state_matrix` (no input, no output), :func:`port_matrices` and the margins'
    broken loops use it."""
    T = loop.tangent_basis() if reduce else np.eye(len(loop.z0))
    scale = np.abs(T.T) @ loop.scales
    r = T.shape[1]
    A, B = np.empty((r, r)), np.empty((r, m))
    C, D = None, None
    for j in range(r):
        h = delta * max(scale[j], 1e-12)
        (zp, yp), (zm, ym) = (evaluate(loop.z0 + sign * h * T[:, j], None) for sign in (1, -1))
        if C is None:
            C, D = np.empty((len(yp), r)), np.empty((len(yp), m))
        A[:, j] = T.T @ (zp - zm) / (2 * h)
        C[:, j] = (yp - ym) / (2 * h)
    steps = np.broadcast_to(np.asarray(input_step, float), (m,))
    for j in range(m):
        e = np.zeros(m)
        e[j] = steps[j]
        (zp, yp), (zm, ym) = (evaluate(loop.z0, sign * e) for sign in (1, -1))
        B[:, j] = T.T @ (zp - zm) / (2 * steps[j])
        D[:, j] = (yp - ym) / (2 * steps[j])
    return A, B, C, D, T


def state_matrix(loop, *, delta=1e-6, reduce=True):
    """The linearised sample-to-sample map's matrix A and the basis it is written in (as :func:`linearize`).

    Returns
    -------
    A : ndarray, shape (r, r)
        ``x[k+1] = A x[k]`` in the reduced coordinates.
    T : ndarray, shape (n, r)
        The basis: full perturbation = T @ reduced state.
    """
    no_output = np.empty(0)

    def evaluate(z, w):
        return loop.step(z), no_output

    A, _, _, _, T = input_output_matrices(loop, evaluate, 0, 1.0, delta=delta, reduce=reduce)
    return A, T


def linearize_continuous(loop, *, delta=1e-6, reduce=True, iterations=3):
    """The continuous-time closed loop d(q, v)/dt = f(q, v), linearised, for a controller without memory.

    The controller is evaluated continuously: at each state its command u
    solves u = clip(step(measurement(q, v, u))) (the wrist forces read under
    the command itself, not a held one), by Newton's method on u with a
    finite-difference Jacobian (``iterations`` steps from the held command).

    Returns
    -------
    sys : control.StateSpace
        ``dx/dt = A x`` in the tangent space of the position and rate
        constraints (``dt = 0``).
    T : ndarray, shape (2 nq, r)

    Raises
    ------
    ControllerError
        When the controller carries sampled memory (its state is not empty,
        e.g. a finite-difference estimator's ring): it has no continuous form.
    """
    if loop.ns:
        raise ControllerError(f"{loop.controller_name} carries {loop.ns} states of sampled memory (e.g. an estimator's ring); "
                              "the continuous-time model needs a memoryless controller: set estimator.type=exact")
    if loop.nd:
        raise ControllerError("a sensor delay of whole samples has no continuous form; set sensors.delay: 0")
    nq, nu = loop.nq, loop.nu
    q0, v0, s0, u0 = loop.split(loop.z0)

    def command(q, v):
        u = u0.copy()
        for _ in range(iterations):
            base = control_sample(loop.plant, loop.ctrl, loop.sensors, loop.t0, q, v, s0, u).u
            r = base - u
            if np.max(np.abs(r) / loop.plant.command_limit) < 1e-13:
                break
            J = np.empty((nu, nu))
            for j in range(nu):
                h = 1e-6 * loop.plant.command_limit[j]
                du = np.zeros(nu)
                du[j] = h
                J[:, j] = (control_sample(loop.plant, loop.ctrl, loop.sensors, loop.t0, q, v, s0, u + du).u - base) / h
            u = u + np.linalg.solve(np.eye(nu) - J, r)
        return u

    def rates(x):
        q, v = x[:nq], x[nq:]
        qdd = loop.plant.acceleration(q, v, command(q, v))
        return np.concatenate([v, qdd])

    if reduce:  # the plant block of the loop's basis (block-diagonal: plant, then the held command)
        full = loop.tangent_basis()
        T = full[:2 * nq, :full.shape[1] - nu]
    else:
        T = np.eye(2 * nq)
    x0 = np.concatenate([q0, v0])
    r = T.shape[1]
    A = np.empty((r, r))
    for j in range(r):
        h = delta * max(float(np.abs(T[:, j]).sum()), 1e-12)
        A[:, j] = T.T @ (rates(x0 + h * T[:, j]) - rates(x0 - h * T[:, j])) / (2 * h)
    import control  # noqa: PLC0415 (as in linearize)

    return control.ss(A, np.zeros((r, 1)), np.eye(r), np.zeros((r, 1))), T


def saturated_actuators(loop, z=None):
    """Indices of the commands the actuator limits clip at ``z`` (default the operating point).

    A clipped command does not respond to a small perturbation: its loop is
    open there, and the linearisation says so rather than hiding it.
    """
    cs = loop.sample(loop.z0 if z is None else z)
    return [i for i in range(loop.nu) if cs.u[i] != cs.u_cmd[i]]


def equilibrium(loop, *, tol=1e-9, max_iter=12, delta=1e-6):
    """Move ``loop``'s operating point to a fixed point of its sample map, z* = F(z*), by Newton's method.

    Starts from ``loop.z0`` (e.g. the state a run reached) with the desired
    motion frozen at ``loop.t0``; each step solves (I - A) dz = F(z) - z in
    the constraint tangent space, A from :func:`linearize` at the current z,
    so the iterate stays on the grasp manifold to first order. Converged when
    the scaled residual max |F(z) - z| / scale is below ``tol``.

    Returns
    -------
    residual : float
        The final scaled residual (``loop.z0`` is updated in place).

    Raises
    ------
    ScenarioError
        When Newton's method does not converge (no equilibrium near the start,
        e.g. a desired motion that is still moving at ``t0``).
    """
    residual = math.inf
    for _ in range(max_iter):
        r = loop.step(loop.z0) - loop.z0
        residual = float(np.max(np.abs(r) / loop.scales))
        if residual < tol:
            return residual
        A, T = state_matrix(loop, delta=delta)
        dz = np.linalg.lstsq(np.eye(A.shape[0]) - A, T.T @ r, rcond=None)[0]
        loop.z0 = loop.project(loop.z0 + T @ dz)
    raise ScenarioError(f"no equilibrium found near the state at t = {loop.t0:g} s (scaled residual {residual:.3g} after "
                        f"{max_iter} Newton steps); use --at alone for the state a run reaches",
                        source=loop.scenario.name, field="--equilibrium")


@dataclass
class Mode:
    """One pole of the loop and its continuous equivalent."""

    pole: complex
    magnitude: float  # |pole| (sampled); |s| (continuous)
    frequency: float  # rad/s, |s| with s = ln(pole) / T (inf for a deadbeat pole)
    damping: float  # -Re(s) / |s|
    rate: float  # -Re(s), 1/s: decay (> 0) or growth (< 0) rate
    label: str  # the state component that dominates its eigenvector


@dataclass
class StabilityReport:
    """The verdict on one linearised closed loop.

    ``spectral_radius`` (max |z|) decides a sampled loop: unstable above
    1 + tolerance, marginal within tolerance of 1. A continuous one is decided
    by ``spectral_abscissa`` (max Re s, 1/s) against
    :data:`CONTINUOUS_TOLERANCE`; its ``spectral_radius`` is exp(abscissa x 1 ms)
    for comparison only.
    """

    scenario: str
    controller: str
    at: float
    spectral_radius: float
    verdict: str
    tolerance: float
    modes: list = field(default_factory=list)
    spectral_abscissa: float = float("nan")
    continuous: bool = False
    description: str = ""

    @property
    def slowest(self):
        """The non-deadbeat mode with the smallest decay rate (or largest growth)."""
        live = [m for m in self.modes if math.isfinite(m.rate)]
        return min(live, key=lambda m: m.rate) if live else None

    @property
    def least_damped(self):
        live = [m for m in self.modes if math.isfinite(m.rate) and m.frequency > 0]
        return min(live, key=lambda m: m.damping) if live else None

    def to_text(self):
        where = f" at t = {self.at:g} s" if self.scenario != "two-mass" else ""
        if self.continuous:
            head = f"spectral abscissa {self.spectral_abscissa:.6g} 1/s, tolerance {self.tolerance:g} 1/s, continuous time"
        else:
            head = f"spectral radius {self.spectral_radius:.6f}, tolerance {self.tolerance:g}"
        lines = [f"{self.scenario} / {self.controller}{where}: {self.verdict} ({head})"]
        if self.description:
            lines.append(self.description)
        for what, m in (("slowest mode", self.slowest), ("least damped mode", self.least_damped)):
            if m is not None:
                size = f"|s| = {m.magnitude:.6g}" if self.continuous else f"|pole| = {m.magnitude:.6f}"
                lines.append(f"{what}: {m.label} mode, {m.rate:.4g} 1/s ({m.frequency:.4g} rad/s, damping ratio "
                             f"{m.damping:.3g}, {size})")
        return "\n".join(lines)


#: |max Re s| (1/s) below this is "marginal" for a continuous-time model
CONTINUOUS_TOLERANCE = 1e-6


def modes_report(A, dt, basis, scales, labels, n_plant, *, name, controller, at, tolerance=DEFAULT_TOLERANCE,
                 description=""):
    """Poles of ``A``, their continuous equivalents, the verdict and each mode's dominant state.

    Parameters
    ----------
    A : ndarray, shape (r, r)
        Sampled (``dt`` > 0) or continuous (``dt`` None or 0) state matrix.
    basis : ndarray, shape (n, r)
        Full state = basis @ reduced state (identity when not reduced).
    scales : ndarray, shape (n,)
        Each full-state component's scale, to compare eigenvector entries.
    labels : sequence of str, length n
    n_plant : int
        The first ``n_plant`` components are the plant's: a mode is named
        after the plant component it moves most, unless the plant hardly
        moves in it (below 1e-3 of its largest component).
    """
    continuous = not dt
    if continuous and tolerance == DEFAULT_TOLERANCE:
        tolerance = CONTINUOUS_TOLERANCE
    w, V = np.linalg.eig(A)
    full = basis @ V
    modes = []
    for k, lam in enumerate(w):
        if continuous:
            s = complex(lam)
            mag = abs(s)
        else:
            mag = abs(lam)
            s = complex(-math.inf, 0.0) if mag < 1e-12 else np.log(complex(lam)) / dt
        freq = abs(s) if math.isfinite(s.real) else math.inf
        damping = -s.real / freq if freq and math.isfinite(freq) else 1.0
        weight = np.abs(full[:, k]) / scales
        plant = weight[:n_plant]
        pick = int(np.argmax(plant)) if plant.max() >= 1e-3 * weight.max() else int(np.argmax(weight))
        modes.append(Mode(complex(lam), mag, freq, damping, -s.real, labels[pick]))
    if continuous:
        abscissa = float(max(w.real)) if len(w) else -math.inf
        rho = math.exp(abscissa * 1e-3)
        verdict = "unstable" if abscissa > tolerance else "marginal" if abscissa >= -tolerance else "stable"
        order = sorted(modes, key=lambda m: m.pole.real, reverse=True)
    else:
        rho = float(max(abs(w))) if len(w) else 0.0
        abscissa = math.log(rho) / dt if rho > 0 else -math.inf
        verdict = "unstable" if rho > 1 + tolerance else "marginal" if rho >= 1 - tolerance else "stable"
        order = sorted(modes, key=lambda m: -m.magnitude)
    return StabilityReport(name, controller, at, rho, verdict, tolerance, order, spectral_abscissa=abscissa,
                           continuous=continuous, description=description)


def stability_report(sys, T, loop, *, tolerance=DEFAULT_TOLERANCE):
    """Poles, their continuous equivalents, the verdict and the notable modes in words."""
    n = T.shape[0]  # a continuous model (linearize_continuous) has the plant's states only
    return modes_report(np.asarray(sys.A), sys.dt if sys.dt else None, T, loop.scales[:n], loop.labels[:n], 2 * loop.nq,
                        name=loop.scenario.name, controller=loop.controller_name, at=loop.t0, tolerance=tolerance)


def loop_stability(loop, *, delta=1e-6, tolerance=DEFAULT_TOLERANCE):
    """:func:`stability_report` of the sampled loop linearised where it is (:func:`state_matrix`), without building a
    python-control model: what a comparison's worker computes for every run."""
    A, T = state_matrix(loop, delta=delta)
    return modes_report(A, loop.period, T, loop.scales, loop.labels, 2 * loop.nq, name=loop.scenario.name,
                        controller=loop.controller_name, at=loop.t0, tolerance=tolerance)


def stability_sweep(scenario_path, controller, sweeps, *, at=None, overrides=(), progress=None, at_equilibrium=False):
    """Spectral radius and verdict over a grid of one or two swept keys.

    Parameters
    ----------
    scenario_path : str
    controller : str
    sweeps : sequence of str
        One or two ``key=start:stop:count`` specs (see :func:`micbench.scenario.overrides.parse_sweep`).
    at : float, optional
        Operating point time for every grid point (default: the run's end).
    at_equilibrium : bool
        Linearise each grid point at its equilibrium (:func:`equilibrium`),
        Newton started from the state the unswept scenario reaches at ``at``:
        one run in all, and points whose own run would diverge still get
        their verdict.

    Returns
    -------
    pandas.DataFrame
        One row per grid point: the swept values, ``spectral_radius``, ``verdict``.
    """
    if not 1 <= len(sweeps) <= 2:
        raise ScenarioError(f"give one or two --sweep keys, got {len(sweeps)}", source="--sweep")
    grid = grid_points(sweeps)
    start = None
    if at_equilibrium:
        start = closed_loop(load_scenario(scenario_path, overrides), controller, at=at, source=str(scenario_path)).loop_state()
    rows = []
    for i, (values, sets) in enumerate(grid):
        row = dict(values)
        try:
            scn = load_scenario(scenario_path, list(overrides) + sets)
            if start is not None:
                loop = ClosedLoop(scn, controller, loop_state=start, source=str(scenario_path))
                if loop.native_state_size != loop.ns:  # the sweep changed the controller's state size
                    loop = closed_loop(scn, controller, at=at, source=str(scenario_path))
                equilibrium(loop)
            else:
                loop = closed_loop(scn, controller, at=at, source=str(scenario_path))
            rep = loop_stability(loop)
            row.update(spectral_radius=rep.spectral_radius, verdict=rep.verdict)
        except MicbenchError as exc:
            if isinstance(exc, ScenarioError) and getattr(exc, "field", None) == "--equilibrium":
                row.update(spectral_radius=float("nan"), verdict="no equilibrium")
                rows.append(row)
                if progress is not None:
                    progress(i + 1, len(grid))
                continue
            if isinstance(exc, ScenarioError) and "did not finish" not in str(exc):
                raise
            row.update(spectral_radius=float("nan"), verdict=f"run failed: {str(exc).split(': ')[-1][:60]}")
        rows.append(row)
        if progress is not None:
            progress(i + 1, len(grid))
    import pandas as pd  # noqa: PLC0415 (the table only)

    return pd.DataFrame(rows)
