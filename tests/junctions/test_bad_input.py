"""Junctions that cannot be solved: a ConfigError before step 0 whose problems name the junction and the
bond (``junction.<name>.bond.<subsystem>``) and say which causality or derivative would make it solvable.

File-level problems come from ``parse_system`` alone; causal ones need the subsystems' descriptions (the
handshake); a singular ds/dz at the initial point is found by one z-query at state 0, before any step.
"""

from __future__ import annotations

import copy

import pytest

from cosim_bus.cli import main
from cosim_bus.config import parse_system
from cosim_bus.errors import ConfigError
from cosim_bus.runtime.local import memory_coordinator
from cosim_bus.runtime.preflight import check_initial_jacobian

from ..conftest import ROOT
from . import systems as S


def file_problems(raw) -> list[str]:
    with pytest.raises(ConfigError) as info:
        parse_system(copy.deepcopy(raw))
    return info.value.problems


def handshake_problems(raw) -> list[str]:
    co = memory_coordinator(S.as_file(raw))
    with pytest.raises(ConfigError) as info:
        co.handshake()
    for service in co.transport.services.values():  # nothing but the describe request was served
        assert service.served == 1 and service._state == 0
    return info.value.problems


def only(problems: list[str], start: str) -> str:
    hits = [p for p in problems if p.startswith(start)]
    assert len(hits) == 1, problems
    return hits[0]


def bond_of(raw, k: int) -> dict:
    return raw["junction"][0]["bond"][k]


# -- the file alone ------------------------------------------------------------------------------------
def test_unknown_subsystem_in_a_bond():
    raw = S.vector_node()
    bond_of(raw, 1)["subsystem"] = "Cx"
    assert "no subsystem named 'Cx'" in only(file_problems(raw), "junction.n.bond.Cx")


def test_a_bond_with_no_port():
    raw = S.vector_node()
    raw["junction"][0]["bond"][1] = {"subsystem": "C1"}
    assert "names no port" in only(file_problems(raw), "junction.n.bond.C1")


def test_two_junctions_fighting_over_one_port():
    raw = S.vector_node()
    raw["junction"].append(S.node("m", S.bond("C2", None, "i"), S.bond("L", "v", None)))
    problems = file_problems(raw)
    text = only(problems, "junction.m.bond.C2")
    assert "port C2.i is already a bond of junction n" in text and "give each junction its own port" in text
    assert "port L.v is already a bond of junction n" in only(problems, "junction.m.bond.L")


def test_a_port_fed_both_by_hand_and_by_a_junction():
    raw = S.vector_node()
    raw["subsystem"][4]["inputs"] = {"v": "C1.v"}
    assert "also a bond port of junction n" in only(file_problems(raw), "subsystem.L.inputs.v")


@pytest.mark.parametrize(("mutate", "field", "text"), [
    (lambda r: bond_of(r, 1).update(displacement="x"), "junction.n.bond.C1.displacement", "use 'momentum'"),
    (lambda r: bond_of(r, 1).update(efort="v"), "junction.n.bond.C1.efort", "allowed here: subsystem, effort"),
    (lambda r: bond_of(r, 1).update(sign=2), "junction.n.bond.C1.sign", "1 or -1"),
    (lambda r: r["junction"][0].update(kind="zero"), "junction.n.kind", "'common-effort' or 'common-flow'"),
    (lambda r: r["junction"][0].update(bond=r["junction"][0]["bond"][:1]), "junction.n.bond", "at least 2"),
    (lambda r: r["junction"].append(copy.deepcopy(r["junction"][0])), "junction.n", "more than one [[junction]]"),
], ids=["displacement-at-0", "unknown-key", "sign", "kind", "one-bond", "duplicate-name"])
def test_file_errors_name_the_field(mutate, field, text):
    raw = S.vector_node()
    mutate(raw)
    assert text in only(file_problems(raw), field)


# -- causality, from the descriptions ----------------------------------------------------------------
def test_a_port_the_subsystem_does_not_have():
    raw = S.vector_node()
    bond_of(raw, 1)["effort"] = "u"
    assert "C1 has no port 'u' (inputs: i; outputs: v)" in only(handshake_problems(raw), "junction.n.bond.C1")


def lti(name: str, inputs: list[str], outputs: list[str], **links) -> dict:
    """A first-order LTI plant with the given port names (every output of relative order 1)."""
    n_in, n_out = len(inputs), len(outputs)
    return {"name": name, "source": S.LTI, "inputs": links,
            "parameters": {"A": [[-1.0]], "B": [[1.0] * n_in], "C": [[1.0]] * n_out, "inputs": inputs,
                           "outputs": outputs}}


def test_an_element_that_outputs_both_or_neither():
    raw = S.system([S.sub("C", "CapacitiveBranch"), S.sub("L", "InductiveBranch"),
                    lti("Both", ["u"], ["v", "i"], u="C.v"), lti("Neither", ["v", "i"], ["y"])],
                   [S.node("n", S.bond("C"), S.bond("L"), S.bond("Both"), S.bond("Neither"))])
    problems = handshake_problems(raw)
    both = only(problems, "junction.n.bond.Both")
    assert "outputs both the effort (v) and the flow (i)" in both and "make one of them an input" in both
    neither = only(problems, "junction.n.bond.Neither")
    assert "decides neither the effort (v) nor the flow (i), both are inputs" in neither
    assert "must output one of them" in neither


