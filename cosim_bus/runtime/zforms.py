"""The z-query forms: how the fast loop of a step gets y^(q) at its trial z (docs/algorithm.md §4).

Each form is one class behind one interface, as the coupling forms of :mod:`cosim_bus.runtime.coupling` are
(and scipy's ``OdeSolver`` subclasses implement only their step):

* :class:`ExactForm` (``zquery = "exact"``): one round trip of z-queries per fast iteration; subsystems fed
  by z alone evaluate the loop's first point in their step reply already;
* :class:`WindowForm` (``zquery = "window"``): subsystems that can answer y^(q) as a series over the window
  the iterations can reach send it with their step reply; the loop evaluates it locally, and asks exactly
  (with a new window) where a trial z falls outside;
* :class:`ScalarWindowForm`: the window form for one boundary variable with every queried subsystem
  windowed, its fast loop on Python floats.

A form answers two things for the stepper (:class:`~cosim_bus.runtime.stepper.Stepper`, which owns the state):
:meth:`ZQueryForm.point_b`, the fast iterations after the step replies came (z_(k+1) and the remnant),
and :meth:`ZQueryForm.values_at`, y^(q) (and its Jacobian) at one trial z. Adding a form is a class here
and its name in :func:`make_form` and the configuration.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from ..errors import DivergenceError
from ..numerics import ConstraintMaps, multirate_update, multirate_update_scalar
from .plan import SubsystemPlan
from .zquery import Windows

FloatArray = NDArray[np.float64]

__all__ = ["ZQueryForm", "ExactForm", "WindowForm", "ScalarWindowForm", "make_form", "StepLoop", "SentPass"]


class SentPass(Protocol):
    """What a form reads of a pass's step requests as sent."""

    h: FloatArray  # the finite-difference steps at the fast loop's start
    w: FloatArray  # the window half-widths there
    yc: FloatArray  # the outputs the windows of linked subsystems are centered on
    wy: FloatArray  # the windows' half-widths along them


class StepLoop(Protocol):
    """What a form uses of the stepper (:class:`~cosim_bus.runtime.stepper.Stepper`), which owns the state: the
    state it reads and writes (T and dT/dz at trial points, the windows), and the methods of its interface."""

    queried: list[SubsystemPlan]
    early_names: set[str]
    windowed_names: set[str]
    win: Windows
    maps: ConstraintMaps
    T: FloatArray
    d: FloatArray
    n: int
    eps0: float
    s_limit: float
    last_dTdz: FloatArray | None

    def outputs(self) -> FloatArray: ...

    def query(self, z: FloatArray, jacobian: bool, y: FloatArray, only: list[SubsystemPlan] | None = None,
               rewindow: bool = False) -> FloatArray | None: ...

    def absorb(self, sp: SubsystemPlan, top: list[list[float]], jac: list[list[list[float]]], jacobian: bool,
                h: FloatArray, dTdz: FloatArray | None, step: int) -> None: ...

    def largest_share_of_s(self) -> tuple[str, float]: ...

    def fast_loop(self, k: int, run: Callable[[], Any], dTdz: Callable[[], FloatArray]) -> Any: ...

    def finish(self, k: int, z: FloatArray, res: Any) -> tuple[FloatArray, float]: ...


