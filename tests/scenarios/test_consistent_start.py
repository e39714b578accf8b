"""``initial = "consistent"``: the coordinator solves s(x_0, z_0) = 0 for z0 before step 0, by z-queries at the
initial state (nothing is stepped). From a consistent initial state that is the z that makes the constraints'
highest derivative vanish: the value the examples otherwise compute by hand."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim_bus.config import load_system
from cosim_bus.errors import ConfigError
from cosim_bus.numerics.control import solve_initial
from cosim_bus.runtime.local import memory_coordinator

ROOT = Path(__file__).resolve().parents[2]
COUPLING = ROOT / "examples" / "paper" / "coupling.toml"
MASSES = ROOT / "examples" / "supplier" / "two_masses.toml"


def test_newton_finds_the_root_and_holds_the_components_not_asked_for():
    got = solve_initial(np.array([1.0]), np.array([True]),
                        lambda z, j: (np.array([z[0] ** 3 - 2.0]), np.array([[3 * z[0] ** 2]])))
    assert got.converged and got.z[0] == pytest.approx(2 ** (1 / 3), rel=1e-15)
    A, b = np.array([[2.0, 1.0], [1.0, 3.0]]), np.array([1.0, 2.0])
    held = solve_initial(np.array([0.0, 0.5]), np.array([True, False]), lambda z, j: (A @ z - b, A))
    assert held.converged and held.z[1] == 0.5  # held as given; z[0] fits the two rows in least squares
    assert held.z[0] == pytest.approx(float(np.linalg.lstsq(A[:, :1], b - A[:, 1] * 0.5, rcond=None)[0][0]))


def test_newton_without_a_root_says_it_did_not_settle():
    got = solve_initial(np.array([0.0]), np.array([True]),
                        lambda z, j: (np.array([math.atan(z[0]) + 2.0]), np.array([[math.cos(math.atan(z[0])) ** 2]])))
    assert not got.converged and 1 <= got.iterations <= 50


def test_the_paper_example_starts_from_its_consistent_z0():
    # the file gives the consistent value as computed by hand: yA''(z0) + yB''(z0) = 0 at x(0)
    hand = load_system(COUPLING).config.boundaries[0].initial
    co = memory_coordinator(load_system(COUPLING, ["boundary.z.initial=consistent"]))
    plan = co.handshake()
    assert plan.consistent.tolist() == [True]
    assert plan.z0[0] == pytest.approx(hand, rel=1e-13)


def test_two_masses_on_a_rigid_link_start_at_half_the_spring_force():
    # A: x'' = (-z - k x) / m, B: x'' = z / m; equal accelerations at x = 1, k = 1: z0 = -1/2
    co = memory_coordinator(load_system(MASSES, ["boundary.z.initial=consistent"]))
    assert co.handshake().z0[0] == pytest.approx(-0.5, abs=1e-14)


@pytest.mark.parametrize("transport", ["memory", "zenoh"])
def test_cosim_run_says_the_z0_it_solved_and_starts_there(tmp_path, transport):
    proc = subprocess.run([sys.executable, "-m", "cosim_bus.cli", "run", str(MASSES), "--no-plots", "--transport",
                           transport, "--set", "boundary.z.initial=consistent", "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "  boundary z (consistent z0 = -0.5); constraints link (index 3)" in proc.stdout
    first = (tmp_path / "out" / "results.csv").read_text().splitlines()[1].split(",")
    assert float(first[1]) == pytest.approx(-0.5, abs=1e-14)


SATURATING = '''
import math
from cosim_bus import Description, Subsystem


class Saturating(Subsystem):
    """y' = atan(u) + 2: no input makes it vanish."""

    def __init__(self):
        self.y = 0.0

    def describe(self):
        return Description(inputs=["u"], outputs={"y": 1})

    def step(self, t, dt, u):
        self.y += dt * (math.atan(u["u"]) + 2.0)

    def derivatives(self):
        return {"y": [self.y]}

    def top(self, u):
        return {"y": math.atan(u["u"]) + 2.0}
'''


def test_no_consistent_z0_is_a_configuration_error_naming_the_key(tmp_path):
    (tmp_path / "sat.py").write_text(SATURATING)
    (tmp_path / "sys.toml").write_text('[run]\ndt = 0.1\nt_end = 1.0\n\n[[subsystem]]\nname = "S"\n'
                                       'source = "sat.py:Saturating"\ninputs = { u = "z" }\n\n[[boundary]]\n'
                                       'name = "z"\ninitial = "consistent"\n\n[[constraint]]\nname = "g"\n'
                                       'outputs = { "S.y" = 1.0 }\n')
    with pytest.raises(ConfigError) as info:
        memory_coordinator(load_system(tmp_path / "sys.toml")).handshake()
    (problem,) = info.value.problems
    assert problem.startswith('boundary.z.initial = "consistent": Newton\'s method on s(x_0, z_0) = 0 did not '
                              "settle in ")
    assert problem.endswith("give it a number close to the consistent value")
    proc = subprocess.run([sys.executable, "-m", "cosim_bus.cli", "run", str(tmp_path / "sys.toml"), "--transport",
                           "memory", "--no-plots", "--out", str(tmp_path / "out")], capture_output=True, text=True,
                          timeout=60, cwd=tmp_path)
    assert proc.returncode == 2 and 'boundary.z.initial = "consistent"' in proc.stderr
    assert not (tmp_path / "out" / "results.csv").exists()
