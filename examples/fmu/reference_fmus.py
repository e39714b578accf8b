"""Try the Modelica Association's Reference FMUs as a user would: ``python examples/fmu/reference_fmus.py
--fmi2 DIR --fmi3 DIR [--out DIR]``.

The Reference FMUs (github.com/modelica/Reference-FMUs) are built with their own CMake outside this
repository (``cmake -DFMI_VERSION=2`` or ``3``); DIR holds the ``.fmu`` files of one build. This script:

1. prints ``cosim fmu``'s verdict on each (its first line, and why it would be refused);
2. runs one system over Zenoh (``cosim run``, each FMU its own ``cosim serve`` process) beside the paper's A
   and B: VanDerPol (FMI 3.0, RK4), BouncingBall (FMI 2.0, located events), Dahlquist (CVode), VanDerPol
   (FMI 2.0, ``orders = { x0 = 2 }``), Stair (time events), Resource and Feedthrough (typed inputs fed by
   ordinary links), and compares what it recorded with FMPy's own simulation of each FMU;
3. steps the Co-Simulation interfaces of VanDerPol and BouncingBall alone and compares them with FMPy's.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]

SYSTEM = """
title = "the paper's Fig. 6 (a) with Reference FMUs beside it"
[run]
dt = 0.1
t_end = 5.0
[coordinator]
lambda = 0.5
[[subsystem]]
name = "A"
source = "{root}/services/paper_a.py:SubsystemA"
inputs = {{ u = "z" }}
[[subsystem]]
name = "B"
source = "{root}/services/paper_b.py:SubsystemB"
parameters = {{ x0 = [-1.0, -1.0, -1.0] }}
inputs = {{ u = "z" }}
[[subsystem]]
name = "VanDerPol"
source = "VanDerPol3.fmu"
parameters = {{ integrator = "rk4", substeps = 10 }}
[[subsystem]]
name = "Ball"
source = "BouncingBall.fmu"
parameters = {{ integrator = "rk4", substeps = 10, events = "located" }}
[[subsystem]]
name = "Dahlquist"
source = "Dahlquist.fmu"
parameters = {{ integrator = "cvode", rtol = 1e-10 }}
[[subsystem]]
name = "VdP2"
source = "VanDerPol.fmu"
parameters = {{ integrator = "rk4", substeps = 10, orders = {{ x0 = 2 }} }}
[[subsystem]]
name = "Stair"
source = "Stair.fmu"
parameters = {{ events = "located" }}
[[subsystem]]
name = "Resource"
source = "Resource3.fmu"
[[subsystem]]
name = "Feedthrough"
source = "Feedthrough.fmu"
inputs.Float64_continuous_input = "VanDerPol.x0"
inputs.Float64_discrete_input = "Ball.h"
inputs.Int32_input = "VanDerPol.x1"
inputs.Boolean_input = "VanDerPol.x1"
inputs.Enumeration_input = {{ from = "Ball.v", gain = 0.0, offset = 2.0 }}
[[boundary]]
name = "z"
initial = 1.0
[[constraint]]
name = "g"
outputs = {{ "A.y" = 1.0, "B.y" = 1.0 }}
"""


def verdicts(folders: dict[str, Path]) -> None:
    print("## cosim fmu")
    for version, folder in folders.items():
        for fmu in sorted(folder.glob("*.fmu")):
            done = subprocess.run([sys.executable, "-m", "cosim_bus.cli", "fmu", str(fmu)], capture_output=True,
                                  text=True)
            first = done.stdout.splitlines()[0] if done.stdout else ""
            refused = [line for line in done.stderr.splitlines() if "would refuse" in line]
            print(f"- {version} {fmu.name}: exit {done.returncode}; {first}" + "".join(f"\n    {r}" for r in refused))


def fmpy_output(path: Path, name: str, t: np.ndarray, kind: str = "ModelExchange") -> np.ndarray:
    import fmpy

    r = fmpy.simulate_fmu(str(path), stop_time=float(t[-1]), output_interval=0.1, relative_tolerance=1e-10,
                          output=[name], fmi_type=kind)
    return np.interp(t, r["time"], r[name])


def coupled(folders: dict[str, Path], out: Path) -> None:
    from cosim_bus.runtime.results import read_results

    out.mkdir(parents=True, exist_ok=True)
    two, three = folders["fmi2"], folders["fmi3"]
    files = {"VanDerPol3.fmu": three / "VanDerPol.fmu", "Resource3.fmu": three / "Resource.fmu",
             **{n: two / n for n in ("BouncingBall.fmu", "Dahlquist.fmu", "VanDerPol.fmu", "Stair.fmu",
                                     "Feedthrough.fmu")}}
    for name, source in files.items():
        shutil.copyfile(source, out / name)
    (out / "system.toml").write_text(SYSTEM.format(root=ROOT))
    done = subprocess.run([sys.executable, "-m", "cosim_bus.cli", "run", str(out / "system.toml"), "--out",
                           str(out / "run"), "--no-plots"], capture_output=True, text=True)
    print("\n## one run over Zenoh: cosim run " + str(out / "system.toml"))
    print("\n".join(done.stdout.splitlines()[-3:]))
    if done.returncode != 0:
        print(done.stderr)
        return
    names, rows = read_results(out / "run" / "results.csv")
    col = dict(zip(names, np.array(rows).T))
    t = col["t"]
    print("| what | measured |\n|---|---|")
    vdp = np.max(np.abs(col["VanDerPol.x0"] - fmpy_output(files["VanDerPol3.fmu"], "x0", t)))
    ball = np.max(np.abs(col["Ball.h"] - fmpy_output(files["BouncingBall.fmu"], "h", t)))
    print(f"| VanDerPol 3.0 x0 against FMPy's CVode | {vdp:.2g} |")
    print(f"| BouncingBall 2.0 h (located events) against FMPy's CVode | {ball:.2g} |")
    print(f"| Dahlquist x (cvode) against exp(-t) | {np.max(np.abs(col['Dahlquist.x'] - np.exp(-t))):.2g} |")
    print(f"| VanDerPol 2.0 (orders x0 = 2) against 3.0 | {np.max(np.abs(col['VdP2.x0'] - col['VanDerPol.x0'])):.2g} |")
    print(f"| Stair counter at t = 0, 1, ..., 5 | {col['Stair.counter'][::10].tolist()} |")
    print(f"| Resource y | {sorted(set(col['Resource.y'].tolist()))} |")
    passed = np.max(np.abs(col["Feedthrough.Float64_continuous_output"][1:] - col["VanDerPol.x0"][:-1]))
    print(f"| Feedthrough continuous output against its input of the step before | {passed:.2g} |")


def co_simulation(folders: dict[str, Path]) -> None:
    from cosim_bus import Inputs
    from cosim_bus.fmi import CoSimulationFMU

    print("\n## Co-Simulation interfaces stepped alone, against FMPy's Co-Simulation run")
    t = np.arange(1, 31) * 0.1
    for version, folder in folders.items():
        for model, output in (("VanDerPol", "x0"), ("BouncingBall", "h")):
            path = folder / f"{model}.fmu"
            sub = CoSimulationFMU(fmu=str(path))
            got = []
            for k in range(30):
                sub.step(0.1 * k, 0.1, Inputs({}))
                got.append(sub.top({})[output])
            diff = np.max(np.abs(np.array(got) - fmpy_output(path, output, t, "CoSimulation")))
            print(f"- {version} {model}.{output}: {diff:.2g}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fmi2", type=Path, required=True, help="folder of the FMI 2.0 Reference FMUs")
    ap.add_argument("--fmi3", type=Path, required=True, help="folder of the FMI 3.0 Reference FMUs")
    ap.add_argument("--out", type=Path, default=Path("runs/reference-fmus"), help="where the coupled run goes")
    args = ap.parse_args()
    folders = {"fmi2": args.fmi2, "fmi3": args.fmi3}
    verdicts(folders)
    coupled(folders, args.out)
    co_simulation(folders)


if __name__ == "__main__":
    main()
