"""Applications: compare, the studies, sensitivity, sweeps, validation and benchmarks."""
