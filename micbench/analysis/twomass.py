"""The one-dimensional two-mass flexible object of docs/control-laws.md ("The two-mass flexible object"), as python-control models.

The plant: an end-effector of inertia ``m_e`` holds the grasped mass ``m1``
rigidly and applies the control force ``u`` to it; a spring ``k`` (damper
``b``) joins ``m1`` to the far mass ``m2``; an optional contact force ``w``
acts on ``m2`` (the model's input)::

    (m_e + m1) xdd1 = u + k (x2 - x1) + b (xd2 - xd1)
           m2  xdd2 =   - k (x2 - x1) - b (xd2 - xd1) + w
    F_e = m1 xdd1 - k (x2 - x1) - b (xd2 - xd1)        (what the wrist sensor reads)

The controllers assume a rigid object of mass m = m1 + m2, measured at the
grasp (x1) or at its centre of mass ((m1 x1 + m2 x2) / m), and regulate it to
x_des = 0 (stability does not depend on the reference). In one dimension with
G = 1, F_w = F_o = 0 the laws of docs/control-laws.md read, with
e = -x_meas and Fc_hat the contact estimate:

- OIC: a = M_d^-1 (K_d ed + K_p e + Fc_hat), u = m_e a + (m a - Fc_hat).
- MIC: the object level as OIC, plus the end-effector's own impedance on its
  own error e_E = -x1 (Eq. 19): u = m_e a_E + (m a - Fc_hat),
  a_E = M_d^-1 (K_d ed_E + K_p e_E + Fc_hat).
- IC: a_E = M_d^-1 (K_d ed_E + K_p e_E - F_e), u = m_e a_E + F_e.

Measured at the grasp, MIC and OIC are the same law here (e_E = e); they part
when the object is measured at its centre of mass, where with an ideal
estimate Fc_hat = m xdd_cm - F_e = w exactly: the flexible mode then leaves
no trace in any measurement OIC uses, and only MIC's end-effector term (of
weight m_e) sees it.

Contact estimate (Eq. 13): Fc_hat = m xdd_hat - F_e, with xdd_hat

- ``acceleration: ideal``: the true acceleration of the measured point (the
  continuous-time analysis of docs/control-laws.md; sampled, the acceleration at
  the sample under the held command);
- ``acceleration: finite_difference``: Eq. 14b from measured positions
  ``dt`` apart (sampled models only),

optionally followed by a first-order low-pass filter (``cutoff`` > 0, Hz;
sampled: the exact discretisation used by
:class:`~micbench.controllers.estimators.LowPassEstimator`).

Continuous (``period: 0``) or sampled (``period`` > 0: zero-order hold, the
wrist force and the acceleration read under the previous, held command, as
assumption A3 of the planar simulator). Every closed loop here is linear,
so its matrices are built exactly by applying the loop's equations to unit
vectors; an algebraic loop (the command depending on a measurement that
depends on the command, as with the ideal estimate) is solved exactly.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import control
import numpy as np
import pandas as pd
from scipy.linalg import expm

from micbench.analysis.stability import DEFAULT_TOLERANCE, modes_report
from micbench.errors import ScenarioError
from micbench.scenario.fields import _f, _invalid, build_spec, choice, nonnegative, positive
from micbench.scenario.overrides import grid_points, parse_override

__all__ = ["TwoMassModel", "two_mass_model", "two_mass_system", "two_mass_report", "two_mass_sweep",
           "stability_boundary", "CONTROLLERS", "ILL_POSED"]

#: the verdict of a grid point where the loop's command cancels out (the boundary itself)
ILL_POSED = "ill-posed"

#: the laws this model knows (the planar registry's plug-ins are not one-dimensional)
CONTROLLERS = ("ic", "oic", "mic")


@dataclass(frozen=True)
class TwoMassModel:
    """Parameters of the two-mass model (defaults: ``scenarios/flexible_object.yaml`` along its axis).

    Set any field with ``--set key=value``; unknown keys are errors.
    """

    controller: str = _f(choice(*CONTROLLERS), default="oic", doc="control law: ic, oic or mic")
    m1: float = _f(positive, default=1.5, doc="grasped mass", unit="kg")
    m2: float = _f(positive, default=1.5, doc="far mass", unit="kg")
    k: float = _f(positive, default=2.0e4, doc="spring between the masses", unit="N/m")
    b: float = _f(nonnegative, default=0.0, doc="damper between the masses", unit="N s/m")
    m_e: float = _f(nonnegative, default=0.0, doc="the end-effector's own inertia, rigidly on m1", unit="kg")
    measured: str = _f(choice("grasp", "cm"), default="grasp", doc="where the object is measured: grasp (x1) or cm")
    M_d: float = _f(positive, default=10.0, doc="desired mass", unit="kg")
    K_d: float = _f(nonnegative, default=300.0, doc="desired damping", unit="N s/m")
    K_p: float = _f(nonnegative, default=100.0, doc="desired stiffness", unit="N/m")
    acceleration: str = _f(choice("ideal", "finite_difference"), default="ideal",
                           doc="xdd_hat of Eq. 13: ideal (true, undelayed) or finite_difference (Eq. 14b)")
    dt: float = _f(positive, default=0.010, doc="finite-difference spacing of Eq. 14b", unit="s")
    cutoff: float = _f(nonnegative, default=0.0, doc="first-order low-pass on Fc_hat (0: none)", unit="Hz")
    period: float = _f(nonnegative, default=0.0, doc="control period T (0: continuous time)", unit="s")

    def __post_init__(self):
        if self.acceleration == "finite_difference":
            if self.period == 0:
                raise _invalid("acceleration", "finite_difference needs a sampled model: set period (e.g. 0.001)")
            ratio = self.dt / self.period
            if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
                raise _invalid("dt", f"must be a whole number of control periods ({self.period:g} s), got {self.dt:g}")

    @property
    def m(self):
        """The rigid object the controllers assume, m1 + m2 (kg)."""
        return self.m1 + self.m2

    @property
    def continuous(self):
        return self.period == 0

    def describe(self):
        """One line stating the model, with the measurement point and the end-effector inertia."""
        est = "ideal acceleration" if self.acceleration == "ideal" else f"finite difference dt = {self.dt:g} s"
        if self.cutoff:
            est += f", low-pass {self.cutoff:g} Hz"
        time = "continuous" if self.continuous else f"sampled T = {self.period:g} s, held force"
        return (f"two-mass {self.controller.upper()}: m1 = {self.m1:g} kg, m2 = {self.m2:g} kg, k = {self.k:g} N/m, "
                f"b = {self.b:g} N s/m, m_e = {self.m_e:g} kg, measured at the {'grasp' if self.measured == 'grasp' else 'centre of mass'}; "
                f"M_d = {self.M_d:g}, K_d = {self.K_d:g}, K_p = {self.K_p:g}; {est}; {time}")


def two_mass_model(overrides=(), *, source="--set"):
    """A :class:`TwoMassModel` from ``key=value`` overrides (``yaml.safe_load``-ed values), strictly."""
    data = {}
    for item in overrides:
        path, value = parse_override(item)
        if len(path) != 1:
            raise ScenarioError(f"the two-mass model has flat keys ({', '.join(f.name for f in dataclasses.fields(TwoMassModel))})",
                                source=source, field=".".join(map(str, path)))
        data[path[0]] = value
    return build_spec(TwoMassModel, data, source=source)


# --------------------------------------------------------------------------
# the loop's equations (linear; evaluated on unit vectors to get matrices)
# --------------------------------------------------------------------------
def _plant_rates(p, s, u, w):
    """ds/dt of s = (x1, xd1, x2, xd2) under command u and contact force w, and the wrist force F_e."""
    x1, xd1, x2, xd2 = s
    spring = p.k * (x2 - x1) + p.b * (xd2 - xd1)
    xdd1 = (u + spring) / (p.m_e + p.m1)
    xdd2 = (-spring + w) / p.m2
    return np.array([xd1, xdd1, xd2, xdd2]), p.m1 * xdd1 - spring


def _measured(p, vec):
    """The measured point's coordinate from (x1, x2)-like pairs: vec = (value at 1, value at 2)."""
    return vec[0] if p.measured == "grasp" else (p.m1 * vec[0] + p.m2 * vec[1]) / p.m


