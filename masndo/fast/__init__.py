"""The fast path: the closed loop as one vectorised system.

- `fused`: `FusedLoop`, the interconnect's closed loop over agents grouped
  by model, generated from the protocol's definition, with a numpy and a
  compiled backend;
- `compiled`: the straight-line program of a group (`compiled.program`),
  the numba kernels printed from it and scipy's RK45 compiled;
- `batch`: Monte Carlo batches as one fused system with per-run metrics;
- `generators`: large networks (rings, grids, random geometric graphs).
"""
