"""Bond-graph junctions compiled into boundary variables, constraint rows and ordinary links (docs/algorithm.md §5).

A junction joins bonds. At a common-effort junction (0-junction) every bond shares one effort and the
flows, each counted into its element, sum to zero; a common-flow junction (1-junction) is the dual. Below,
the *common* variable is the one shared (effort at a 0-junction, flow at a 1-junction) and the *summed*
variable the one that sums to zero. Each bond names the ports of one subsystem that carry them; whether a
port is an output (the element decides it) or an input (the element receives it) comes from the
subsystem's description. ``sign`` is +1 when the port's summed variable is counted into the element and
-1 when the subsystem counts it the other way.

Causality decides the case::

    providers (common port an output)   compiled into
    ---------------------------------   ---------------------------------------------------------------
    exactly one, P                      no conflict: receivers' common inputs <- P's common output;
                                        P's summed input <- -(1/sign_P) sum_j sign_j f_j  (ordinary links)
    none                                scalar conflict: z = the common variable, fed to every receiver;
                                        g = sum_j sign_j f_j = 0,  index 1 + min q
    p >= 2                              vector conflict: z_i = the value at provider i's summed
                                        input port (its flow into the element is sign_i z_i);
                                        g_i = e_1 - e_(i+1)  (i = 1..p-1, index 1 + min(q_1, q_(i+1)));
                                        g_p = sum_i sign_i z_i + sum_j sign_j f_j = 0  (index 1);
                                        receivers' common inputs <- e_1 (ordinary links)

Two refinements of the vector case. A provider that takes no summed input (an ideal source of the common
variable) becomes the reference e_1 and absorbs any imbalance, so there is no Kirchhoff row and no z of its
own; two such providers over-determine the junction. With ``eliminate`` the Kirchhoff row is solved for
the last provider's z (the paper's Eq. 2: u_B = m - z), which then is fed the affine combination
-(1/sign_p)(sum_(i<p) sign_i z_i + sum_j sign_j f_j); one boundary variable and one constraint fewer.

A provider may also name the time integral of its common variable (``integral``: displacement at a
common-flow junction, momentum at a common-effort one). When every provider does, the equality rows
compare the integrals, which is the drift-free position-level form (a rigid connection is x_1 = x_2,
index 3 for positions of masses, rather than v_1 = v_2, index 2).

This module is pure: the standard library and :mod:`cosim_bus.errors` only. Problems are collected and
raised together as one :class:`ConfigError`, each naming ``junction.<name>.bond.<subsystem>`` and what
causality or derivative would make the junction solvable.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

from ..errors import ConfigError

__all__ = [
    "Port",
    "Bond",
    "Junction",
    "Variable",
    "Row",
    "Link",
    "Compiled",
    "compile_junctions",
    "format_terms",
    "row_index",
]

Case = Literal["no conflict", "scalar conflict", "vector conflict"]


@dataclass(frozen=True)
class Port:
    """A port of a bond as the subsystem describes it; ``order`` is the relative order q of an output."""

    name: str
    is_output: bool
    order: int | None = None


@dataclass(frozen=True)
class Bond:
    """One bond of a junction: the ports of ``subsystem`` carrying the common and summed variables."""

    subsystem: str
    common: Port | None
    summed: Port | None
    integral: Port | None = None
    sign: int = 1
    initial: float | None = None  # initial value of the summed input, when it becomes a boundary variable

    def ref(self, port: Port) -> str:
        return f"{self.subsystem}.{port.name}"


@dataclass(frozen=True)
class Junction:
    """A junction as declared: ``common_effort`` for a 0-junction, False for a 1-junction."""

    name: str
    common_effort: bool
    bonds: tuple[Bond, ...]
    initial: float | None = None  # initial common variable, when it becomes the boundary variable
    eliminate: bool = False

    @property
    def words(self) -> tuple[str, str, str]:
        """(common, summed, integral) in the junction's physical words."""
        return ("effort", "flow", "momentum") if self.common_effort else ("flow", "effort", "displacement")

    @property
    def kind(self) -> str:
        return "common-effort" if self.common_effort else "common-flow"


