"""Studies built on the loop: each runs loops and writes a report.

- `reproduce`: the paper's scenario, both protocols, with and without NDO;
- `sample_study`: the sampled loop at several communication steps;
- `compare`: protocols, delays, losses, event triggers and input bounds
  on one scenario, with delay margins and trigger savings;
- `verify`: a native loop against the same loop with FMU plants;
- `bench`: the fast-path benchmark table;
- `sweeps`: parameter sweeps and Monte Carlo studies on Dask.
"""