def _command(p, *, x_m, xd_m, x1, xd1, F_e, Fc_hat):
    """The control law's force on the grasped mass (see the module notes)."""
    if p.controller == "ic":
        a_E = (-p.K_d * xd1 - p.K_p * x1 - F_e) / p.M_d
        return p.m_e * a_E + F_e
    a = (-p.K_d * xd_m - p.K_p * x_m + Fc_hat) / p.M_d
    if p.controller == "oic":
        return p.m_e * a + p.m * a - Fc_hat
    a_E = (-p.K_d * xd1 - p.K_p * x1 + Fc_hat) / p.M_d
    return p.m_e * a_E + p.m * a - Fc_hat


def _solve_affine(fn, what):
    """The root u of an affine scalar function, exactly (two evaluations)."""
    r0, r1 = fn(0.0), fn(1.0)
    slope = r1 - r0
    if abs(slope) < 1e-12:
        raise ScenarioError(f"the {what} is an algebraic loop with no unique solution (the command cancels out); "
                            "give the end-effector an inertia (--set m_e=...) or use a sampled model (--set period=0.001)",
                            source="two-mass")
    return -r0 / slope


def _continuous_rates(p, z, w):
    """dz/dt for z = (x1, xd1, x2, xd2[, filtered estimate])."""
    s = z[:4]
    filt = p.cutoff > 0

    def loop(u):
        rates, F_e = _plant_rates(p, s, u, w)
        x_m = _measured(p, (s[0], s[2]))
        xd_m = _measured(p, (s[1], s[3]))
        raw = p.m * _measured(p, (rates[1], rates[3])) - F_e  # Eq. 13, ideal acceleration
        fc = z[4] if filt else raw
        return rates, raw, _command(p, x_m=x_m, xd_m=xd_m, x1=s[0], xd1=s[1], F_e=F_e, Fc_hat=fc)

    u = _solve_affine(lambda u: u - loop(u)[2], f"{p.controller.upper()} loop with an ideal estimate")
    rates, raw, _ = loop(u)
    if filt:
        return np.concatenate([rates, [2 * math.pi * p.cutoff * (raw - z[4])]])
    return rates