@dataclass(frozen=True)
class Variable:
    """A boundary variable a junction introduces, and the inputs it feeds (``SUBSYSTEM.PORT``)."""

    name: str
    initial: float
    meaning: str
    feeds: tuple[str, ...]


@dataclass(frozen=True)
class Row:
    """A constraint row g = sum outputs + sum boundary = 0 and its DAE index (0 until computed)."""

    name: str
    outputs: tuple[tuple[str, float], ...]
    boundary: tuple[tuple[str, float], ...]
    meaning: str
    index: int = 0


@dataclass(frozen=True)
class Link:
    """An ordinary (or boundary) input: ``subsystem.port <- sum gain * source``."""

    subsystem: str
    port: str
    terms: tuple[tuple[str, float], ...]
    meaning: str

    @property
    def target(self) -> str:
        return f"{self.subsystem}.{self.port}"


@dataclass(frozen=True)
class Compiled:
    """What one junction compiles into."""

    junction: str
    kind: str
    case: Case
    providers: tuple[str, ...]
    boundary: tuple[Variable, ...] = ()
    rows: tuple[Row, ...] = ()
    links: tuple[Link, ...] = ()
    notes: tuple[str, ...] = field(default=())


def row_index(row: Row, orders: Mapping[str, int], driven: Iterable[str]) -> int | None:
    """Index of a row: 1 with explicit boundary terms, else 1 + the least q over outputs of driven
    subsystems (docs/algorithm.md §2); None when the row depends on no boundary variable."""
    if any(c != 0 for _, c in row.boundary):
        return 1
    drv = set(driven)
    qs = [orders[ref] for ref, c in row.outputs if c != 0 and ref.partition(".")[0] in drv]
    return 1 + min(qs) if qs else None


def format_terms(terms: Sequence[tuple[str, float]]) -> str:
    """``a - b + 2 c`` for [("a", 1), ("b", -1), ("c", 2)]."""
    out = ""
    for i, (name, c) in enumerate(terms):
        mag = abs(c)
        coef = "" if mag == 1 else f"{mag:g} "
        if i == 0:
            out += ("-" if c < 0 else "") + coef + name
        else:
            out += (" - " if c < 0 else " + ") + coef + name
    return out or "0"


def _bond_where(j: Junction, b: Bond) -> str:
    return f"junction.{j.name}.bond.{b.subsystem}"


def _classify(j: Junction, problems: list[str]) -> tuple[list[Bond], list[Bond]] | None:
    """Split the bonds into providers (they output the common variable) and receivers; check each bond."""
    common, summed, integral = j.words
    providers, receivers = [], []
    ok = True
    for b in j.bonds:
        where = _bond_where(j, b)
        c, s = b.common, b.summed
        if b.integral is not None and not b.integral.is_output:
            problems.append(f"{where}: {integral} port {b.integral.name!r} is an input of {b.subsystem}; the "
                            f"{integral} of a bond is compared, never fed: name an output, or drop it")
            ok = False
        if c is None and s is None and b.integral is None:
            problems.append(f"{where}: names no port; give its {common} and/or {summed} port")
            ok = False
        elif c is not None and s is not None and c.is_output and s.is_output:
            problems.append(f"{where}: {b.subsystem} outputs both the {common} ({c.name}) and the {summed} "
                            f"({s.name}); at a junction an element decides one of them and receives the "
                            f"other: make one of them an input of {b.subsystem}")
            ok = False
        elif c is not None and s is not None and not c.is_output and not s.is_output:
            problems.append(f"{where}: {b.subsystem} decides neither the {common} ({c.name}) nor the "
                            f"{summed} ({s.name}), both are inputs, so the junction leaves them undetermined: "
                            f"{b.subsystem} must output one of them")
            ok = False
        elif c is not None and s is None and not c.is_output:
            problems.append(f"{where}: {b.subsystem} takes the {common} ({c.name}) as input, so it decides "
                            f"its {summed}, but no {summed} port is named and the junction's "
                            f"{summed}s cannot sum to zero without it: add {summed} = \"<output of "
                            f"{b.subsystem}>\"")
            ok = False
        elif c is None and s is not None and not s.is_output and b.integral is None:
            problems.append(f"{where}: {b.subsystem} takes the {summed} ({s.name}) as input, so it must decide "
                            f"the {common}, but no {common} port is named: add {common} = \"<output of "
                            f"{b.subsystem}>\"")
            ok = False
        elif (c is not None and c.is_output) or (c is None and b.integral is not None):
            providers.append(b)
        elif b.integral is not None:
            problems.append(f"{where}: {b.subsystem} receives the {common}, so its {integral} "
                            f"({b.integral.name}) has nothing to be compared with; only elements that output "
                            f"the {common} may name it: drop it")
            ok = False
        else:
            receivers.append(b)
    return (providers, receivers) if ok else None


