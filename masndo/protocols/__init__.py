"""Control protocols, each defined once in SymPy (`base`), from which the
python-control blocks, the fused kernels and the FMUs' C code are
generated.  `dsc` holds the blocks the shipped protocols share, `shipped`
the two protocols ``corrected`` and ``paper``, `leader_observer` the
``leader_observer`` protocol (a distributed observer of the leader's
exosystem)."""

from masndo.protocols.base import (
    GAIN_RULES, LEADER_SIGNALS, PROTOCOLS, AgentDefinition, AgentSymbols,
    Block, Protocol, get_protocol, parameter_entries, register)
from masndo.protocols.dsc import DSCProtocol
from masndo.protocols.shipped import Corrected, Paper
from masndo.protocols.leader_observer import LeaderObserver

#: `register` under the name the top-level package exports it by
register_protocol = register

__all__ = ["Protocol", "DSCProtocol", "Block", "AgentSymbols",
           "AgentDefinition", "Corrected", "Paper", "LeaderObserver", "PROTOCOLS",
           "LEADER_SIGNALS", "get_protocol", "register", "register_protocol",
           "parameter_entries", "GAIN_RULES"]
