"""What junctions compile into (docs/algorithm.md §5): boundary variables, constraint rows with their index,
and ordinary links, for every causal case, first in the pure kernel, then through the handshake.

    no conflict          scalar conflict            vector conflict
        C                 L1  L2  L3                 C1  C2  C3
        |                  \\   |   /                   \\   |   /
    L1--0--L2          src--0--(z = v)            src--0--L         z = currents into C1, C2, C3
        |                                          (L receives v_C1)
       src
"""

from __future__ import annotations

import numpy as np
import pytest

from cosim_bus.errors import ConfigError
from cosim_bus.numerics.junctions import Bond, Junction, Port, compile_junctions, format_terms, row_index
from cosim_bus.runtime.junctions import expand_junctions
from cosim_bus.runtime.local import memory_coordinator, run_memory

from . import systems as S


def inp(name: str) -> Port:
    return Port(name, False)


def out(name: str, q: int) -> Port:
    return Port(name, True, q)


def effort_bond(sub: str, q: int, **kw) -> Bond:
    """An element that decides the effort (capacitor-like: flow in, effort out of order q)."""
    return Bond(sub, out("v", q), inp("i"), **kw)


def flow_bond(sub: str, q: int, **kw) -> Bond:
    """An element that decides its flow (inductor-like: effort in, flow out of order q)."""
    return Bond(sub, inp("v"), out("i", q), **kw)


def source(sub: str, q: int, sign: int = -1) -> Bond:
    return Bond(sub, None, out("i", q), sign=sign)


def orders(*bonds: Bond) -> dict[str, int]:
    return {b.ref(p): p.order for b in bonds for p in (b.common, b.summed, b.integral)
            if p is not None and p.is_output}


def compile_one(j: Junction, driven=()):
    return compile_junctions([j], orders(*j.bonds), driven)[0]


# -- the kernel --------------------------------------------------------------------------------------
def test_no_conflict_is_ordinary_links_only():
    bonds = (effort_bond("C", 1), flow_bond("L1", 1), flow_bond("L2", 1), source("src", 2))
    c = compile_one(Junction("a", True, bonds))
    assert c.case == "no conflict" and c.providers == ("C",)
    assert c.boundary == () and c.rows == ()
    links = {ln.target: ln.terms for ln in c.links}
    assert links["L1.v"] == (("C.v", 1.0),) and links["L2.v"] == (("C.v", 1.0),)
    # the capacitor takes the current the others leave: -(L1.i + L2.i - src.i)
    assert dict(links["C.i"]) == {"L1.i": -1.0, "L2.i": -1.0, "src.i": 1.0}
    assert len(c.links) == 3


def test_scalar_conflict_one_boundary_variable_fed_to_every_receiver():
    bonds = (flow_bond("L1", 1), flow_bond("L2", 1), flow_bond("L3", 3), source("src", 2))
    c = compile_one(Junction("n", True, bonds, initial=0.4))
    assert c.case == "scalar conflict" and c.providers == ()
    (z,) = c.boundary
    assert z.name == "n" and z.initial == 0.4 and z.feeds == ("L1.v", "L2.v", "L3.v")
    (row,) = c.rows
    assert row.name == "n_sum" and dict(row.outputs) == {"L1.i": 1, "L2.i": 1, "L3.i": 1, "src.i": -1}
    assert row.boundary == ()
    assert row.index == 2  # 1 + min q over the driven outputs (the source is not driven)
    assert [ln.terms for ln in c.links] == [(("n", 1.0),)] * 3


def test_scalar_index_is_one_plus_the_least_order():
    for qs, r in (((1, 1), 2), ((2, 3), 3), ((0, 2), 1)):
        bonds = (*(flow_bond(f"L{k}", q) for k, q in enumerate(qs)), source("src", 3))
        assert compile_one(Junction("n", True, bonds)).rows[0].index == r


