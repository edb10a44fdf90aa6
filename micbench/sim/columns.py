"""The unit of every time-series column a run records (:mod:`micbench.sim.records` documents what each column is).

Kept outside the record, which the compiled engine mirrors, so that a unit
can be written without a rebuild. :func:`column_units` gives the units of a
run's columns, as :meth:`micbench.sim.result.SimulationResult.to_pandas`
puts them in the DataFrame's ``attrs["units"]``.
"""

from __future__ import annotations

import re

__all__ = ["column_unit", "column_units", "UnknownColumnError"]

_ANGLE = r"(theta|phi|roll|pitch|yaw|angle)"

#: (pattern, unit) in order, the first that matches the whole name wins; e = desired - actual, so an error has its
#: quantity's unit, its rate the unit per second and its acceleration per second squared
_RULES = [(re.compile(p), u) for p, u in (
    (r"t", "s"),
    # the object, each end-effector and a moving base: pose, error, rate error, acceleration error
    (rf"(obj|err|ee\d+|ee\d+_err|base|base_err)_{_ANGLE}", "rad"),
    (r"(obj|err|ee\d+|ee\d+_err|base|base_err)_[xyz]", "m"),
    (rf"(derr|ee\d+_derr|base_derr)_{_ANGLE}", "rad/s"),
    (r"(derr|ee\d+_derr|base_derr)_[xyz]", "m/s"),
    (rf"(dderr|ee\d+_dderr|base_dderr)_{_ANGLE}", "rad/s^2"),
    (r"(dderr|ee\d+_dderr|base_dderr)_[xyz]", "m/s^2"),
    # the walls' wrench on the object and the controller's estimate: force, then moment about the CM
    (r"fc(_est)?_[xyz]", "N"),
    (r"fc(_est)?_n[xyz]?", "N m"),
    (r"fe\d+_[xyz]", "N"),
    (r"constraint_drift", "m (rad for rigid-grasp angles)"),
    # commands: a free-flying base's wrench, then the joints' torques (applied and commanded)
    (r"f_base_[xyz](_cmd)?", "N"),
    (r"n_base(_[xyz])?(_cmd)?", "N m"),
    (r"tau(_cmd)?_\d+_\d+", "N m"),
    (r"imp_res_(object|ee\d+|base)", "N (N m in rotational rows)"),
    (r"contact\d+_\d+_[xyz]", "m"),
    (r"q_\d+_\d+", "rad"),
    # a moving base's angular speed, and the total momentum where it is conserved (FreeBaseLog)
    (r"base_angular_speed", "rad/s"),
    (r"momentum_[xyz]|momentum_scale_linear", "N s"),
    (r"momentum_n[xyz]?|momentum_scale_angular", "N m s"),
)]


class UnknownColumnError(KeyError):
    """A column name that no run records (so it has no unit)."""

    def __str__(self):
        return str(self.args[0]) if self.args else ""


def column_unit(name):
    """The unit of the time-series column ``name`` (``"s"``, ``"m"``, ``"N m"``...).

    Raises
    ------
    UnknownColumnError
        For a name no record writes, naming it (a column added to the
        records needs its unit here: ``tests/test_notebook.py`` runs every
        kind of record through this).
    """
    for pattern, unit in _RULES:
        if pattern.fullmatch(name):
            return unit
    raise UnknownColumnError(f"no unit known for the time-series column {name!r}; add it to micbench/sim/columns.py "
                             "beside the record that writes it (micbench/sim/records.py)")


def column_units(columns):
    """``{column: unit}`` for each of ``columns`` (an iterable of names), in order (see :func:`column_unit`)."""
    return {c: column_unit(c) for c in columns}
