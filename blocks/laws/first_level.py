"""The level-1 laws of the two protocols and the corrected protocol's
message, generated on their own from the protocols' definitions
(`masndo.protocols.shipped`: ``Corrected.first_level``, ``message``,
``Paper.first_level``).
"""

__all__ = ["corrected_first_law", "paper_first_law", "velocity_message"]


def velocity_message(compiled_model, name="message"):
    """What agent j sends its neighbours besides x1, ``v``.

    ``v = F^1 + G^1 x^2 + Dhat^1``.

    Inputs ``x1``, ``x2``, ``Dhat1``; output ``v``."""
    from masndo.blocks.generated import standalone_block
    return standalone_block("corrected", compiled_model, "message", {},
                            name=name)


def corrected_first_law(compiled_model, C1, neighbours, h, name="law1"):
    """Level-1 law of the ``corrected`` protocol.

    Inputs ``x1``, ``Dhat1``, ``z1``, each neighbour's ``<j>__v`` and, if
    ``h > 0``, ``dyr``; outputs ``alpha1`` and ``c1``.  ``neighbours`` maps
    neighbour names to weights a_ij; ``C1`` is an (m, m) gain."""
    from masndo.blocks.generated import standalone_block
    return standalone_block("corrected", compiled_model, "law1", {"C1": C1},
                            neighbours=neighbours, h=h, name=name)


def paper_first_law(compiled_model, C1, h, name="law1"):
    """Level-1 law of the ``paper`` protocol (paper equation 11, printed).

    Inputs ``x1``, ``Dhat1``, ``z1`` and, if ``h > 0``, ``yr``; outputs
    ``alpha1`` and ``c1``."""
    from masndo.blocks.generated import standalone_block
    return standalone_block("paper", compiled_model, "law1", {"C1": C1},
                            h=h, name=name)