def test_vector_conflict_rows_boundary_variables_and_links():
    bonds = (source("src", 2), effort_bond("C1", 1), effort_bond("C2", 1), effort_bond("C3", 0),
             flow_bond("L", 1))
    c = compile_one(Junction("n", True, bonds))
    assert c.case == "vector conflict" and c.providers == ("C1", "C2", "C3")
    assert [v.name for v in c.boundary] == ["n_C1", "n_C2", "n_C3"]
    assert [v.feeds for v in c.boundary] == [("C1.i",), ("C2.i",), ("C3.i",)]
    assert [r.name for r in c.rows] == ["n_eq_C2", "n_eq_C3", "n_sum"]
    assert [r.index for r in c.rows] == [2, 1, 1]  # mixed index: C3's voltage depends on its current
    assert dict(c.rows[0].outputs) == {"C1.v": 1.0, "C2.v": -1.0}
    kcl = c.rows[2]
    assert dict(kcl.boundary) == {"n_C1": 1.0, "n_C2": 1.0, "n_C3": 1.0}
    assert dict(kcl.outputs) == {"src.i": -1.0, "L.i": 1.0}
    links = {ln.target: ln.terms for ln in c.links}
    assert links["L.v"] == (("C1.v", 1.0),)  # receivers take e_1 as ordinary input
    assert links["C2.i"] == (("n_C2", 1.0),)


def test_vector_signs_enter_the_kirchhoff_row():
    # outlet flows counted out of the evaporators, into the line (the refrigeration junction)
    bonds = (Bond("A", out("p", 1), inp("m"), sign=-1), Bond("B", out("p", 1), inp("m"), sign=-1),
             Bond("line", inp("p"), out("m", 1)))
    c = compile_one(Junction("merge", True, bonds))
    kcl = c.rows[-1]
    assert dict(kcl.boundary) == {"merge_A": -1.0, "merge_B": -1.0} and dict(kcl.outputs) == {"line.m": 1.0}
    assert {ln.target: ln.terms for ln in c.links}["A.m"] == (("merge_A", 1.0),)  # z is the port's value


def test_eliminate_solves_the_kirchhoff_row_for_the_last_provider():
    bonds = (Bond("A", out("p", 1), inp("m"), sign=-1), Bond("B", out("p", 1), inp("m"), sign=-1),
             Bond("line", inp("p"), out("m", 1)))
    c = compile_one(Junction("merge", True, bonds, eliminate=True))
    assert [v.name for v in c.boundary] == ["merge_A"]
    assert [(r.name, r.index) for r in c.rows] == [("merge_eq_B", 2)]
    # the paper's Eq. 2: u_B = m - z
    assert dict({ln.target: ln.terms for ln in c.links}["B.m"]) == {"merge_A": -1.0, "line.m": 1.0}


def test_stiff_provider_is_the_reference_and_there_is_no_kirchhoff_row():
    bonds = (effort_bond("C1", 1), Bond("E", out("v", 2), None), effort_bond("C2", 1), flow_bond("L", 1))
    c = compile_one(Junction("n", True, bonds))
    assert c.case == "vector conflict"
    assert [v.name for v in c.boundary] == ["n_C1", "n_C2"]
    assert [(r.name, dict(r.outputs), r.index) for r in c.rows] == [
        ("n_eq_C1", {"E.v": 1.0, "C1.v": -1.0}, 2), ("n_eq_C2", {"E.v": 1.0, "C2.v": -1.0}, 2)]
    assert {ln.target: ln.terms for ln in c.links}["L.v"] == (("E.v", 1.0),)
    assert "no Kirchhoff row" in c.notes[0]


def test_common_flow_junction_with_displacements_is_index_three():
    bodies = tuple(Bond(n, out("v", 1), inp("F"), out("x", 2)) for n in ("A", "B", "load"))
    c = compile_one(Junction("grip", False, bodies))
    assert c.kind == "common-flow" and c.case == "vector conflict"
    assert [(r.name, r.index) for r in c.rows] == [("grip_eq_B", 3), ("grip_eq_load", 3), ("grip_sum", 1)]
    assert dict(c.rows[0].outputs) == {"A.x": 1.0, "B.x": -1.0}
    # without displacements the same junction compares velocities: index 2
    bodies = tuple(Bond(n, out("v", 1), inp("F")) for n in ("A", "B", "load"))
    assert [r.index for r in compile_one(Junction("grip", False, bodies)).rows] == [2, 2, 1]


def test_several_junctions_get_distinct_names_and_counts_add_up():
    j1 = Junction("a", True, (flow_bond("L1", 1), flow_bond("L2", 1), source("s1", 2)))
    j2 = Junction("b", True, (Bond("C1", out("e", 1), inp("f")), Bond("C2", out("e", 1), inp("f")),
                              source("s2", 1)))
    got = compile_junctions([j1, j2], orders(*j1.bonds, *j2.bonds), boundary_names=["z"],
                            constraint_names=["g"])
    assert [c.case for c in got] == ["scalar conflict", "vector conflict"]
    assert sum(len(c.boundary) for c in got) == sum(len(c.rows) for c in got) == 3


