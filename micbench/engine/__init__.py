"""The compiled engine: the loop of :mod:`micbench.sim.loop` in C++ (``_engine.cpp``), under the loop.

:mod:`micbench.engine.compiled` says whether it is built and current, what
it can run, and runs it from the constants the plant and the controller
declare. It is an engine, not a second model: ``tests/test_engine.py``
holds the two loops together signal by signal.
"""
