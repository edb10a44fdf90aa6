"""Analysis of runs: the metrics, the linearised closed loop and its stability, the two-mass model, the reproduction."""
