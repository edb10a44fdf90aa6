"""Builds micbench's compiled engine (micbench/engine/_engine.cpp, _engine_laws.cpp); everything else is in pyproject.toml.

The engine is C++ on Pinocchio's header-only algorithms, bound with pybind11.
The headers come from the build environment (pyproject's build-system
requires): Pinocchio's and Boost's from the ``libpinocchio`` wheel's cmeel
prefix, Eigen's from ``cmeel-eigen``. Nothing links to a Pinocchio library,
so the extension does not depend on the ABI of the installed ``pin``.

The extension is optional: without a C++17 compiler the install goes on and
``micbench.engine.compiled.available()`` is False (every run then takes the Python
engine, and ``micbench bench`` says so).

The engine is two translation units (the plant, sensors and loop; the
built-in laws and the 3-D record), compiled at once on as many cores as the
machine has (pybind11's ParallelCompile; ``MICBENCH_BUILD_JOBS`` sets the
count): about 70 s on 2 cores, where one unit took about 120 s.
"""

import os
import sys
from importlib import metadata

from pybind11.setup_helpers import ParallelCompile, Pybind11Extension, build_ext
from setuptools import setup


def _cmeel_include():
    """The cmeel prefix's include directory that holds Pinocchio's headers."""
    candidates = []
    for dist in ("libpinocchio", "pin", "cmeel-eigen"):
        try:
            candidates.append(str(metadata.distribution(dist).locate_file("cmeel.prefix/include")))
        except metadata.PackageNotFoundError:
            pass
    candidates += [os.path.join(p, "cmeel.prefix", "include") for p in sys.path]
    for inc in candidates:
        if os.path.isdir(os.path.join(inc, "pinocchio")) and os.path.isdir(os.path.join(inc, "eigen3")):
            return inc
    for inc in candidates:
        if os.path.isdir(os.path.join(inc, "pinocchio")):
            return inc
    return None


#: the Python code the compiled engine mirrors (micbench/engine/compiled.py): the fingerprints of their syntax trees
#: (docstrings and comments left out) are built into it, and micbench refuses the compiled engine when the code of one
#: of these files has changed since (rebuild: pip install -e .)
MIRRORED_SOURCES = ["micbench/sim/loop.py", "micbench/sim/steps.py", "micbench/sim/records.py", "micbench/sim/sensors.py",
                    "micbench/plant/model.py", "micbench/plant/plant.py", "micbench/controllers/base.py", "micbench/controllers/mic.py",
                    "micbench/controllers/oic.py", "micbench/controllers/ic.py", "micbench/controllers/estimators.py",
                    "micbench/controllers/task.py", "micbench/controllers/orientation.py", "micbench/rotations.py",
                    "micbench/linalg.py"]


def _mirrored_hashes():
    """``path=fingerprint:bytes;...`` of MIRRORED_SOURCES: the digests of their syntax trees without docstrings and of their
    bytes (micbench/engine/fingerprint.py)."""
    import importlib.util

    here = os.path.dirname(os.path.abspath(__file__))
    spec = importlib.util.spec_from_file_location("_micbench_fingerprint", os.path.join(here, "micbench", "engine", "fingerprint.py"))
    fingerprint = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(fingerprint)
    parts = []
    for rel in MIRRORED_SOURCES:
        with open(os.path.join(here, rel), "rb") as f:
            source = f.read()
            parts.append(f"{rel}={fingerprint.code_fingerprint(source)}:{fingerprint.bytes_digest(source)}")
    return ";".join(parts)


include = _cmeel_include()
ext_modules = []
if include is not None:
    ext_modules.append(Pybind11Extension(
        "micbench.engine._engine",
        ["micbench/engine/_engine.cpp", "micbench/engine/_engine_laws.cpp"],
        depends=["micbench/engine/engine.hpp"],
        include_dirs=[include, os.path.join(include, "eigen3")],
        # Pinocchio's own interface definitions (its CMake target's), without template instantiation: header-only
        define_macros=[("BOOST_MPL_LIMIT_LIST_SIZE", "30"), ("BOOST_MPL_LIMIT_VECTOR_SIZE", "30"),
                       ("BOOST_MPL_CFG_NO_PREPROCESSED_HEADERS", None), ("BOOST_FUSION_INVOKE_MAX_ARITY", "12"),
                       ("NDEBUG", None), ("MICBENCH_MIRRORED_SOURCES", f'"{_mirrored_hashes()}"')],
        # -g0: Python's own CFLAGS ask for debug info (-g), which doubles the compile's time and memory for a module
        # nobody steps through; the joint collection in _engine.cpp (nine joint types) halves what is left
        extra_compile_args=["-O2", "-g0", "-w"],
        cxx_std=17,
    ))
    ext_modules[0].optional = True  # no compiler: install without it (the Python engine runs everything)
else:
    print("micbench: Pinocchio's headers were not found in the build environment; building without the compiled engine",
          file=sys.stderr)

ParallelCompile("MICBENCH_BUILD_JOBS", default=0).install()  # (0: every core)
setup(ext_modules=ext_modules, cmdclass={"build_ext": build_ext})
