"""masndo's hand-written controller kernels before issue 15, kept only for
`benchmarks/bench_protocols.py` to time them side by side with the code
generated from the protocols' definitions.

``fused.HandwrittenLoop`` is the former `masndo.fast.fused.FusedLoop`
(vectorised numpy controller written by hand), ``compiled.CompiledLoop``
its compiled form with ``kernels.phase1`` / ``kernels.phase2`` (scalar
numba, written by hand) and ``codegen`` the glue that joined them to the
models' generated level functions (as at commit 7027280, with imports
pointing here).  Nothing in masndo imports from this folder; import it
with ``benchmarks/`` on ``sys.path``.
"""
