"""micbench: impedance control (IC, OIC, MIC) benchmark for multi-arm space robots.

The package imports lazily, so that ``micbench --help`` is fast; the names
below load their modules on first use.
"""

__version__ = "0.1.0"

__all__ = [
    "__version__",
    "load_scenario",
    "Scenario",
    "simulate",
    "SimulationResult",
    "compute_metrics",
    "plot_result",
    "Plant",
    "ScenarioError",
    "RegistrationError",
    "ControllerError",
    "register",
    "get_controller",
]

_LAZY = {
    "load_scenario": "micbench.scenario",
    "Scenario": "micbench.scenario",
    "simulate": "micbench.sim.loop",
    "SimulationResult": "micbench.sim.loop",
    "compute_metrics": "micbench.analysis.metrics",
    "plot_result": "micbench.output.figures",
    "Plant": "micbench.plant",
    "ScenarioError": "micbench.errors",
    "RegistrationError": "micbench.errors",
    "ControllerError": "micbench.errors",
    "register": "micbench.controllers",
    "get_controller": "micbench.controllers",
}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'micbench' has no attribute {name!r}")
