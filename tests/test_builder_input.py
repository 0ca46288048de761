"""Bad input to the public builders gets one clear error naming it.

A user calling a block builder, a protocol lookup, the design check's
certificate or graph numbers the wrong way gets a `masndo.errors` error
(also the builtin it stands for) that names the argument, what it must be
and what was found, every problem at once; never a bare KeyError,
IndexError or TypeError from inside.  Oracle: the rules of each
argument, as the docstrings state them, and, for the certificate, its
result on the same matrix given as an array.
"""

import numpy as np
import pytest

from masndo.analysis.design import lyapunov_certificate
from masndo.blocks import (LinearGain, Sinusoid, SumOfSinusoids,
                           backstepping_law, consensus_block,
                           corrected_first_law, dsc_filter, leader_block,
                           ndo_block)
from masndo.errors import DimensionError, ProtocolError
from masndo.models import get_model
from masndo.protocols import get_protocol


@pytest.fixture(scope="module")
def paper():
    return get_model("paper").compile()


@pytest.mark.parametrize("q", [0, 3])
def test_an_observer_level_the_model_has_not(paper, q):
    with pytest.raises(DimensionError) as info:
        ndo_block(paper, q, LinearGain(1.0, m=2))
    msg = str(info.value)
    assert f"no block 'ndo{q}'" in msg and "(n = 2)" in msg
    assert "'ndo1', 'ndo2'" in msg.replace('"', "'")
    assert isinstance(info.value, ValueError)


def test_a_filter_level_below_one(paper):
    with pytest.raises(DimensionError, match=r"no block 'filter0'"):
        dsc_filter(0, 2, 0.02)


@pytest.mark.parametrize("gain, shape", [(np.ones((3, 3)), "(3, 3)"),
                                         ([1.0, 2.0, 3.0], "(3,)")])
def test_a_law_gain_of_the_wrong_shape(paper, gain, shape):
    with pytest.raises(DimensionError) as info:
        backstepping_law(paper, 2, gain)
    msg = str(info.value)
    assert "`C2` must be a scalar, a length-2 vector or a (2, 2) matrix" \
        in msg and f"not of shape {shape}" in msg
    with pytest.raises(DimensionError, match=r"`C1` must be a scalar"):
        corrected_first_law(paper, gain, {"A2": 1.0}, 0.0)


def test_a_law_gain_given_as_a_scalar_or_diagonal_is_the_matrix(paper):
    x = np.random.default_rng(0).normal(size=len(
        backstepping_law(paper, 2, 3.0).input_labels))
    scalar = backstepping_law(paper, 2, 3.0).output(0.0, [], x)
    diagonal = backstepping_law(paper, 2, [3.0, 3.0]).output(0.0, [], x)
    full = backstepping_law(paper, 2, 3.0 * np.eye(2)).output(0.0, [], x)
    np.testing.assert_array_equal(scalar, full)
    np.testing.assert_array_equal(diagonal, full)


def test_consensus_weights_every_problem_at_once():
    with pytest.raises(DimensionError) as info:
        consensus_block(1, {"A2": -1.0, "A3": float("nan"), "A4": 0.5},
                        -0.5)
    msg = str(info.value)
    assert "3 problems" in msg
    assert "`neighbours['A2']`" in msg and "`neighbours['A3']`" in msg
    assert "`h`" in msg and "A4" not in msg


def test_consensus_weights_that_are_valid_are_used():
    z1 = consensus_block(1, {"A2": 1.0, "A3": 0.5}, 0.0)
    np.testing.assert_array_equal(z1.D, [[1.5, -1.0, -0.5]])


@pytest.mark.parametrize("bad", [[], {}, 3, None])
def test_get_protocol_of_a_non_name(bad):
    with pytest.raises(ProtocolError, match="unknown protocol"):
        get_protocol(bad)


def test_lyapunov_certificate_of_nested_lists_is_the_arrays():
    M = [[2.0, -1.0, 0.0], [-1.0, 2.0, -1.0], [0.0, -0.5, 1.5]]
    P, lam = lyapunov_certificate(M)
    P0, lam0 = lyapunov_certificate(np.array(M))
    np.testing.assert_array_equal(P, P0)
    assert lam == lam0 > 0


@pytest.mark.parametrize("bad, found", [([[1.0, 2.0, 3.0]], "(1, 3)"),
                                        ([1.0, 2.0], "(2,)"),
                                        (np.zeros((0, 0)), "(0, 0)")])
def test_lyapunov_certificate_of_a_non_square_matrix(bad, found):
    with pytest.raises(DimensionError) as info:
        lyapunov_certificate(bad)
    assert "must be a square (N, N) matrix" in str(info.value)
    assert f"found shape {found}" in str(info.value)


def test_lyapunov_certificate_of_strings():
    with pytest.raises(DimensionError, match="matrix of numbers"):
        lyapunov_certificate([["a", "b"], ["c", "d"]])


def test_graph_numbers_of_a_network_names_its_topology():
    import masndo
    from masndo.analysis.design import graph_numbers
    from masndo.errors import GraphError
    net = masndo.load_scenario("paper").network
    with pytest.raises(GraphError, match=r"network.topology.*found a "
                                         r"Network"):
        graph_numbers(net)
    assert graph_numbers(net.topology)["N"] == 4


@pytest.mark.parametrize("components, found", [
    ([], "found none"),
    ([SumOfSinusoids(), Sinusoid(1.0, 0.5)], "components [1] are not "
                                             "(found ['Sinusoid']")])
def test_leader_block_of_what_is_not_a_sum_of_sinusoids(components, found):
    with pytest.raises(DimensionError) as info:
        leader_block(components)
    assert "one SumOfSinusoids per output component" in str(info.value)
    assert found in str(info.value)
