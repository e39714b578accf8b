"""FMUs as subsystems, for suppliers who ship their parts as FMUs (FMI 2.0 and 3.0, through FMPy).

In a system file::

    [[subsystem]]
    name = "A"
    source = "parts/evaporator.fmu"          # relative to the system file
    parameters = { integrator = "rk4", start = { x1 = 1.0 } }

or on the supplier's machine ``cosim serve parts/evaporator.fmu --name A`` (the parameters come with the
run). ``source = "cosim_bus.fmi:FMU"`` with a parameter ``fmu = "path"`` is the same, the path then being
the service's to resolve. The FMU stays in the supplier's process: the coordinator sees its outputs and
their derivatives only.

The package is laid out along the seam between what is the FMU's standard and what is ours:

* :mod:`~cosim_bus.fmi.model`: the model description (read and validated by FMPy) and what the subsystem
  contract makes of it: the ports that take part, and each output's chain y, y', ..., y^(q);
* :mod:`~cosim_bus.fmi.instance`: the calls made on a running FMU, whatever its version, with the FMU's own
  log lines; :mod:`~cosim_bus.fmi.fmi2` and :mod:`~cosim_bus.fmi.fmi3` make them on FMPy's wrappers;
* :mod:`~cosim_bus.fmi.model_exchange`: a Model Exchange FMU as a subsystem (cosim-bus integrates it);
* :mod:`~cosim_bus.fmi.cosimulation`: a Co-Simulation FMU as a subsystem (it integrates itself);
* :mod:`~cosim_bus.fmi.report`: ``cosim fmu``'s report.

FMPy is an optional dependency: ``pip install 'cosim-bus[fmi]'``.
"""

from __future__ import annotations

from pathlib import Path

from ..subsystem import Subsystem
from .archive import binary_name, check_fmu, platform_folder
from .cosimulation import CoSimulationFMU, bound_class
from .model import ModelDescription, Variable, read_model_description
from .model_exchange import FMU
from .report import inspect_fmu

__all__ = ["FMU", "CoSimulationFMU", "fmu_class", "check_fmu", "inspect_fmu", "ModelDescription", "Variable",
           "read_model_description", "platform_folder", "needs_fmpy"]


def needs_fmpy() -> str | None:
    """Why FMUs cannot be loaded here (None: they can)."""
    try:
        import fmpy  # noqa: F401
    except ImportError:
        return "FMUs need FMPy, which is not installed: pip install 'cosim-bus[fmi]' (or pip install fmpy)"
    return None


def fmu_class(path: Path, md: ModelDescription, names: list[str] | None = None) -> type[Subsystem]:
    """The subsystem class of one FMU file (what ``source = "part.fmu"`` names), of model description ``md``
    (from :func:`check_fmu`): Model Exchange when the FMU has it for this platform (cosim-bus integrates it),
    else Co-Simulation; the path is fixed, the system file passes the other parameters. When a Model Exchange
    FMU provides directional derivatives, the class offers d y^(q) / d u from them (``top_jacobian``)."""
    if names is None:
        names = check_fmu(path)[1]
    if md.model_exchange is not None and binary_name(md, "ModelExchange") in names:
        from collections.abc import Mapping

        directional = md.directional_derivatives and all(
            md.chain(o).top.how != "flow" for o in md.outputs if o.kind == "Real")

        class BoundFMU(FMU):
            def __init__(self, integrator: str = "euler", substeps: int = 1,
                         start: Mapping[str, float | int | bool] | None = None, events: str = "refuse",
                         orders: Mapping[str, int] | None = None, rtol: float = 1e-6,
                         atol: float | None = None) -> None:
                super().__init__(fmu=str(path), integrator=integrator, substeps=substeps, start=start,
                                 events=events, orders=orders, rtol=rtol, atol=atol)

            if directional:
                top_jacobian = FMU._directional_jacobian

        cls: type[Subsystem] = BoundFMU
    else:
        cls = bound_class(path, md)
    cls.__name__ = cls.__qualname__ = f"FMU[{path.name}]"
    cls.__module__ = __name__
    return cls
