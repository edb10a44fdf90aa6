"""The loop that joins a plant and a controller: sampled, zero-order hold, fixed-step integration.

:func:`simulate` runs one scenario with one controller on the Python loop
(:mod:`micbench.sim.loop`) or hands it to the compiled engine
(:mod:`micbench.engine`) where that reproduces it; the sensors
(:mod:`micbench.sim.sensors`) stand between the plant and the controller.
The names below load their modules on first use.
"""

__all__ = ["simulate", "SimulationResult", "build_controller"]


def __getattr__(name):
    if name in __all__:
        from micbench.sim import loop

        return getattr(loop, name)
    raise AttributeError(f"module 'micbench.sim' has no attribute {name!r}")