class ZQueryForm:
    """The interface, and what the forms share: point B on arrays, from what the step replies answered."""

    name = ""

    def __init__(self, loop: StepLoop) -> None:
        self.loop = loop

    # -- what the step replies answered ----------------------------------------------------------------
    def not_answered(self, k: int, z: FloatArray, sent: SentPass, replies: dict[str, Any]) -> list[SubsystemPlan]:
        """The queried subsystems whose y^(q) at the loop's start the step replies did not give."""
        early = self.loop.early_names
        return [sp for sp in self.loop.queried if sp.name not in early]

    def from_window(self, sp: SubsystemPlan, z: FloatArray, dTdz: FloatArray, y: FloatArray) -> bool:
        """y^(q) of ``sp`` at z from its window, written into T and dT/dz; False if it has none there."""
        return False

    # -- the trial points of the fast loop -------------------------------------------------------------
    def values_at(self, z: FloatArray, jacobian: bool, y: FloatArray) -> FloatArray | None:
        """T (and dT/dz) at z: one exact round trip to every queried subsystem."""
        loop = self.loop
        dTdz = np.zeros((len(loop.T), len(z))) if jacobian else None
        got = loop.query(z, jacobian, y, list(loop.queried), rewindow=True)
        if dTdz is not None and got is not None:
            for sp in loop.queried:
                dTdz[sp.out_slice] = got[sp.out_slice]
        return dTdz

    # -- point B ---------------------------------------------------------------------------------------
    def point_b(self, k: int, z: FloatArray, sent: SentPass, replies: dict[str, Any]) -> tuple[FloatArray, float]:
        """The fast iterations of step k from the pass's start ``z``, the step replies in hand."""
        later = self.not_answered(k, z, sent, replies)
        return self.array_loop(k, z, sent, replies, later, self.loop.outputs())

    def array_loop(self, k: int, z: FloatArray, sent: SentPass, replies: dict[str, Any], later: list[SubsystemPlan],
                   y_links: FloatArray) -> tuple[FloatArray, float]:
        """s and J at (x_(k+1), z) from the step replies (and windows, and exact queries for ``later``), then
        the n fast iterations on arrays."""
        loop = self.loop
        early = loop.early_names
        dTdz = np.zeros((len(loop.T), len(z)))
        late_names = {sp.name for sp in later}
        for sp in loop.queried:
            if sp.name in early:
                rep = replies[sp.name]
                loop.absorb(sp, rep.top, rep.jacobian, True, sent.h, dTdz, k)
            elif sp.name not in late_names and not self.from_window(sp, z, dTdz, y_links):
                late_names.add(sp.name)  # the linked outputs came out beyond the window's reach along them
                later.append(sp)
        if later:
            if loop.windowed_names:
                loop.win.fallbacks += 1
            late = loop.query(z, True, y_links, later, rewindow=True)
            assert late is not None
            for sp in later:
                dTdz[sp.out_slice] = late[sp.out_slice]
        maps = loop.maps
        s_free = maps.s_free(loop.d)
        St, Sz = maps.St, maps.Sz
        s = s_free + St @ loop.T + Sz @ z
        if not np.all(np.isfinite(s)) or float(np.max(np.abs(s))) > loop.s_limit:
            who, share = loop.largest_share_of_s()
            raise DivergenceError(f"|s| = {float(np.max(np.abs(s))):.3g} at z_k exceeds the bound "
                                  f"{loop.s_limit:g}; the largest share comes from subsystem {who} "
                                  f"({share:.3g})", step=k, subsystem=who)
        J = maps.jacobian(dTdz)
        loop.last_dTdz = dTdz

        def oracle(zeta: FloatArray, jacobian: bool) -> tuple[FloatArray, FloatArray | None]:
            d = self.values_at(zeta, jacobian, y_links)
            if d is not None:
                loop.last_dTdz = d
            return s_free + St @ loop.T + Sz @ zeta, (maps.jacobian(d) if d is not None else None)

        res = loop.fast_loop(k, lambda: multirate_update(z, s, J, oracle, loop.n, loop.eps0, loop.s_limit),
                              lambda: loop.last_dTdz if loop.last_dTdz is not None else dTdz)
        return loop.finish(k, z, res)


class ExactForm(ZQueryForm):
    """``zquery = "exact"``: every trial z is one round trip of z-queries."""

    name = "exact"