def test_name_clashes_with_hand_written_tables_are_refused():
    j = Junction("z", True, (flow_bond("L1", 1), flow_bond("L2", 1)))
    with pytest.raises(ConfigError, match="introduce the boundary 'z', a name already in use"):
        compile_junctions([j], orders(*j.bonds), boundary_names=["z"])


def test_row_index_and_term_format():
    from cosim_bus.numerics.junctions import Row

    row = Row("g", (("A.y", 1.0), ("B.y", -2.0)), (), "")
    assert row_index(row, {"A.y": 2, "B.y": 1}, ["A", "B"]) == 2
    assert row_index(row, {"A.y": 2, "B.y": 1}, ["A"]) == 3
    assert row_index(row, {"A.y": 2, "B.y": 1}, []) is None
    assert format_terms([("a", 1.0), ("b", -1.0), ("c", 2.0), ("d", -0.5)]) == "a - b + 2 c - 0.5 d"


def test_the_kernel_loads_no_pydantic_zenoh_or_msgpack():
    import subprocess
    import sys

    code = ("import sys; import cosim_bus.numerics.junctions; "
            "print(sorted(m for m in ('pydantic', 'zenoh', 'msgpack') if m in sys.modules))")
    got = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert got.stdout.strip() == "[]"


# -- through the handshake: the plan the coordinator runs ------------------------------------------------
def handshake(raw):
    co = memory_coordinator(S.as_file(raw))
    return co, co.handshake()


def test_scalar_plan():
    _, plan = handshake(S.scalar_node())
    assert plan.boundary == ("n",) and plan.constraints == ("n_sum",)
    assert plan.index.tolist() == [2]
    assert plan.z0.tolist() == [0.4]
    for sp in plan.subsystems:
        assert sp.Gz.any() == sp.name.startswith("L")
        assert not sp.Gy.any()


def test_vector_plan_wires_the_receiver_to_the_first_provider():
    _, plan = handshake(S.vector_node())
    assert plan.boundary == ("n_C1", "n_C2", "n_C3")
    assert plan.constraints == ("n_eq_C2", "n_eq_C3", "n_sum")
    assert plan.index.tolist() == [2, 1, 1]
    assert plan.z0.tolist() == pytest.approx([2 / 3, 1 / 3, 0.0])
    L = next(sp for sp in plan.subsystems if sp.name == "L")
    assert not L.Gz.any() and L.Gy[0, plan.outputs.index("C1.v")] == 1.0 and L.Gy.sum() == 1.0
    assert plan.maps.Sz[2].tolist() == [1.0, 1.0, 1.0]  # the Kirchhoff row is explicit in z


def test_no_conflict_junction_beside_a_conflicting_one(tmp_path):
    _, plan = handshake(S.no_conflict_node())
    assert plan.boundary == ("b",) and plan.constraints == ("b_sum",) and plan.index.tolist() == [2]
    C = next(sp for sp in plan.subsystems if sp.name == "C")
    gy = {plan.outputs[j]: C.Gy[0, j] for j in np.flatnonzero(C.Gy[0])}
    assert gy == {"src.i": 1.0, "L1.i": -1.0, "L2.i": -1.0}
    summary = run_memory(S.as_file(S.no_conflict_node()), tmp_path)
    assert summary.status == "completed" and summary.index == {"b_sum": 2}


def test_stiff_source_plan_and_run(tmp_path):
    _, plan = handshake(S.stiff_node())
    assert plan.boundary == ("n_C1", "n_C2") and plan.index.tolist() == [2, 2]
    summary = run_memory(S.as_file(S.stiff_node(), "run.t_end=1.0"), tmp_path)
    assert summary.status == "completed" and summary.converged