def _compile_one(j: Junction, problems: list[str], taken_b: set[str], taken_c: set[str]) -> Compiled | None:
    common, summed, integral = j.words
    split = _classify(j, problems)
    if split is None:
        return None
    providers, receivers = split
    n_before = len(problems)

    def name(base: str, taken: set[str], table: str) -> str:
        if base in taken:
            problems.append(f"junction.{j.name}: would introduce the {table} {base!r}, a name already in use; "
                            f"rename the junction or the [[{table}]]")
        taken.add(base)
        return base

    def unused_initial(b: Bond, why: str) -> None:
        if b.initial is not None:
            problems.append(f"{_bond_where(j, b)}.initial: {why}; remove 'initial'")

    feeds_common = [b for b in receivers if b.common is not None]
    sums = [(b.ref(b.summed), float(b.sign)) for b in receivers if b.summed is not None]

    # -- no conflict: one element decides the common variable ------------------------------------------
    if len(providers) == 1:
        (P,) = providers
        for b in receivers:
            unused_initial(b, f"{b.subsystem} does not take the {summed} as input")
        unused_initial(P, f"with one {common} provider nothing at this junction is a boundary variable")
        if j.initial is not None:
            problems.append(f"junction.{j.name}.initial: {P.subsystem} decides the {common}, so it is no "
                            "boundary variable; remove 'initial'")
        if j.eliminate:
            problems.append(f"junction.{j.name}.eliminate: there is no conflict to reduce here; remove it")
        links = []
        if feeds_common:
            if P.common is None:
                problems.append(f"{_bond_where(j, P)}: {', '.join(b.subsystem for b in feeds_common)} take the "
                                f"{common} as input, so {P.subsystem} must name its {common} output")
            else:
                links += [Link(b.subsystem, b.common.name, ((P.ref(P.common), 1.0),),  # type: ignore[union-attr]
                               f"the {common} decided by {P.subsystem}") for b in feeds_common]
        if P.summed is not None:
            if P.summed.is_output:  # (classified as provider through its integral only)
                problems.append(f"{_bond_where(j, P)}: outputs the {summed} and names no {common} input")
            else:
                terms = tuple((ref, -sign / P.sign) for ref, sign in sums)
                links.append(Link(P.subsystem, P.summed.name, terms,
                                  f"the {summed} the others leave: {format_terms(terms) if terms else '0'}"))
        if len(problems) > n_before:
            return None
        return Compiled(j.name, j.kind, "no conflict", (P.subsystem,), links=tuple(links))

    # -- scalar conflict: nobody decides the common variable --------------------------------------------
    if not providers:
        for b in receivers:
            unused_initial(b, f"{b.subsystem} does not take the {summed} as input")
        if j.eliminate:
            problems.append(f"junction.{j.name}.eliminate: needs two or more {common} providers; remove it")
        if not feeds_common:
            problems.append(
                f"junction.{j.name}: no bond outputs the {common} and none takes it as input, so the {common} is "
                f"undetermined and no value of it can make the {summed}s sum to zero: connect an element that "
                f"takes the {common} as input (its {summed} then responds to it) or one that outputs it")
            return None
        if len(problems) > n_before:
            return None
        z = name(j.name, taken_b, "boundary")
        feeds = tuple(b.ref(b.common) for b in feeds_common)  # type: ignore[arg-type]
        var = Variable(z, 0.0 if j.initial is None else j.initial, f"the common {common}", feeds)
        row = Row(name(f"{j.name}_sum", taken_c, "constraint"), tuple(sums), (),
                  f"{summed}s sum to zero: {format_terms(sums)} = 0")
        fed = tuple(Link(b.subsystem, b.common.name, ((z, 1.0),), f"the common {common}")  # type: ignore[union-attr]
                    for b in feeds_common)
        return Compiled(j.name, j.kind, "scalar conflict", (), (var,), (row,), fed)

    # -- vector conflict: p >= 2 elements decide the common variable ------------------------------------
    if j.initial is not None:
        problems.append(f"junction.{j.name}.initial: the {common} is decided by "
                        f"{', '.join(b.subsystem for b in providers)}, not a boundary variable; give each "
                        f"provider's {summed} 'initial' in its bond instead")
    for b in receivers:
        unused_initial(b, f"{b.subsystem} does not take the {summed} as input")
    stiff = [b for b in providers if b.summed is None]
    for b in providers:
        if b.summed is not None and b.summed.is_output:
            problems.append(f"{_bond_where(j, b)}: decides the {common} (through its {integral}) and outputs "
                            f"the {summed} too; it must take the {summed} as input")
    if len(stiff) > 1:
        problems.append(
            f"junction.{j.name}: {' and '.join(b.subsystem for b in stiff)} both decide the {common} and take no "
            f"{summed} as input, so nothing can make them agree (the junction is over-determined): give all but "
            f"one of them a {summed} input, or join them through an element that takes the {common} as input")
        return None
    if stiff and j.eliminate:
        problems.append(f"junction.{j.name}.eliminate: {stiff[0].subsystem} takes no {summed}, so there is no "
                        f"Kirchhoff row to eliminate; remove it")
    with_integral = [b for b in providers if b.integral is not None]
    use_integral = len(with_integral) == len(providers)
    if with_integral and not use_integral:
        lacking = [b.subsystem for b in providers if b.integral is None]
        problems.append(f"junction.{j.name}: {', '.join(b.subsystem for b in with_integral)} name their "
                        f"{integral} but {', '.join(lacking)} do not; the rows compare one quantity, so give "
                        f"{integral} for every {common} provider or for none")
    if not use_integral:
        for b in providers:
            if b.common is None:
                problems.append(f"{_bond_where(j, b)}: decides the {common} through its {integral} only; "
                                f"name its {common} output")
    # the reference e_1: the ideal source if any, else the first provider that outputs the common variable
    ref = stiff[0] if stiff else next((b for b in providers if b.common is not None), providers[0])
    others = [b for b in providers if b is not ref]
    if feeds_common and ref.common is None:
        problems.append(f"{_bond_where(j, ref)}: {', '.join(b.subsystem for b in feeds_common)} take the "
                        f"{common} as input and receive {ref.subsystem}'s: name its {common} output")
    if len(problems) > n_before:
        return None

    def compared(b: Bond) -> str:
        return b.ref(b.integral if use_integral else b.common)  # type: ignore[arg-type]

    free = [b for b in providers if b.summed is not None]  # providers with a z of their own
    eliminated = free[-1] if j.eliminate and not stiff else None
    if eliminated is not None:
        unused_initial(eliminated, f"{eliminated.subsystem}'s {summed} follows from the others "
                                   "(eliminate = true)")
        if len(problems) > n_before:
            return None
    dup = {b.subsystem for b in free if sum(c.subsystem == b.subsystem for c in free) > 1}
    zname: dict[int, str] = {}
    variables = []
    for b in free:
        if b is eliminated:
            continue
        assert b.summed is not None
        base = f"{j.name}_{b.subsystem}" + (f"_{b.summed.name}" if b.subsystem in dup else "")
        zname[id(b)] = name(base, taken_b, "boundary")
        variables.append(Variable(zname[id(b)], 0.0 if b.initial is None else b.initial,
                                  f"the {summed} at {b.ref(b.summed)}" + ("" if b.sign == 1 else ", counted out of "
                                                                          f"{b.subsystem}"),
                                  (b.ref(b.summed),)))
    rows = []
    what = integral if use_integral else common
    for b in others:
        rows.append(Row(name(f"{j.name}_eq_{b.subsystem}" + (f"_{b.common.name if b.common else ''}"
                                                             if b.subsystem in dup else ""), taken_c,
                              "constraint"),
                        ((compared(ref), 1.0), (compared(b), -1.0)), (),
                        f"equal {what}s: {compared(ref)} - {compared(b)} = 0"))
    links = [Link(b.subsystem, b.summed.name, ((zname[id(b)], 1.0),),  # type: ignore[union-attr]
                  f"boundary variable {zname[id(b)]}") for b in free if b is not eliminated]
    links += [Link(b.subsystem, b.common.name, ((ref.ref(ref.common), 1.0),),  # type: ignore[union-attr,arg-type]
                   f"the {common} of {ref.subsystem}") for b in feeds_common]
    if not stiff:
        kirchhoff = tuple((zname[id(b)], float(b.sign)) for b in free if b is not eliminated)
        if eliminated is None:
            rows.append(Row(name(f"{j.name}_sum", taken_c, "constraint"), tuple(sums), kirchhoff,
                            f"{summed}s sum to zero: {format_terms(list(kirchhoff) + sums)} = 0"))
        else:
            assert eliminated.summed is not None
            terms = tuple((n, -c / eliminated.sign) for n, c in (*kirchhoff, *sums))
            links.append(Link(eliminated.subsystem, eliminated.summed.name, terms,
                              f"{summed}s sum to zero, solved for {eliminated.subsystem}'s: {format_terms(terms)}"))
    notes: tuple[str, ...] = ()
    if stiff:
        notes = (f"{ref.subsystem} takes no {summed} and absorbs the imbalance: no Kirchhoff row",)
    return Compiled(j.name, j.kind, "vector conflict", tuple(b.subsystem for b in providers),
                    tuple(variables), tuple(rows), tuple(links), notes)


