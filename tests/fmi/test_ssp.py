"""SSP archives as the structure of a system (cosim_bus.config.ssp): the tracking system of test_tool_exports.py
written as an .ssp (its FMUs, connections, a linear transformation and bound parameter values) with a small
system file for the boundary variable and the constraint gives the same results as the plain system file."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("fmpy")

from cosim_bus.errors import ConfigError
from cosim_bus.runtime.results import read_results

from ..bus.conftest import cosim
from .test_tool_exports import SYSTEM

ROOT = Path(__file__).resolve().parents[2]

SSD = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
    xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" version="1.0" name="track">
  <ssd:System name="track">
    <ssd:Connectors>
      <ssd:Connector name="force" kind="input"><ssc:Real/></ssd:Connector>
      <ssd:Connector name="position" kind="output"><ssc:Real/></ssd:Connector>
    </ssd:Connectors>
    <ssd:Elements>
      <ssd:Component name="mass" source="resources/oscillator.fmu" type="application/x-fmu-sharedlibrary">
        <ssd:Connectors>
          <ssd:Connector name="F" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="x" kind="output"><ssc:Real/></ssd:Connector>
        </ssd:Connectors>
        <ssd:ParameterBindings>
          <ssd:ParameterBinding>
            <ssd:ParameterValues>
              <ssv:ParameterSet version="1.0" name="initial">
                <ssv:Parameters>
                  <ssv:Parameter name="x"><ssv:Real value="0"/></ssv:Parameter>
                  <ssv:Parameter name="v"><ssv:Real value="3"/></ssv:Parameter>
                </ssv:Parameters>
              </ssv:ParameterSet>
            </ssd:ParameterValues>
          </ssd:ParameterBinding>
        </ssd:ParameterBindings>
      </ssd:Component>
      <ssd:Component name="reference" source="resources/sine_source.fmu" type="application/x-fmu-sharedlibrary">
        <ssd:Connectors><ssd:Connector name="y" kind="output"><ssc:Real/></ssd:Connector></ssd:Connectors>
      </ssd:Component>
      <ssd:Component name="logic" source="resources/ports.fmu" type="application/x-fmu-sharedlibrary">
        <ssd:Connectors>
          <ssd:Connector name="u" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="gain" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="gear" kind="input"><ssc:Integer/></ssd:Connector>
          <ssd:Connector name="enable" kind="input"><ssc:Boolean/></ssd:Connector>
        </ssd:Connectors>
      </ssd:Component>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="mass" startConnector="F" endConnector="force"/>
      <ssd:Connection startElement="mass" startConnector="x" endElement="logic" endConnector="u"/>
      <ssd:Connection startElement="logic" startConnector="gear" endElement="reference" endConnector="y"/>
      <ssd:Connection startElement="reference" startConnector="y" endElement="logic" endConnector="gain">
        <ssc:LinearTransformation factor="0" offset="2"/>
      </ssd:Connection>
      <ssd:Connection startElement="mass" startConnector="x" endElement="logic" endConnector="enable">
        <ssc:LinearTransformation factor="0" offset="1"/>
      </ssd:Connection>
      <ssd:Connection startElement="mass" startConnector="x" endConnector="position"/>
    </ssd:Connections>
  </ssd:System>
</ssd:SystemStructureDescription>
"""

BESIDE = """
ssp = "track.ssp"
[run]
dt = 0.05
t_end = 6.0
[coordinator]
lambda = 0.3
n = 1
eps0 = 10.0
[[subsystem]]
name = "mass"
parameters = { integrator = "rk4", substeps = 4 }
orders = { x = 2 }
[[subsystem]]
name = "reference"
parameters = { integrator = "rk4", substeps = 10, orders = { y = 2 } }
[[subsystem]]
name = "logic"
parameters = { integrator = "rk4", events = "located" }
[[boundary]]
name = "force"
initial = 0.0
unit = "N"
[[constraint]]
name = "track"
outputs = { "mass.x" = 1.0, "reference.y" = -1.0 }
"""


@pytest.fixture(scope="module")
def fmus(tool_fmus) -> dict[str, Path]:
    return {name: tool_fmus[name] for name in ("oscillator", "sine_source", "ports")}


def archive(path: Path, fmus: dict[str, Path], ssd: str = SSD) -> Path:
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("SystemStructure.ssd", ssd)
        for fmu in fmus.values():
            z.write(fmu, f"resources/{fmu.name}")
    return path


def test_an_ssp_with_a_small_system_file_runs_as_the_plain_system_file(fmus, tmp_path):
    archive(tmp_path / "track.ssp", fmus)
    (tmp_path / "beside.toml").write_text(BESIDE)
    for fmu in fmus.values():
        (tmp_path / fmu.name).write_bytes(fmu.read_bytes())
    (tmp_path / "plain.toml").write_text(SYSTEM)
    ssp = cosim("run", str(tmp_path / "beside.toml"), "--out", str(tmp_path / "ssp"), "--no-plots")
    plain = cosim("run", str(tmp_path / "plain.toml"), "--out", str(tmp_path / "plain"), "--no-plots",
                  "--transport", "memory")
    assert ssp.returncode == 0 and plain.returncode == 0, ssp.stdout + ssp.stderr + plain.stderr
    assert "subsystem mass: " in ssp.stdout and "oscillator.fmu; outputs x (q=2)" in ssp.stdout
    names, rows = read_results(tmp_path / "ssp" / "results.csv")
    names_plain, rows_plain = read_results(tmp_path / "plain" / "results.csv")
    assert names == names_plain
    np.testing.assert_allclose(np.array(rows), np.array(rows_plain), rtol=0, atol=1e-12, equal_nan=True)


@pytest.mark.parametrize("change, message", [
    (('endConnector="force"', 'endConnector="push"'),
     'the system connector \'push\' feeds mass.F: declare [[boundary]] name = "push" to own it'),
    (('source="resources/ports.fmu"', 'source="resources/nope.fmu"'),
     "component 'logic': resources/nope.fmu is not in track.ssp"),
    (('name="logic" source', 'name="logic unit" source'), "component 'logic unit' cannot be a subsystem name"),
    (("<ssd:Elements>", "<ssd:Elementz>"), "ssp: track.ssp: Failed to validate SystemStructure.ssd"),
])
def test_what_is_wrong_with_an_ssp_is_said_before_anything_runs(fmus, tmp_path, change, message):
    from cosim_bus.config import load_system

    ssd = SSD.replace(*change)
    if change[0] == "<ssd:Elements>":
        ssd = ssd.replace("</ssd:Elements>", "</ssd:Elementz>")
    archive(tmp_path / "track.ssp", fmus, ssd)
    (tmp_path / "beside.toml").write_text(BESIDE)
    with pytest.raises(ConfigError) as exc:
        load_system(tmp_path / "beside.toml")
    assert any(message in p for p in exc.value.problems), exc.value.problems