def _discretize(p):
    """Zero-order-hold matrices of the plant over one period: s+ = Ad s + Bd u (w = 0)."""
    A = np.column_stack([_plant_rates(p, e, 0.0, 0.0)[0] for e in np.eye(4)])
    B = _plant_rates(p, np.zeros(4), 1.0, 0.0)[0]
    aug = np.zeros((5, 5))
    aug[:4, :4], aug[:4, 4] = A, B
    phi = expm(aug * p.period)
    return phi[:4, :4], phi[:4, 4]


def _layout(p):
    """Names and slices of the sampled loop's state."""
    n = int(round(p.dt / p.period)) if p.acceleration == "finite_difference" else 0
    labels = ["x1", "xd1", "x2", "xd2"] + [f"measured position {i + 1} samples ago" for i in range(2 * n)]
    if p.cutoff > 0:
        labels.append("filtered estimate")
    labels.append("held command")
    return n, labels


def _sampled_step(p, z, Ad, Bd):
    """z_(k+1) for z = (s, position ring (newest first), [filter], held command)."""
    n, _ = _layout(p)
    s, ring = z[:4], z[4:4 + 2 * n]
    u_held = z[-1]
    rates, F_e = _plant_rates(p, s, u_held, 0.0)  # read under the held command (A3)
    x_m = _measured(p, (s[0], s[2]))
    xd_m = _measured(p, (s[1], s[3]))
    if p.acceleration == "ideal":
        xdd_hat = _measured(p, (rates[1], rates[3]))
    else:  # Eq. 14b; before t = 0 the ring holds the t = 0 sample
        xdd_hat = (x_m - 2.0 * ring[n - 1] + ring[2 * n - 1]) / p.dt**2
    fc = p.m * xdd_hat - F_e
    out = []
    if p.cutoff > 0:
        alpha = 1.0 - math.exp(-2.0 * math.pi * p.cutoff * p.period)
        fc = z[-2] + alpha * (fc - z[-2])
        out = [fc]
    u = _command(p, x_m=x_m, xd_m=xd_m, x1=s[0], xd1=s[1], F_e=F_e, Fc_hat=fc)
    shifted = np.concatenate([[x_m], ring[:-1]]) if n else []
    return np.concatenate([Ad @ s + Bd * u, shifted, out, [u]])


