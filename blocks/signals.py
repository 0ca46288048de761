"""Signal-name conventions shared by every block and the network.

A block's signals are vectors written ``name[i]`` (python-control's
convention).  Inside an agent, blocks talk over a *bus*: a block input named
``sig[i]`` reads the output ``sig[i]`` that some block of the same agent
publishes; an input named ``<agent>__sig[i]`` (double underscore) reads a
neighbour's published signal; ``yr``, ``dyr`` and ``ddyr`` come from the
leader.  Every block of an agent therefore publishes distinct output names.

python-control (>= 0.10) forbids '.' in system and signal names, so the
closed loop labels a signal ``A1_y[0]``; files and reports write it
``A1.y[0]``.  `dotted` and `undotted` convert between the two; they are
one-to-one because masndo's signal names never contain '_'.
"""

import re

__all__ = ["vec", "block_name", "closed_loop_label", "dotted", "undotted",
           "neighbour_signal", "LEADER_SIGNALS"]

#: Signals published by the leader block.
LEADER_SIGNALS: tuple[str, ...] = ("yr", "dyr", "ddyr")

_LABEL = re.compile(r"^(?P<agent>.+)_(?P<sig>[A-Za-z][A-Za-z0-9]*\[\d+\])$")


def vec(name: str, size: int) -> list[str]:
    """``['name[0]', ..., 'name[size-1]']``."""
    return [f"{name}[{i}]" for i in range(size)]


def block_name(agent: str, block: str) -> str:
    """The python-control system name of an agent's block: ``A1_plant``."""
    return f"{agent}_{block}"


def closed_loop_label(agent: str, signal: str) -> str:
    """The closed-loop label of an agent's signal: ``A1_y[0]``."""
    return f"{agent}_{signal}"


def neighbour_signal(agent: str, signal: str) -> str:
    """The input name a block uses to read a neighbour's signal:
    ``A2__x1[0]``."""
    return f"{agent}__{signal}"


def dotted(label: str) -> str:
    """``'A1_y[0]'`` -> ``'A1.y[0]'``; labels without an agent (``yr[0]``,
    ``t``) are returned unchanged."""
    m = _LABEL.match(label)
    return f"{m['agent']}.{m['sig']}" if m else label


def undotted(name: str) -> str:
    """Inverse of `dotted`: ``'A1.y[0]'`` -> ``'A1_y[0]'``."""
    agent, dot, sig = name.rpartition(".")
    return f"{agent}_{sig}" if dot else name
