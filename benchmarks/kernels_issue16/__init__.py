"""masndo's compiled kernels as issue 16 left them (commit 6e13d79:
`masndo.fast.compiled`'s codegen, dopri, runtime and `CompiledLoop`),
kept only for `benchmarks/bench_kernel.py` to time them side by side
with today's.  The programs (`masndo.fast.compiled.program`) are
masndo's own; only the printing of the kernels is the old one.  Nothing
in masndo imports from this folder; import it with ``benchmarks/`` on
``sys.path``.
"""
