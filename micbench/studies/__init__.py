"""Studies over many runs: comparisons, sweeps, the regression gate and the plug-in conformance checks."""