def test_junctions_mixed_with_hand_written_tables(tmp_path):
    raw = S.scalar_node()
    raw["subsystem"] += [
        {"name": "A", "source": S.LTI, "inputs": {"u1": "z"},
         "parameters": {"A": [[-1.0]], "B": [[1.0]], "C": [[1.0]], "x0": [1.0]}},
        {"name": "B", "source": S.LTI, "inputs": {"u1": "z"},
         "parameters": {"A": [[-2.0]], "B": [[1.0]], "C": [[1.0]], "x0": [-1.0]}},
    ]
    raw["boundary"] = [{"name": "z", "initial": 1.0}]
    raw["constraint"] = [{"name": "g", "outputs": {"A.y1": 1.0, "B.y1": 1.0}}]
    _, plan = handshake(raw)
    assert plan.boundary == ("z", "n") and plan.constraints == ("g", "n_sum")  # hand-written first
    assert plan.index.tolist() == [2, 2]
    summary = run_memory(S.as_file(raw, "run.t_end=2.0"), tmp_path)
    assert summary.status == "completed" and summary.converged


def test_expansion_writes_the_links_into_the_inputs():
    co = memory_coordinator(S.as_file(S.vector_node()))
    co.handshake()
    ex = expand_junctions(co.config, co.descriptions)
    assert ex.config.junctions == ()
    assert ex.config.subsystem("L").inputs["v"].terms == (("C1.v", 1.0),)
    assert ex.config.subsystem("C2").inputs["i"].terms == (("n_C2", 1.0),)
    assert co.plan is not None and co.plan.expansion == ex  # compiled once, at the handshake
    assert [b.name for b in ex.config.boundaries] == ["n_C1", "n_C2", "n_C3"]
    assert {n: k for n, (c, k) in ex.origin().items()} == {
        "n_C1": "boundary", "n_C2": "boundary", "n_C3": "boundary",
        "n_eq_C2": "constraint", "n_eq_C3": "constraint", "n_sum": "constraint"}


def test_overrides_reach_a_bond_by_its_subsystem():
    f = S.as_file(S.vector_node(), "junction.n.bond.C2.initial=0.25", "junction.n.bond.1.sign=1")
    bonds = f.config.junctions[0].bonds
    assert bonds[2].initial == 0.25 and bonds[1].subsystem == "C1"


def prefixed_nodes(first: str, second: str) -> dict:
    """The vector node with C2 named C10, bonds C1 and C10 in the order given, and a second node n1 before
    n when C10 comes first."""
    caps = {"C1": S.sub("C1", "CapacitiveBranch", G_leak=0.5), "C10": S.sub("C10", "CapacitiveBranch", C=0.5)}
    bonds = {"C1": S.bond("C1", initial=2 / 3), "C10": S.bond("C10", initial=1 / 3)}
    n = S.node("n", S.bond("src", None, "i", sign=-1), bonds[first], bonds[second], S.bond("C3"), S.bond("L"))
    n1 = S.node("n1", S.bond("src2", None, "i", sign=-1), S.bond("L2"), S.bond("L3"))
    return S.system(
        [S.sub("src", "CurrentSource"), caps[first], caps[second], S.sub("C3", "CapacitiveBranch", C=2.0),
         S.sub("L", "InductiveBranch", E=0.5), S.sub("src2", "CurrentSource"), S.sub("L2", "InductiveBranch"),
         S.sub("L3", "InductiveBranch")],
        [n1, n] if first == "C10" else [n, n1])


@pytest.mark.parametrize("order", [("C10", "C1"), ("C1", "C10")])
def test_overrides_reach_the_bond_and_the_junction_of_their_whole_name(order):
    """C1 is not C10 and n is not n1, whichever comes first in the file."""
    raw = prefixed_nodes(*order)
    initial, capacitance = {"C1": 2 / 3, "C10": 1 / 3}, {"C1": None, "C10": 0.5}
    for name, other in (("C1", "C10"), ("C10", "C1")):
        f = S.as_file(raw, f"junction.n.bond.{name}.initial=0.25", f"subsystem.{name}.parameters.C=3.0",
                      "junction.n.initial=0.5", "junction.n1.initial=0.125")
        junctions = {j.name: j for j in f.config.junctions}
        bonds = {b.subsystem: b for b in junctions["n"].bonds}
        assert (bonds[name].initial, bonds[other].initial) == (0.25, initial[other]), (name, order)
        assert f.config.subsystem(name).parameters["C"] == 3.0, (name, order)
        assert f.config.subsystem(other).parameters.get("C") == capacitance[other], (name, order)
        assert (junctions["n"].initial, junctions["n1"].initial) == (0.5, 0.125), order
        assert [b.subsystem for b in junctions["n"].bonds][1:3] == list(order)
