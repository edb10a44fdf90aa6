"""How much gain, phase and delay the closed loop tolerates, broken at each actuator in turn.

The loop broken at actuator i: the plant receives an input ``v`` in that
command's entry instead of the controller's output ``u_i``, every other
actuator's loop closed as it is. Its loop transfer function is
``L_i(z) = -U_i(z) / V(z)`` (negative feedback: the loop closes with
``v = u_i``), a discrete SISO ``control.StateSpace``: closing it gives the
whole loop's poles back (a test holds the two together).

A computed-torque law's broken loop keeps |L_i| near 1 over a wide band, so
its Nyquist curve crosses the unit circle dozens of times and the classical
margins of one crossing (what ``control.stability_margins`` returns) need
not bound anything. The margins here are therefore decided on the state
space, exactly: the gain margins are the factors k below and above 1 at
which the loop closed through k L_i first loses stability (the spectral
radius of A - k B C passing 1), the delay margin the first whole number of
extra samples of delay at that actuator that does, and the phase margin the
smallest rotation that brings a crossing onto -1 (python-control's, over
every crossing of L's response on a dense grid). The balanced disk margin (python-control's
``disk_margins``) bounds gain and phase changes made at once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["ActuatorMargins", "MarginsReport", "actuator_loop", "actuator_margins"]


def actuator_loop(loop, actuator, *, delta=1e-6):
    """The loop transfer function broken at ``actuator`` (an index into the commands), as a discrete SISO
    ``control.StateSpace`` named ``<command>_applied`` in, ``<command>`` out, ``L = -u / v``."""
    import control  # noqa: PLC0415 (python-control costs seconds to import: only for an analysis)

    from micbench.analysis.stability import input_output_matrices  # noqa: PLC0415
    from micbench.sim.records import command_names  # noqa: PLC0415

    # the applied value's operating point: the controller's own command there
    nominal = float(loop.sample(loop.z0).u[actuator])

    def evaluate(z, w):
        return loop.evaluate(z, open_at=actuator, applied=nominal + (0.0 if w is None else float(w[0])))

    A, B, C, D, _ = input_output_matrices(loop, evaluate, 1, delta * loop.plant.command_limit[actuator], delta=delta)
    name = command_names(loop.scenario, loop.plant)[0][actuator]
    return control.ss(A, B, -C, -D, dt=loop.period, inputs=[f"{name}_applied"], outputs=[name],
                      name=f"{loop.scenario.name} {loop.controller_name} loop at {name}")


#: the largest gain factor searched (above) and its inverse (below); the delay margin's longest delay searched, samples
GAIN_LIMIT, DELAY_LIMIT = 1e3, 50


@dataclass(frozen=True)
class ActuatorMargins:
    """The margins of the loop broken at one actuator.

    Attributes
    ----------
    actuator : str
        The command's name (``tau_<arm>_<joint>``, ``f_base_x`` ..).
    gain_margin_up, gain_margin_down : float
        The gain factors above and below 1 at which the loop first goes unstable (inf, 0: none within
        :data:`GAIN_LIMIT`).
    phase_margin : float
        Degrees: the smallest phase rotation (either sign) at a gain crossover that puts the curve on -1 (inf: no
        crossover), found on L's response over 3,000 frequencies (six decades up to Nyquist).
    delay_margin : float
        Seconds: the first whole number of samples of extra delay at this actuator that destabilises the loop, times
        the period (inf: none up to :data:`DELAY_LIMIT` samples).
    disk_margin, disk_gain_margin, disk_phase_margin : float
        The balanced disk margin alpha, and the gain (dB) and phase (degrees) changes it tolerates at once.
    """

    actuator: str
    gain_margin_up: float
    gain_margin_down: float
    phase_margin: float
    delay_margin: float
    disk_margin: float
    disk_gain_margin: float
    disk_phase_margin: float


@dataclass(frozen=True)
class MarginsReport:
    """Every actuator's :class:`ActuatorMargins` and the worst of each."""

    scenario: str
    controller: str
    at: float
    margins: tuple

    def worst(self, field):
        """The actuator with the smallest ``field`` (e.g. ``"delay_margin"``) and that value (for
        ``gain_margin_down`` the largest: the nearest to 1)."""
        pick = max if field == "gain_margin_down" else min
        best = pick(self.margins, key=lambda m: getattr(m, field))
        return best.actuator, getattr(best, field)

    def table(self):
        """One row per actuator (``pandas.DataFrame``)."""
        import pandas as pd  # noqa: PLC0415

        return pd.DataFrame([{"actuator": m.actuator, "gain margin up": m.gain_margin_up, "gain margin down": m.gain_margin_down,
                              "phase margin (deg)": m.phase_margin, "delay margin (s)": m.delay_margin,
                              "disk margin": m.disk_margin, "disk gain margin (dB)": m.disk_gain_margin,
                              "disk phase margin (deg)": m.disk_phase_margin} for m in self.margins])

    def to_markdown(self):
        """The table headed by what was measured and the worst delay margin."""
        name, worst = self.worst("delay_margin")
        return (f"Margins of the loop broken at each actuator, {self.scenario} under {self.controller} (t = {self.at:g} s); "
                f"worst delay margin {worst:.4g} s at {name}; inf: none within the search.\n\n"
                + self.table().to_markdown(index=False, floatfmt=".4g") + "\n")


