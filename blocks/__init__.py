"""Blocks of the networked closed loop, each a `control.NonlinearIOSystem`.

The plant (`plant`), the leader and disturbance sources (`sources`), and
the controller's blocks, generated from the protocol's definition
(`generated`; `ndo`, `filter`, `consensus` and `laws` generate one block
on its own, with the observer designs `LinearGain`, `NonlinearGain`).
`signals` fixes the naming conventions that let the network connect blocks
by name, so any one block can be replaced by another that reads and
publishes the same signal names.
"""

from masndo.blocks.consensus import consensus_block, tracking_monitor
from masndo.blocks.filter import dsc_filter
from masndo.blocks.laws import (
    backstepping_law, corrected_first_law, paper_first_law,
    velocity_message)
from masndo.blocks.ndo import LinearGain, NonlinearGain, ndo_block
from masndo.blocks.plant import plant_block
from masndo.blocks.sources import (
    Sinusoid, SumOfSinusoids, disturbance_block, leader_block)

#: The shipped protocols' names (the registry, with user protocols, is
#: `masndo.protocols.PROTOCOLS`).
PROTOCOLS = ("corrected", "leader_observer", "paper")

__all__ = [
    "plant_block", "ndo_block", "LinearGain", "NonlinearGain", "dsc_filter",
    "consensus_block", "tracking_monitor", "backstepping_law",
    "corrected_first_law", "paper_first_law", "velocity_message",
    "PROTOCOLS", "Sinusoid", "SumOfSinusoids", "leader_block",
    "disturbance_block",
]