def test_an_effort_taker_without_its_flow_leaves_the_junction_undetermined():
    raw = S.vector_node()
    raw["junction"][0]["bond"][4] = {"subsystem": "L", "effort": "v"}
    text = only(handshake_problems(raw), "junction.n.bond.L")
    assert "takes the effort (v) as input, so it decides its flow, but no flow port is named" in text
    assert 'add flow = "<output of L>"' in text


def test_a_flow_taker_without_its_effort():
    raw = S.vector_node()
    raw["junction"][0]["bond"][1] = {"subsystem": "C1", "flow": "i"}
    assert "must decide the effort, but no effort port is named" in only(handshake_problems(raw),
                                                                         "junction.n.bond.C1")


def test_only_sources_leave_the_effort_undetermined():
    raw = S.system([S.sub("s1", "CurrentSource"), S.sub("s2", "CurrentSource")],
                   [S.node("n", S.bond("s1", None, "i"), S.bond("s2", None, "i", sign=-1))])
    text = only(handshake_problems(raw), "junction.n")
    assert "the effort is undetermined" in text and "connect an element that takes the effort as input" in text


def test_two_ideal_sources_over_determine_the_junction():
    raw = S.system([S.sub("E1", "VoltageSource"), S.sub("E2", "VoltageSource"), S.sub("L", "InductiveBranch")],
                   [S.node("n", S.bond("E1", "v", None), S.bond("E2", "v", None), S.bond("L"))])
    text = only(handshake_problems(raw), "junction.n")
    assert "E1 and E2 both decide the effort" in text and "over-determined" in text


def test_an_index_the_source_cannot_serve():
    raw = S.scalar_node()
    raw["subsystem"][0]["parameters"]["order"] = 0
    text = only(handshake_problems(raw), "junction.n.bond.src")
    assert "constraint n_sum has index 2" in text
    assert "needs src.i and its derivatives up to order 1" in text
    assert "declare a relative order of at least 1" in text
    # order 1 is enough
    raw["subsystem"][0]["parameters"]["order"] = 1
    memory_coordinator(S.as_file(raw)).handshake()


def test_initial_values_where_nothing_is_a_boundary_variable():
    raw = S.vector_node()
    raw["junction"][0]["initial"] = 1.0
    bond_of(raw, 4)["initial"] = 1.0
    problems = handshake_problems(raw)
    assert "give each provider's flow 'initial' in its bond instead" in only(problems, "junction.n.initial")
    assert "L does not take the flow as input" in only(problems, "junction.n.bond.L.initial")


def test_no_conflict_anywhere():
    raw = S.system([S.sub("C", "CapacitiveBranch"), S.sub("L", "InductiveBranch")],
                   [S.node("n", S.bond("C"), S.bond("L"))])
    assert "no causal conflict anywhere" in handshake_problems(raw)[0]


# -- a singular ds/dz at the initial point --------------------------------------------------------------
def flat(name: str) -> dict:
    """Declares relative order 1, but its y' does not depend on its input (B = 0)."""
    return {"name": name, "source": S.LTI, "parameters": {"A": [[-1.0]], "B": [[0.0]], "C": [[1.0]],
                                                           "x0": [0.1], "inputs": ["v"], "outputs": ["i"]}}


def test_branches_that_do_not_respond_make_ds_dz_singular():
    raw = S.system([S.sub("src", "CurrentSource"), flat("F1"), flat("F2")],
                   [S.node("n", S.bond("src", None, "i", sign=-1), S.bond("F1"), S.bond("F2"))])
    co = memory_coordinator(S.as_file(raw))
    co.handshake()
    with pytest.raises(ConfigError) as info:
        check_initial_jacobian(co)
    problems = info.value.problems
    assert "ds/dz at the initial point" in problems[0] and "nothing was stepped" in problems[0]
    column = only(problems, "junction.n: boundary variable n")
    assert "no element's flow (F1.i, F2.i) responds to the effort" in column
    assert "declare the relative order at which its flow does respond" in column
    for service in co.transport.services.values():
        assert service._state == 0  # queried at state 0, never stepped


def test_a_wrong_sign_gives_dependent_columns(tmp_path, capsys):
    system = ROOT / "examples" / "refrigeration" / "branch.toml"
    code = main(["run", str(system), "--transport", "memory", "--out", str(tmp_path / "run"),
                 "--set", "junction.merge.bond.B.sign=1"])
    err = capsys.readouterr().err
    assert code == 2
    assert "singular" in err and "merge_A" in err and "merge_B" in err and "check the signs of these bonds" in err
    assert not (tmp_path / "run" / "results.csv").exists()
    # describe shows the structure and the same problem
    assert main(["describe", str(system), "--set", "junction.merge.bond.B.sign=1"]) == 2
    captured = capsys.readouterr()
    assert "merge_sum   index r = 1:  line.mdot - merge_A + merge_B = 0" in captured.out
    assert "check the signs" in captured.err
