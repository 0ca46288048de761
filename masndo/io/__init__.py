"""What masndo reads and writes.

- `scenario`: TOML scenario files to a `Network` and its settings;
- `outdir`: output files and folders written whole or not at all;
- `plot`: the figures (matplotlib; numerics never import it).
"""
