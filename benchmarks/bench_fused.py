"""The fast-path benchmark: the same as ``masndo bench``.

Paper scenario on the plain interconnect, the one-pass interconnect and
the fused path on its two backends, numpy with scipy's solve_ivp and
compiled (20 s, RK45 rtol 1e-6); rings of N paper followers on the
fused path; a 1000-run Monte Carlo of the paper scenario as one fused
batch.  Each case runs in its own process (its peak memory is its own);
the table gives wall times, evaluations, time per evaluation, peak memory,
the ratios and the growth exponent in N.  See `masndo.studies.bench`.

    python benchmarks/bench_fused.py [--sizes 10,100,1000,10000] [--runs 1000]
"""

import sys

from masndo.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