def two_mass_system(p):
    """The closed loop as a ``control.StateSpace``.

    Parameters
    ----------
    p : TwoMassModel

    Returns
    -------
    sys : control.StateSpace
        Continuous (``dt = 0``) with input w, the contact force on m2, when
        ``p.period == 0``; otherwise discrete with ``dt = p.period`` and a
        zero input column. Outputs: x1 and x2.
    labels : list of str
        The state components' names.
    """
    if p.continuous:
        nz = 5 if p.cutoff > 0 else 4
        labels = ["x1", "xd1", "x2", "xd2"] + (["filtered estimate"] if nz == 5 else [])
        A = np.column_stack([_continuous_rates(p, e, 0.0) for e in np.eye(nz)])
        B = _continuous_rates(p, np.zeros(nz), 1.0)[:, None]
        C = np.zeros((2, nz))
        C[0, 0] = C[1, 2] = 1.0
        return control.ss(A, B, C, np.zeros((2, 1))), labels
    Ad, Bd = _discretize(p)
    _, labels = _layout(p)
    nz = len(labels)
    A = np.column_stack([_sampled_step(p, e, Ad, Bd) for e in np.eye(nz)])
    C = np.zeros((2, nz))
    C[0, 0] = C[1, 2] = 1.0
    return control.ss(A, np.zeros((nz, 1)), C, np.zeros((2, 1)), dt=p.period), labels


def two_mass_report(p, *, tolerance=None):
    """:class:`~micbench.stability.StabilityReport` of the two-mass loop (poles, verdict, modes)."""
    sys, labels = two_mass_system(p)
    n = np.asarray(sys.A).shape[0]
    scales = np.ones(n)
    if "held command" in labels:
        scales[labels.index("held command")] = max(p.m * p.K_p, 1.0)  # a force: N per m of state
    return modes_report(np.asarray(sys.A), None if p.continuous else p.period, np.eye(n), scales, labels, 4,
                        name="two-mass", controller=p.controller, at=0.0,
                        tolerance=DEFAULT_TOLERANCE if tolerance is None else tolerance, description=p.describe())


def two_mass_sweep(sweeps, overrides=(), *, progress=None):
    """Verdict over a grid of one or two swept model fields (``M_d=0.5:3:26``).

    Returns
    -------
    pandas.DataFrame
        The swept values, ``spectral_radius`` (sampled) or ``spectral_abscissa``
        (continuous, 1/s), and ``verdict``, one row per grid point.
    """
    if not 1 <= len(sweeps) <= 2:
        raise ScenarioError(f"give one or two --sweep keys, got {len(sweeps)}", source="--sweep")
    grid = grid_points(sweeps)
    rows = []
    for i, (values, sets) in enumerate(grid):
        p = two_mass_model(list(overrides) + sets)
        row = dict(values)
        column = "spectral_radius" if not p.continuous else "spectral_abscissa"
        try:
            rep = two_mass_report(p)
            row[column] = rep.spectral_radius if not p.continuous else rep.spectral_abscissa
            row["verdict"] = rep.verdict
        except ScenarioError:
            # exactly on a boundary where the command cancels out of the loop
            # (OIC at M_d = m2: the leading coefficient of its polynomial vanishes)
            row[column] = math.inf
            row["verdict"] = ILL_POSED
        rows.append(row)
        if progress is not None:
            progress(i + 1, len(grid))
    return pd.DataFrame(rows)


