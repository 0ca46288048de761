"""Analyses of a closed loop.

- `linearize`: linearisation along a trajectory (`linearize_along`), the
  loop's Jacobian assembled from its blocks' Jacobians;
- `trajectory`: analyses built on it (frozen eigenvalues, the NDO's
  disturbance attenuation, Floquet multipliers);
- `design`: the paper's design conditions (Eq. 11, Theorem 1).
"""
