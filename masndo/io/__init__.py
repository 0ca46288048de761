"""What masndo reads and writes, above the loop.

- `scenario`: TOML scenario files to a `Network` and its settings;
- `plot`: the figures (matplotlib; numerics never import it).

Writing files and folders atomically is `masndo.outputs`, and collecting
the problems of an input (a scenario or sweep file, the simulation
settings, a graph) is `masndo.problems`, both below every layer (the FMU
export and the compiled cache write through `masndo.outputs` too).
"""