def compile_junctions(
    junctions: Sequence[Junction],
    orders: Mapping[str, int],
    driven: Iterable[str] = (),
    boundary_names: Iterable[str] = (),
    constraint_names: Iterable[str] = (),
) -> list[Compiled]:
    """Compile every junction, then give each row its index and check the derivatives it needs.

    Parameters
    ----------
    junctions
        As declared, with each port's causality and order taken from the subsystems' descriptions.
    orders
        Relative order q of every output, by ``SUBSYSTEM.PORT``.
    driven
        Subsystems whose inputs are fed by a hand-written boundary variable; those the junctions feed
        with a boundary variable are added.
    boundary_names, constraint_names
        Names already in use (hand-written ``[[boundary]]`` and ``[[constraint]]``).

    Raises
    ------
    ConfigError
        Listing every problem: an undetermined or over-determined junction, an output whose subsystem
        exposes fewer derivatives than the index of its row needs, a name clash.
    """
    problems: list[str] = []
    taken_b, taken_c = set(boundary_names), set(constraint_names)
    compiled = [c for j in junctions if (c := _compile_one(j, problems, taken_b, taken_c)) is not None]
    if problems:
        raise ConfigError(problems)
    bnames = set(boundary_names) | {v.name for c in compiled for v in c.boundary}
    drv = set(driven) | {link.subsystem for c in compiled for link in c.links
                         if any(src in bnames for src, _ in link.terms)}
    by_name = {j.name: j for j in junctions}
    out = []
    for c in compiled:
        j = by_name[c.junction]
        rows = []
        for row in c.rows:
            r = row_index(row, orders, drv)
            if r is None:
                problems.append(f"junction.{j.name}: constraint {row.name} depends on no boundary variable; "
                                "give one of its elements an input fed by the junction")
                continue
            for ref, _ in row.outputs:
                q = orders[ref]
                if q < r - 1:
                    sub, _, port = ref.partition(".")
                    lowest = min(orders[o] for o, _ in row.outputs if o.partition(".")[0] in drv)
                    problems.append(
                        f"junction.{j.name}.bond.{sub}: constraint {row.name} has index {r} (1 + the least "
                        f"relative order, {lowest}, of its outputs that respond to a boundary variable), so "
                        f"it needs {ref} and its derivatives up to order {r - 1}; {sub} exposes {port} with "
                        f"relative order {q} (derivatives up to order {q}): make {sub} expose {port}'s "
                        f"derivatives up to order {r - 1} (declare a relative order of at least {r - 1}), or "
                        f"join an element whose {j.words[1]} responds to the {j.words[0]} in fewer "
                        "derivatives")
            rows.append(replace(row, index=r))
        out.append(replace(c, rows=tuple(rows)))
    if problems:
        raise ConfigError(problems)
    return out