def _radius(A, B, C, k):
    return float(np.max(np.abs(np.linalg.eigvals(A - k * (B @ C)))))


def _gain_boundary(A, B, C, factors):
    """The first factor of ``factors`` (ordered away from 1) at which the loop through k L is unstable, refined by
    bisection against the previous one; inf or 0 when none is."""
    previous = 1.0
    for k in factors:
        if _radius(A, B, C, k) > 1.0:
            lo, hi = previous, k  # stable at lo, unstable at hi
            for _ in range(40):
                mid = math.sqrt(lo * hi) if lo > 0 else hi / 2
                lo, hi = (mid, hi) if _radius(A, B, C, mid) <= 1.0 else (lo, mid)
            return hi
        previous = k
    return math.inf if factors[-1] > 1 else 0.0


def _delay_boundary(A, B, C, limit):
    """The first number of samples d of extra delay at the broken actuator (v = u delayed by d) that makes the loop
    unstable; None when none up to ``limit`` does."""
    n = A.shape[0]
    for d in range(1, limit + 1):
        # the state (x, u_(k-1), .., u_(k-d)); v_k = u_(k-d), u_k = -C x_k (L = -C (zI - A)^-1 B closes with v = -(-u))
        M = np.zeros((n + d, n + d))
        M[:n, :n] = A
        M[:n, n + d - 1] = B[:, 0]
        M[n, :n] = -C[0]
        for j in range(1, d):
            M[n + j, n + j - 1] = 1.0
        if np.max(np.abs(np.linalg.eigvals(M))) > 1.0:
            return d
    return None


def actuator_margins(loop, *, delta=1e-6, points=600):
    """Gain, phase, delay and disk margins of ``loop`` broken at each actuator in turn (see the module notes).

    Parameters
    ----------
    loop : micbench.analysis.stability.ClosedLoop
        A stable loop (margins of an unstable one say nothing: refused).
    delta : float
        Relative finite-difference step (an actuator's scale is its limit).
    points : int
        Frequencies of the disk margins' grid (log-spaced, five decades up to Nyquist).

    Returns
    -------
    MarginsReport

    Raises
    ------
    ScenarioError
        When the loop is not stable at its operating point.
    """
    import warnings  # noqa: PLC0415

    import control  # noqa: PLC0415

    from micbench.analysis.passivity import frequency_response_array  # noqa: PLC0415
    from micbench.analysis.stability import loop_stability  # noqa: PLC0415

    def frd(sys, w):
        return control.frd(frequency_response_array(sys, w)[:, 0, 0], w)
    from micbench.errors import ScenarioError  # noqa: PLC0415

    verdict = loop_stability(loop).verdict
    if verdict != "stable":
        raise ScenarioError(f"the loop is {verdict} at its operating point: margins are measured on a stable one",
                            source=loop.scenario.name, field="--margins")
    nyquist = math.pi / loop.period
    omega = np.geomspace(nyquist * 1e-5, nyquist, points)
    dense = np.geomspace(nyquist * 1e-6, nyquist, 3000)
    up_factors = np.geomspace(1.05, GAIN_LIMIT, 60)
    down_factors = np.geomspace(0.95, 1 / GAIN_LIMIT, 60)
    out = []
    for i in range(loop.nu):
        L = actuator_loop(loop, i, delta=delta)
        A, B, C = (np.asarray(m, float) for m in (L.A, L.B, L.C))
        # (L's C is -C_u, C_u the controller's command: the loop closed through k L, v = k u, is A - k B C)
        up, down = _gain_boundary(A, B, C, up_factors), _gain_boundary(A, B, C, down_factors)
        d = _delay_boundary(A, B, C, DELAY_LIMIT)
        with warnings.catch_warnings():  # (python-control falls back to its frequency-response method: said, not a fault)
            warnings.simplefilter("ignore", UserWarning)
            # (on L's response over a dense grid: python-control's root finding on the polynomial of a model this
            # order reports crossings that are not there)
            response = frd(L, dense)
            _, pms, *_ = control.stability_margins(response, returnall=True)
            dm, dgm, dpm = control.disk_margins(L, omega)
        pms = np.atleast_1d(np.asarray(pms, float))
        phase = float(np.min(np.abs(pms))) if pms.size else math.inf
        out.append(ActuatorMargins(L.input_labels[0][:-len("_applied")], float(up), float(down), phase,
                                   math.inf if d is None else d * loop.period, float(dm), float(dgm), float(dpm)))
    return MarginsReport(loop.scenario.name, loop.controller_name, float(loop.t0), tuple(out))
