"""The impedance a closed loop really renders at a port, beside the one it was asked for, and the port's passivity.

A port's *compliance* is its displacement per unit external wrench,
``X(z) / W(z)``; its *admittance* its velocity per unit wrench (what
:func:`~micbench.analysis.passivity.port_passivity` checks). Both come out of
:func:`micbench.analysis.stability.linearize`, whose model has the port's
wrench as inputs and its displacement and twist among its outputs, so they
are python-control systems and everything python-control does to a system
applies to them.

The target is the impedance the controller declares
(:meth:`micbench.controllers.Controller.target_impedance`; the scenario's
``impedance`` for every built-in law), per coordinate
``1 / (M_d s^2 + K_d s + K_p)``, discretised by a zero-order hold at the
control period as the loop's own input is held. Where the two agree the
controller renders its target; where they part, the table says from which
frequency on.

Coordinates are the port's own: in the plane (x, y, theta); in 3-D the
position and the rotation vector of R R_ref^T, world axes, which agree with
the controllers' Euler angles to first order only where the operating
point's orientation is the identity.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["RenderedImpedance", "rendered_impedance", "port_compliance", "port_admittance", "target_compliance",
           "MAGNITUDE_LIMIT", "PHASE_LIMIT", "DEFAULT_POINTS"]

#: the relative magnitude error and the phase error (degrees) whose first crossing the table reports
MAGNITUDE_LIMIT, PHASE_LIMIT = 0.10, 10.0

#: frequencies of the grid (logarithmically spaced over the band)
DEFAULT_POINTS = 400


def _pose_count(sys, port):
    return sum(1 for name in sys.input_labels if name.startswith(f"{port}_"))


def port_compliance(sys, port):
    """The subsystem of ``sys`` (from :func:`~micbench.analysis.stability.linearize`) from ``port``'s wrench to its
    displacement: a square ``control.StateSpace`` (3 in the plane, 6 in 3-D), inputs and outputs named."""
    n = _pose_count(sys, port)
    outputs = [name for name in sys.output_labels if name.startswith(f"{port}_")][:n]
    return sys[outputs, [name for name in sys.input_labels if name.startswith(f"{port}_")]]


def port_admittance(sys, port):
    """The port's sampled admittance: its displacement over each sample, divided by the period, per unit wrench held
    over that sample, ``Y(z) = (z - 1) / T X(z) / W(z)``, as a square ``control.StateSpace`` (what
    :func:`~micbench.analysis.passivity.port_passivity` takes).

    Why the displacement's increment and not the sampled velocity: a wrench held over a sample does the work
    ``w_k . (x_(k+1) - x_k)`` on the port exactly, so the sum of ``w_k . y_k T`` with this ``y`` is the energy the
    environment gives the port, and ``Y`` is passive exactly when the sampled loop never gives back more than it
    received; the velocity read at the sample instants carries no such balance.
    """
    compliance = port_compliance(sys, port)
    A, B, C, D = (np.asarray(m) for m in (compliance.A, compliance.B, compliance.C, compliance.D))
    if np.any(D):
        raise ValueError("the port's displacement has a direct feedthrough of the wrench: its increment is not causal")
    T = compliance.dt
    import control  # noqa: PLC0415 (python-control costs seconds to import: only for an analysis)

    names = [name[len(port) + 1:] for name in compliance.output_labels]
    return control.ss(A, B, C @ (A - np.eye(A.shape[0])) / T, C @ B / T, dt=T, inputs=compliance.input_labels,
                      outputs=[f"{port}_rate_{n}" for n in names], name=f"{sys.name} admittance")


def target_compliance(M_d, K_d, K_p, dt):
    """The target impedance's compliance per coordinate, ``1 / (M_d s^2 + K_d s + K_p)``, as discrete transfer functions
    (zero-order hold at ``dt``): a list, one per coordinate."""
    import control  # noqa: PLC0415 (python-control costs seconds to import: only for an analysis)

    return [control.c2d(control.tf([1.0], [float(m), float(k), float(p)]), dt, "zoh") for m, k, p in zip(M_d, K_d, K_p)]


@dataclass(frozen=True)
class RenderedImpedance:
    """What :func:`rendered_impedance` measured at one port of one loop.

    Attributes
    ----------
    scenario, controller, port : str
    at : float
        The operating point's time (s).
    coordinates : tuple of str
        The port's coordinates (``x``, ``y``, ``theta``; in 3-D ``x`` .. ``rot_z``).
    frequency : ndarray, shape (n,)
        The grid, Hz, ascending, up to the Nyquist frequency.
    achieved, target : ndarray, shape (c, n), complex
        The rendered and the target compliance of each coordinate (its displacement per unit wrench of its own
        coordinate: m/N, rad/(N m)) on the grid.
    band : (float, float)
        The band the errors are summarised over (Hz).
    target_source : str
        ``"scenario"`` (its ``impedance``) or ``"controller"`` (the law declares its own).
    M_d, K_d, K_p : tuple of float
        The target's diagonals, one per coordinate.
    """

    scenario: str
    controller: str
    port: str
    at: float
    coordinates: tuple
    frequency: np.ndarray
    achieved: np.ndarray
    target: np.ndarray
    band: tuple
    target_source: str
    M_d: tuple
    K_d: tuple
    K_p: tuple

    @property
    def ratio(self):
        """achieved / target, shape (c, n)."""
        return self.achieved / self.target

    @property
    def magnitude_error(self):
        """| |achieved| / |target| - 1 |, shape (c, n)."""
        return np.abs(np.abs(self.ratio) - 1.0)

    @property
    def phase_error(self):
        """The phase of achieved / target, degrees in (-180, 180], shape (c, n)."""
        return np.degrees(np.angle(self.ratio))

    @property
    def relative_error(self):
        """| achieved / target - 1 | (magnitude and phase at once), shape (c, n)."""
        return np.abs(self.ratio - 1.0)

    def _in_band(self):
        lo, hi = self.band
        return (self.frequency >= lo * (1 - 1e-12)) & (self.frequency <= hi * (1 + 1e-12))

    def first_frequency_beyond(self, error, limit):
        """Per coordinate, the first grid frequency (Hz) from the band's low end at which ``error`` (shape (c, n))
        exceeds ``limit``; NaN where it never does up to Nyquist."""
        start = self.frequency >= self.band[0] * (1 - 1e-12)
        out = []
        for row in np.abs(error):
            idx = np.flatnonzero(start & (row > limit))
            out.append(float(self.frequency[idx[0]]) if len(idx) else math.nan)
        return np.array(out)

    def holds_to(self, tolerance=0.01):
        """Per coordinate, the highest frequency (Hz) up to which the relative error |achieved / target - 1| stays
        within ``tolerance`` from the band's low end: the band where the target is rendered (NaN: not even at its low
        end; the Nyquist frequency: all the way)."""
        first = self.first_frequency_beyond(self.relative_error, tolerance)
        start = self.frequency >= self.band[0] * (1 - 1e-12)
        f = self.frequency[start]
        out = []
        for c, fc in enumerate(first):
            if math.isnan(fc):
                out.append(float(f[-1]))
            else:
                below = f[f < fc]
                out.append(float(below[-1]) if len(below) else math.nan)
        return np.array(out)

    def table(self):
        """One row per coordinate: the largest magnitude error (%) and phase error (degrees) over the band, the first
        frequencies where they pass :data:`MAGNITUDE_LIMIT` and :data:`PHASE_LIMIT`, the band where the relative error
        stays within 1 %, and the dc compliance achieved and targeted (a ``pandas.DataFrame``)."""
        import pandas as pd  # noqa: PLC0415

        band = self._in_band()
        mag, phase = self.magnitude_error, self.phase_error
        mag_first = self.first_frequency_beyond(mag, MAGNITUDE_LIMIT)
        phase_first = self.first_frequency_beyond(phase, PHASE_LIMIT)
        holds = self.holds_to(0.01)
        rows = []
        for c, name in enumerate(self.coordinates):
            rows.append({
                "coordinate": name,
                "max magnitude error (%)": 100.0 * float(np.max(mag[c, band])),
                "max phase error (deg)": float(np.max(np.abs(phase[c, band]))),
                f"|mag| error > {MAGNITUDE_LIMIT:.0%} from (Hz)": mag_first[c],
                f"phase error > {PHASE_LIMIT:g} deg from (Hz)": phase_first[c],
                "within 1 % up to (Hz)": holds[c],
                "compliance at low end": float(abs(self.achieved[c, 0])),
                "target at low end": float(abs(self.target[c, 0])),
            })
        return pd.DataFrame(rows)

    def to_markdown(self):
        """:meth:`table` as Markdown, headed by what was measured (paste into a paper)."""
        head = (f"Rendered compliance at the {self.port} port of {self.scenario} under {self.controller} "
                f"(t = {self.at:g} s), against the {self.target_source}'s target impedance; band "
                f"{self.band[0]:g}-{self.band[1]:g} Hz; 'nan': not within the grid (up to Nyquist, "
                f"{self.frequency[-1]:g} Hz).\n\n")
        return head + self.table().to_markdown(index=False, floatfmt=".4g") + "\n"


def rendered_impedance(loop, sys=None, *, port="object", band=None, points=DEFAULT_POINTS):
    """The compliance ``loop`` renders at ``port``, per coordinate, beside its controller's target impedance.

    Parameters
    ----------
    loop : micbench.analysis.stability.ClosedLoop
        At its operating point (``closed_loop``, optionally moved by ``equilibrium``).
    sys : control.StateSpace, optional
        ``linearize(loop, port=port)[0]`` if already computed.
    port : str
        One of ``loop.ports``.
    band : (float, float), optional
        The band (Hz) the errors are summarised over; default from 0.01 Hz to a tenth of the Nyquist frequency (near
        Nyquist a sampled compliance's zeros differ from the target's whatever the law, so errors there say little).
    points : int
        Frequencies of the grid (log-spaced from the band's low end to Nyquist).

    Returns
    -------
    RenderedImpedance
    """
    from micbench.analysis.passivity import frequency_response_array  # noqa: PLC0415
    from micbench.analysis.stability import linearize  # noqa: PLC0415 (stability imports the loop's layers)
    from micbench.errors import ScenarioError  # noqa: PLC0415
    from micbench.sim.arguments import target_impedance  # noqa: PLC0415

    if sys is None:
        sys = linearize(loop, port=port)[0]
    dt = loop.period
    nyquist = 0.5 / dt
    lo, hi = (0.01, nyquist / 10) if band is None else (float(band[0]), float(band[1]))
    if not (0 < lo < hi <= nyquist * (1 + 1e-12)):
        raise ScenarioError(f"must be F1:F2 with 0 < F1 < F2 <= the Nyquist frequency {nyquist:g} Hz; got {lo:g}:{hi:g}",
                            source=loop.scenario.name, field="--band")
    hi = min(hi, nyquist)
    frequency = np.unique(np.concatenate([np.geomspace(lo, nyquist, points), [hi]]))
    omega = 2 * np.pi * frequency
    compliance = port_compliance(sys, port)
    response = frequency_response_array(compliance, omega)  # (n, outputs, inputs)
    achieved = np.array([response[:, c, c] for c in range(compliance.ninputs)])
    declared = target_impedance(loop.ctrl, loop.scenario)  # (checked, with its source: what a run is measured against)
    M_d, K_d, K_p = declared["M_d"], declared["K_d"], declared["K_p"]
    target = np.array([frequency_response_array(tf, omega)[:, 0, 0] for tf in target_compliance(M_d, K_d, K_p, dt)])
    coordinates = tuple(name[len(port) + 1:] for name in compliance.output_labels)
    return RenderedImpedance(loop.scenario.name, loop.controller_name, port, float(loop.t0), coordinates, frequency, achieved,
                             target, (lo, hi), declared["source"], tuple(M_d), tuple(K_d), tuple(K_p))
