"""Control protocols, each defined once in SymPy (`base`), from which the
python-control blocks, the fused kernels and the FMUs' C code are
generated.  `dsc` holds the blocks the shipped protocols share, `shipped`
the two protocols ``corrected`` and ``paper``."""

from masndo.protocols.base import (
    LEADER_SIGNALS, PROTOCOLS, AgentDefinition, AgentSymbols, Block,
    Protocol, get_protocol, parameter_entries, register)
from masndo.protocols.dsc import DSCProtocol
from masndo.protocols.shipped import Corrected, Paper

__all__ = ["Protocol", "DSCProtocol", "Block", "AgentSymbols",
           "AgentDefinition", "Corrected", "Paper", "PROTOCOLS",
           "LEADER_SIGNALS", "get_protocol", "register",
           "parameter_entries"]
