"""The fast path: the closed loop as one vectorised system.

- `fused`: `FusedLoop`, the same equations as the interconnect over agents
  grouped by model, with a numpy and a compiled backend;
- `compiled`: numba kernels generated from the models' SymPy definitions
  and scipy's RK45 compiled;
- `batch`: Monte Carlo batches as one fused system with per-run metrics;
- `generators`: large networks (rings, grids, random geometric graphs).
"""
