"""What masndo reads and writes, above the loop.

- `scenario`: TOML scenario files to a `Network` and its settings;
- `problems`: the one collector of the problems found in a scenario or
  sweep file, and the one number check;
- `plot`: the figures (matplotlib; numerics never import it).

Writing files and folders atomically is `masndo.outputs`, below every layer
(the FMU export and the compiled cache write through it too).
"""
