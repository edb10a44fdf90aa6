"""The stable range of walls (Z-width): how stiff a wall, with how much damping, a controller can touch and stay stable.

Each point (k_w, b_w) is the scenario with its wall's stiffness and damping
set to those values, linearised at its own in-contact equilibrium
(:func:`~micbench.analysis.stability.equilibrium`, Newton started from the
state the scenario's own run reaches: one run in all), the desired motion
frozen there. For each damping the largest stable stiffness is found on a
log-spaced grid and refined by bisection in log k between the last stable
and the first unstable grid point; the scenario's own stiffness (the paper's
k_w = 1e5 N/m) is one point on the map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["WallRange", "wall_point", "stable_wall_range"]


def _start(scenario_path, controller, overrides, at):
    from micbench.analysis.stability import closed_loop  # noqa: PLC0415
    from micbench.scenario.loading import load_scenario  # noqa: PLC0415

    return closed_loop(load_scenario(scenario_path, list(overrides)), controller, at=at, source=str(scenario_path)).loop_state()


def wall_point(scenario_path, controller, stiffness, damping, start, *, wall=0, overrides=()):
    """The verdict and spectral radius of the in-contact equilibrium with wall ``wall``'s stiffness and damping set, and
    the equilibrium's state: ``(verdict, spectral_radius, state)``; ``("no equilibrium", nan, None)`` where Newton's
    method finds none near ``start``."""
    from micbench.analysis.stability import ClosedLoop, equilibrium, loop_stability  # noqa: PLC0415
    from micbench.errors import ScenarioError  # noqa: PLC0415
    from micbench.scenario.loading import load_scenario  # noqa: PLC0415

    sets = [f"walls.{wall}.stiffness={stiffness!r}", f"walls.{wall}.damping={damping!r}"]
    loop = ClosedLoop(load_scenario(scenario_path, list(overrides) + sets), controller, loop_state=start, source=str(scenario_path))
    try:
        equilibrium(loop)
    except ScenarioError as exc:
        if getattr(exc, "field", None) == "--equilibrium":
            return "no equilibrium", math.nan, None
        raise
    rep = loop_stability(loop)
    return rep.verdict, rep.spectral_radius, loop.loop_state()


@dataclass(frozen=True)
class WallRange:
    """What :func:`stable_wall_range` found.

    Attributes
    ----------
    scenario, controller : str
    nominal_stiffness, nominal_damping : float
        The scenario's own wall (N/m, N s/m).
    limits : tuple of (float, float)
        Per damping (N s/m): the largest stiffness (N/m) whose equilibrium is stable (nan: none on the grid is;
        inf: every one up to the grid's top is).
    grid : pandas.DataFrame
        Every point computed: ``stiffness``, ``damping``, ``spectral_radius``, ``verdict``.
    """

    scenario: str
    controller: str
    nominal_stiffness: float
    nominal_damping: float
    limits: tuple
    grid: object

    def table(self):
        """One row per damping: the largest stable stiffness (``pandas.DataFrame``)."""
        import pandas as pd  # noqa: PLC0415

        return pd.DataFrame([{"wall damping (N s/m)": b, "largest stable stiffness (N/m)": k} for b, k in self.limits])

    def nominal_stable(self):
        """Whether the scenario's own wall is inside the stable range (at its damping, if that was on the grid)."""
        for b, k in self.limits:
            if b == self.nominal_damping:
                return bool(self.nominal_stiffness <= k)
        return None

    def to_markdown(self):
        head = (f"Stable range of walls, {self.scenario} under {self.controller}: the largest wall stiffness whose "
                f"in-contact equilibrium is stable, per wall damping (the scenario's wall: k_w = {self.nominal_stiffness:g} "
                f"N/m, b_w = {self.nominal_damping:g} N s/m; inf: stable to the top of the grid).\n\n")
        return head + self.table().to_markdown(index=False, floatfmt=".4g") + "\n"


def stable_wall_range(scenario_path, controller, *, damping=None, stiffness=(1e3, 1e9), points=13, refine=8, wall=0,
                      overrides=(), at=None, progress=None):
    """The largest stable wall stiffness per wall damping, at the in-contact equilibrium.

    Parameters
    ----------
    scenario_path : str or Path
        A contact scenario (its wall ``wall`` is the one varied).
    controller : str
    damping : sequence of float, optional
        Wall dampings (N s/m); default: 0, the scenario's own and 10, 100, 1000.
    stiffness : (float, float)
        The stiffness grid's ends (N/m), log-spaced with ``points`` points.
    refine : int
        Bisection steps in log k at each boundary.
    overrides : sequence of str
        ``--set`` overrides applied first.
    at : float, optional
        The operating point's time (default: the run's end, which must be in contact).
    progress : callable, optional
        ``progress(done, total)`` after each grid point.

    Returns
    -------
    WallRange
    """
    import pandas as pd  # noqa: PLC0415

    from micbench.errors import ScenarioError  # noqa: PLC0415
    from micbench.scenario.loading import load_scenario  # noqa: PLC0415

    scn = load_scenario(scenario_path, list(overrides))
    if not scn.walls or wall >= len(scn.walls):
        raise ScenarioError(f"has no wall {wall} to vary (it has {len(scn.walls)})", source=str(scenario_path), field="walls")
    own = scn.walls[wall]
    dampings = sorted({0.0, float(own.damping), 10.0, 100.0, 1000.0} if damping is None else {float(b) for b in damping})
    grid_k = np.geomspace(float(stiffness[0]), float(stiffness[1]), int(points))
    start = _start(scenario_path, controller, overrides, at)
    rows, limits = [], []
    total, done = len(dampings) * len(grid_k), 0
    for b in dampings:
        last_stable, first_unstable = None, None
        here, states = start, {}  # (continuation: each stiffness's Newton starts from the previous one's equilibrium)
        for k in grid_k:
            verdict, rho, found = wall_point(scenario_path, controller, float(k), b, here, wall=wall, overrides=overrides)
            if found is not None:
                here = states[float(k)] = found
            rows.append({"stiffness": float(k), "damping": b, "spectral_radius": rho, "verdict": verdict})
            done += 1
            if progress is not None:
                progress(done, total)
            if verdict == "stable":
                last_stable = float(k)
            elif last_stable is not None and first_unstable is None:
                first_unstable = float(k)
                break
        if last_stable is None:
            limits.append((b, math.nan))
            continue
        if first_unstable is None:
            limits.append((b, math.inf))
            continue
        lo, hi = last_stable, first_unstable
        for _ in range(int(refine)):
            mid = math.sqrt(lo * hi)
            verdict, rho, found = wall_point(scenario_path, controller, mid, b, states[lo], wall=wall, overrides=overrides)
            rows.append({"stiffness": mid, "damping": b, "spectral_radius": rho, "verdict": verdict})
            if verdict == "stable":
                lo, states[mid] = mid, found
            else:
                hi = mid
        limits.append((b, lo))
    grid = pd.DataFrame(rows).sort_values(["damping", "stiffness"], ignore_index=True)
    return WallRange(scn.name, controller, float(own.stiffness), float(own.damping), tuple(limits), grid)
