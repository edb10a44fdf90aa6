"""The memory a run's time series takes, estimated before the run, and the bound it must fit in.

A run's record is allocated for every sample at the start, and the run's
peak holds it several times over (the record, the compiled engine's arrays,
the columns handed on, the metrics' temporaries, the CSV's text), so a run
that would not fit is refused before it starts with the figure and the bound
(:class:`~micbench.errors.MemoryBudgetError`, exit 2), instead of ending in
a ``MemoryError`` or exhausting the machine.
"""

from __future__ import annotations

import resource

from micbench.errors import MemoryBudgetError
from micbench.plant.plant import Plant
from micbench.sim.records import make_record

__all__ = ["memory_estimate", "memory_bound", "check_memory", "DEFAULT_MAX_MEMORY", "PEAK_BYTES_PER_VALUE", "size_text"]

#: the memory budget of one run's time series unless the caller gives one (bytes; ``--max-memory``)
DEFAULT_MAX_MEMORY = 4 * 2**30
#: bytes a run holds at its peak per value of its time series: the record (float64), the compiled engine's arrays,
#: the columns the record hands on, the metrics' temporaries and the CSV's text; measured on the longest runs
#: (38-44 on the compiled engine, 14-45 on the Python one; tests/test_memory_budget.py holds the estimate above the peak)
PEAK_BYTES_PER_VALUE = 64


def memory_estimate(scenario, *, plant=None):
    """The peak memory a run of ``scenario`` needs for its time series, in bytes (an upper estimate).

    Samples times the values each sample records (every column, and in 3-D
    each body's impedance terms) times :data:`PEAK_BYTES_PER_VALUE`.
    """
    plant = plant if plant is not None else Plant(scenario)
    per_sample = make_record(scenario, plant, 0).values_per_sample
    return (scenario.simulation.samples + 1) * per_sample * PEAK_BYTES_PER_VALUE


def memory_bound(max_memory=DEFAULT_MAX_MEMORY):
    """``(bytes, why)``: the most a run may take, the smallest of ``max_memory``, the memory the machine has available
    now (``MemAvailable``) and the address space left under ``ulimit -v`` (``RLIMIT_AS``); ``why`` names which."""
    bounds = [(float("inf") if max_memory is None else float(max_memory), "the memory budget (--max-memory)")]
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            info = dict(line.split(":", 1) for line in fh if ":" in line)
        bounds.append((int(info["MemAvailable"].split()[0]) * 1024, "the memory this machine has available now"))
    except (OSError, KeyError, ValueError):
        pass
    try:
        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
        if soft != resource.RLIM_INFINITY:
            with open("/proc/self/status", encoding="ascii") as fh:
                size = next(int(line.split()[1]) * 1024 for line in fh if line.startswith("VmSize:"))
            bounds.append((max(soft - size, 0), "the address space ulimit -v leaves this process"))
    except (OSError, StopIteration, ValueError):
        pass
    return min(bounds)


def check_memory(scenario, max_memory=DEFAULT_MAX_MEMORY, *, plant=None, source=None):
    """Refuse a run of ``scenario`` whose :func:`memory_estimate` exceeds :func:`memory_bound` (``max_memory`` bytes).

    Raises
    ------
    MemoryBudgetError
        With the estimate, the bound and what to change.
    """
    plant = plant if plant is not None else Plant(scenario, source=source)
    need = memory_estimate(scenario, plant=plant)
    bound, why = memory_bound(max_memory)
    if need > bound:
        sim = scenario.simulation
        raise MemoryBudgetError(
            f"a run of {sim.samples + 1} samples ({sim.duration:g} s at {sim.control_rate:g} Hz) needs about "
            f"{size_text(need)} for its time series, more than {why}, {size_text(bound)}; shorten "
            "simulation.duration, lower simulation.control_rate, or raise --max-memory (max_memory=)",
            source=source or scenario.name, field="simulation.duration")


def size_text(n):
    """``n`` bytes as people read it: ``"3.27 GiB"``, ``"12.5 MiB"``, ``"800 KiB"``."""
    for unit, size in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{int(n)} bytes"
