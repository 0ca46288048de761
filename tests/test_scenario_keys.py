"""The table of scenario keys (`masndo.io.scenario_keys`) against the
validator and the objects it fills in.

Oracles: the `Communication` dataclass's fields and defaults,
`SIMULATION_DEFAULTS`, and the validator itself: a key of the table put
into its table of the paper's scenario is never refused as unknown, a key
that is not in it is refused at its path, and a scenario that leaves out a
key gets the table's default.
"""

import copy
import dataclasses
import tomllib
from importlib import resources

import pytest

from masndo.errors import ScenarioError
from masndo.io.scenario import parse_scenario
from masndo.io.scenario_keys import (KEYS, NO_DEFAULT, TABLES, Described,
                                     defaults_of, keys_of)
from masndo.loop.communication import Communication
from masndo.loop.simulate import SIMULATION_DEFAULTS


def _paper():
    text = resources.files("masndo.scenarios").joinpath(
        "paper.toml").read_text()
    return tomllib.loads(text)


#: where a table of each kind sits in the paper's scenario, and the path
#: the validator names it by (None: the top level)
def _place(data, table):
    """``(the dict holding the table's keys, its path in messages)``."""
    data.setdefault("sampling", {"step": 0.01})
    if table == "":
        return data, ""
    if table in ("graph", "leader", "simulation", "sampling",
                 "defaults"):
        return data[table], table
    if table == "communication":
        data["communication"] = {}
        return data["communication"], "communication"
    if table == "graph.schedule":
        g = data["graph"]
        g["schedule"] = [{"start": 0.0, "adjacency": g.pop("adjacency"),
                          "pinning": g.pop("pinning")}]
        return g["schedule"][0], "graph.schedule[0]"
    agent = data["agents"][0]
    if table == "agents":
        return agent, "agents[0] (A1)"
    if table == "fmu":
        agent["fmu"] = {"path": "plant.fmu"}
        return agent["fmu"], "agents[0] (A1).fmu"
    if table == "ndo":
        return agent["ndo"][0], "agents[0] (A1).ndo[0]"
    if table == "signal":
        comp = {"terms": data["leader"]["components"][0]}
        data["leader"]["components"][0] = comp
        return comp, "leader.components[0]"
    if table == "term":
        return data["leader"]["components"][0][0], \
            "leader.components[0][0]"
    raise AssertionError(table)


def _problems(data):
    try:
        parse_scenario(data, base_dir=".")
    except ScenarioError as exc:
        return exc.problems
    return []


@pytest.mark.parametrize("table", list(TABLES))
def test_an_unlisted_key_is_refused_at_its_path(table):
    data = _paper()
    where, path = _place(data, table)
    where["not_a_key"] = 1.0
    want = f"{path}.not_a_key" if path else "not_a_key"
    hits = [p for p in _problems(data) if p.where == want]
    assert len(hits) == 1, _problems(data)
    assert "unknown key" in str(hits[0])


@pytest.mark.parametrize("key", KEYS, ids=lambda k: f"{k.table}.{k.name}")
def test_every_listed_key_is_accepted_as_a_key(key):
    """Put the key (with a placeholder value: the value may be refused,
    but never the key) into its table."""
    tables = ["agents", "defaults"] if key.table == "agents" and \
        key.name not in ("name", "x0") else [key.table]
    for table in tables:
        data = _paper()
        where, path = _place(data, table)
        where.setdefault(key.name, copy.deepcopy(where.get(key.name, 1.0)))
        unknown = [p for p in _problems(data) if "unknown key" in str(p)]
        assert not unknown, unknown


def test_communication_keys_are_the_dataclass_fields_with_its_defaults():
    fields = {f.name: f.default for f in dataclasses.fields(Communication)}
    assert tuple(fields) == keys_of("communication")
    for k in KEYS:
        if k.table == "communication":
            want = None if k.default is NO_DEFAULT else k.default
            assert fields[k.name] == want, k.name


def test_simulation_defaults_are_the_entry_points():
    for name in keys_of("simulation"):
        assert name in SIMULATION_DEFAULTS
    for name, value in defaults_of("simulation").items():
        assert SIMULATION_DEFAULTS[name] == value


def test_a_scenario_without_the_keys_gets_the_tables_defaults():
    data = _paper()
    del data["simulation"]
    del data["defaults"]["tau"]
    sc = parse_scenario(data)
    assert sc.simulation == defaults_of("simulation")
    tau = defaults_of("agents")["tau"]
    for a in sc.network.agents:              # one filter per level < n
        assert [list(t) for t in a.tau] == [[tau] * 2]


def test_defaults_table_is_the_agent_keys_but_name_and_x0():
    assert set(keys_of("defaults")) == set(keys_of("agents")) - {"name",
                                                                 "x0"}
    for k in KEYS:
        assert k.table in TABLES
        assert isinstance(k.default, Described) or k.default is None or \
            isinstance(k.default, (bool, int, float, str, dict, list))