class WindowForm(ZQueryForm):
    """``zquery = "window"``: y^(q) over the reachable window of z, sent with the step replies."""

    name = "window"

    def not_answered(self, k: int, z: FloatArray, sent: SentPass, replies: dict[str, Any]) -> list[SubsystemPlan]:
        loop = self.loop
        early, windowed, win = loop.early_names, loop.windowed_names, loop.win
        # those not answered at z_k by the step reply (no window, or one that did not fit) are queried exactly
        return [sp for sp in loop.queried if sp.name not in early and not (
            sp.name in windowed and win.take(sp, replies[sp.name].window, z, sent.w, k, sent.yc, sent.wy))]

    def from_window(self, sp: SubsystemPlan, z: FloatArray, dTdz: FloatArray, y: FloatArray) -> bool:
        return self.loop.win.evaluate(sp, z, self.loop.T, dTdz, y)

    def values_at(self, z: FloatArray, jacobian: bool, y: FloatArray) -> FloatArray | None:
        """T (and dT/dz) at z: from windows where z lies inside them, one exact round trip for the rest."""
        loop = self.loop
        dTdz = np.zeros((len(loop.T), len(z))) if jacobian else None
        exact = [sp for sp in loop.queried if not loop.win.evaluate(sp, z, loop.T, dTdz, y)]
        if exact:
            if loop.win.windows:
                loop.win.fallbacks += 1
            got = loop.query(z, jacobian, y, exact, rewindow=True)
            if dTdz is not None and got is not None:
                for sp in exact:
                    dTdz[sp.out_slice] = got[sp.out_slice]
        return dTdz


class ScalarWindowForm(WindowForm):
    """The window form for one boundary variable with every queried subsystem windowed: the fast loop on
    Python floats while z stays inside the windows (the array loop for a step whose windows did not fit)."""

    name = "window (scalar)"

    def point_b(self, k: int, z: FloatArray, sent: SentPass, replies: dict[str, Any]) -> tuple[FloatArray, float]:
        later = self.not_answered(k, z, sent, replies)
        y_links = self.loop.outputs()
        if later:
            return self.array_loop(k, z, sent, replies, later, y_links)
        return self.scalar_loop(k, z, y_links)

    def scalar_loop(self, k: int, z: FloatArray, y_links: FloatArray) -> tuple[FloatArray, float]:
        """Point B for one boundary variable with every window in hand: the fast loop on floats."""
        loop = self.loop
        s_free = float(loop.maps.s_free(loop.d)[0])
        z0 = float(z[0])
        win = loop.win
        at_zk = win.scalar_s(z0, s_free)
        assert at_zk is not None  # z_k is the center of every window just taken
        s, J = at_zk
        win.scalar_grad = win.scalar_last
        if not math.isfinite(s) or abs(s) > loop.s_limit:
            win.commit_scalar(loop.T)
            who, share = loop.largest_share_of_s()
            raise DivergenceError(f"|s| = {abs(s):.3g} at z_k exceeds the bound {loop.s_limit:g}; the largest "
                                  f"share comes from subsystem {who} ({share:.3g})", step=k, subsystem=who)
        free = np.array([s_free])
        St, Sz = loop.maps.St, loop.maps.Sz

        def oracle(zeta: float, jacobian: bool) -> tuple[float, float | None]:
            got = win.scalar_s(zeta, s_free)
            if got is not None:
                if jacobian:
                    win.scalar_grad = win.scalar_last
                return got
            # outside a window: one exact round trip (with new windows), as the array form does; it sets T
            win.scalar_last = []
            zv = np.array([zeta])
            d = self.values_at(zv, jacobian, y_links)
            if d is not None:
                win.scalar_grad = [(sp.out_slice, [], d[sp.out_slice, 0].tolist()) for sp in loop.queried]
            value = float((free + St @ loop.T + Sz @ zv)[0])
            return value, (float(loop.maps.jacobian(d)[0, 0]) if d is not None else None)

        def run() -> Any:
            try:
                return multirate_update_scalar(z0, s, J, oracle, loop.n, loop.eps0, loop.s_limit)
            finally:
                win.commit_scalar(loop.T)  # T at the last trial z, also for the messages of a failure

        return loop.finish(k, z, loop.fast_loop(k, run, lambda: win.scalar_dTdz(len(loop.T))))


def make_form(loop: StepLoop) -> ZQueryForm:
    """The form of a run, from its windows (``zquery = "exact"`` gives none)."""
    if loop.win.scalar:
        return ScalarWindowForm(loop)
    if loop.win.names:
        return WindowForm(loop)
    return ExactForm(loop)
