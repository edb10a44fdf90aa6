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


def _cache_folder():
    """The build cache's folder: ``MICBENCH_BUILD_CACHE``, else ``$XDG_CACHE_HOME/micbench/engine`` (``~/.cache/...``); None
    where ``MICBENCH_BUILD_CACHE`` is ``0``, ``off`` or empty (every install compiles)."""
    setting = os.environ.get("MICBENCH_BUILD_CACHE")
    if setting is not None:
        return None if setting.strip().lower() in ("", "0", "off", "no", "false") else setting
    return os.path.join(os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "micbench", "engine")


def _compiler_identity(compiler):
    """The C++ compiler's command and its ``--version`` line: a different compiler is a different build."""
    import subprocess

    command = list(getattr(compiler, "compiler_so", None) or ["c++"])
    try:
        version = subprocess.run([command[0], "--version"], capture_output=True, text=True, timeout=30).stdout.splitlines()[:1]
    except (OSError, subprocess.SubprocessError):
        version = ["unknown"]
    return " ".join(command) + " | " + " ".join(version)


def _build_key(ext, compiler):
    """SHA-256 of everything the extension's bytes depend on: its sources and headers, the macros (the mirrored Python's
    fingerprints among them), the flags, the compiler, the Python ABI and the versions of the header packages."""
    import hashlib
    import sysconfig

    digest = hashlib.sha256()

    def add(label, value):
        digest.update(f"{label}={value}\n".encode())

    here = os.path.dirname(os.path.abspath(__file__))
    for rel in sorted(set(ext.sources) | set(ext.depends)):
        with open(os.path.join(here, rel), "rb") as f:
            add(rel, hashlib.sha256(f.read()).hexdigest())
    add("macros", sorted((k, v or "") for k, v in ext.define_macros))
    add("flags", ext.extra_compile_args + ext.extra_link_args)
    add("std", getattr(ext, "cxx_std", ""))
    add("compiler", _compiler_identity(compiler))
    add("python", (sys.implementation.cache_tag, sysconfig.get_config_var("EXT_SUFFIX"), sysconfig.get_config_var("CFLAGS")))
    for dist in ("pybind11", "libpinocchio", "cmeel-eigen", "cmeel-boost", "setuptools"):
        try:
            add(dist, metadata.version(dist))
        except metadata.PackageNotFoundError:
            add(dist, "absent")
    return digest.hexdigest()


def _copy_atomically(source, destination):
    """Copy ``source`` to ``destination`` through a temporary file beside it and a rename: a reader sees the old file or
    the new one, never half of one."""
    import shutil
    import tempfile

    fd, partial = tempfile.mkstemp(dir=os.path.dirname(destination) or ".", prefix=".partial-")
    os.close(fd)
    try:
        shutil.copyfile(source, partial)
        os.chmod(partial, 0o755)
        os.replace(partial, destination)
    except BaseException:
        if os.path.exists(partial):
            os.unlink(partial)
        raise


class CachedBuildExt(build_ext):
    """pybind11's build_ext with a cache of the built engine, keyed by :func:`_build_key`.

    The README's two set-up commands both install micbench, and an editable
    reinstall rebuilds the extension: without the cache each compiles the
    engine again (3.5 min and 2.9 GB at the peak on 2 cores). With it, an
    install whose sources, flags, compiler, Python and header packages are
    those of a build already made copies that build's file (a second). The
    cache holds one file per key; a build is stored by a rename, so a
    concurrent install never reads half a file. Set ``MICBENCH_BUILD_CACHE=0``
    to compile every time, or a folder to keep the cache there.
    """

    def build_extension(self, ext):
        folder = _cache_folder()
        target = self.get_ext_fullpath(ext.name)
        if folder is None:
            return super().build_extension(ext)
        key = _build_key(ext, self.compiler)
        cached = os.path.join(folder, key[:32], os.path.basename(target))
        if os.path.isfile(cached):
            os.makedirs(os.path.dirname(target) or ".", exist_ok=True)
            # (a new file renamed over the old one: a process that has the old engine loaded keeps its mapping intact)
            _copy_atomically(cached, target)
            print(f"micbench: the compiled engine for these sources is in the build cache ({cached}): not compiled again "
                  "(MICBENCH_BUILD_CACHE=0 compiles)", file=sys.stderr)
            return None
        super().build_extension(ext)
        try:
            os.makedirs(os.path.dirname(cached), exist_ok=True)
            _copy_atomically(target, cached)
        except OSError as exc:  # a cache that cannot be written costs the next install a compile, nothing more
            print(f"micbench: the build cache {folder} cannot be written ({exc.strerror or exc}); the next install compiles "
                  "again", file=sys.stderr)
        return None


ParallelCompile("MICBENCH_BUILD_JOBS", default=0).install()  # (0: every core)
setup(ext_modules=ext_modules, cmdclass={"build_ext": CachedBuildExt})