def stability_boundary(table, key):
    """Where the verdict changes along ``key`` in a one-key sweep table.

    Returns
    -------
    list of (float, float, str, str)
        For each change: the last value before it, the first after it, and
        the verdicts either side. Grid points where the loop is ill-posed
        (on the boundary itself) are skipped.
    """
    rows = table[table["verdict"] != ILL_POSED].sort_values(key)
    values, verdicts = rows[key].to_numpy(), rows["verdict"].to_numpy()
    return [(float(values[i]), float(values[i + 1]), str(verdicts[i]), str(verdicts[i + 1]))
            for i in range(len(values) - 1) if verdicts[i] != verdicts[i + 1]]


#: the cases of :func:`two_mass_study`: (what it shows, overrides)
STUDY_CASES = (
    ("OIC, ideal estimate (docs/control-laws.md)", ["controller=oic"]),
    ("OIC, ideal estimate, low-pass 200 Hz", ["controller=oic", "cutoff=200"]),
    ("OIC, ideal estimate, low-pass 50 Hz", ["controller=oic", "cutoff=50"]),
    ("OIC, ideal estimate, low-pass 20 Hz", ["controller=oic", "cutoff=20"]),
    ("OIC, sampled 1 kHz, ideal acceleration, held force", ["controller=oic", "period=0.001"]),
    ("OIC, sampled, Eq. 14b at 10 ms", ["controller=oic", "period=0.001", "acceleration=finite_difference"]),
    ("OIC, sampled, Eq. 14b, nearly rigid (m2 = 1 g)",
     ["controller=oic", "period=0.001", "acceleration=finite_difference", "m1=2.999", "m2=0.001", "b=5"]),
    ("OIC, sampled, Eq. 14b, m_e = 3 kg", ["controller=oic", "period=0.001", "acceleration=finite_difference", "m_e=3"]),
    ("OIC, ideal estimate, measured at the CM", ["controller=oic", "measured=cm"]),
    ("OIC, ideal estimate, measured at the CM, m_e = 0.5 kg", ["controller=oic", "measured=cm", "m_e=0.5"]),
    ("MIC, ideal estimate (measured at the grasp: OIC's law)", ["controller=mic"]),
    ("MIC, ideal estimate, measured at the CM", ["controller=mic", "measured=cm"]),
    ("MIC, ideal estimate, measured at the CM, m_e = 0.5 kg", ["controller=mic", "measured=cm", "m_e=0.5"]),
    ("MIC, ideal estimate, measured at the CM, b = 5 N s/m", ["controller=mic", "measured=cm", "b=5"]),
    ("MIC, sampled, Eq. 14b, measured at the CM", ["controller=mic", "period=0.001", "acceleration=finite_difference", "measured=cm"]),
    ("MIC, sampled, Eq. 14b, measured at the CM, m_e = 3 kg",
     ["controller=mic", "period=0.001", "acceleration=finite_difference", "measured=cm", "m_e=3"]),
    ("IC, m_e = 0.5 kg", ["controller=ic", "m_e=0.5"]),
    ("IC, sampled, m_e = 0.5 kg", ["controller=ic", "m_e=0.5", "period=0.001"]),
)


def verdict_ranges(table, key):
    """``"unstable 0.25-1.5, stable 1.75-6.5, ..."``: the runs of equal verdict along ``key``."""
    rows = table[table["verdict"] != ILL_POSED].sort_values(key)
    runs = []
    for value, verdict in zip(rows[key], rows["verdict"]):
        if runs and runs[-1][0] == verdict:
            runs[-1][2] = value
        else:
            runs.append([verdict, value, value])
    return ", ".join(f"{v} {a:g}-{b:g}" if a != b else f"{v} {a:g}" for v, a, b in runs)


def two_mass_study(sweep="M_d=0.25:30:120", cases=STUDY_CASES):
    """The verdict along M_d for each of :data:`STUDY_CASES` (defaults: m1 = m2 = 1.5 kg, k = 2e4 N/m).

    Returns
    -------
    pandas.DataFrame
        ``case``, ``model`` (the overrides) and ``verdict along M_d (kg)``.
    """
    key = sweep.partition("=")[0]
    rows = []
    for what, sets in cases:
        table = two_mass_sweep([sweep], sets)
        rows.append({"case": what, "settings": " ".join(sets), f"verdict along {key} (kg)": verdict_ranges(table, key)})
    return pd.DataFrame(rows)
