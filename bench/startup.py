"""Where a new user's wait goes in ``cosim run examples/paper/fig6a.toml``: the wall time of one run split into
its phases, for the memory and the Zenoh transport, with and without plots.

    python bench/startup.py [--repeat 5] [--write]

Every run is the console script itself, from the repository's root, into a fresh folder, with the bytecode of
every module cached as an installed package has it (in a private ``PYTHONPYCACHEPREFIX``, filled by warm-up
runs; a line below the table gives the same runs compiling the package's sources each time, as under
``PYTHONDONTWRITEBYTECODE=1`` without ``__pycache__``). Its standard output is read line by line as it comes
(``PYTHONUNBUFFERED=1``, which changes when the lines arrive, not what they say), each line timestamped on
arrival; the services' logs (``logs/NAME.log``) are read every 5 ms for the line that says they wait.
The phases end at:

- interpreter start: ``python -c pass`` exits; the CLI's imports: ``python -c "import cosim_bus.cli"`` exits
  (both in fresh interpreters, timed apart);
- the run's first line (``cosim run ... (transport: ...)``): the rest of the imports, reading and validating
  the system file, claiming the results folder; under the memory transport the subsystems' construction and
  the handshake as well (its first line names the run id the handshake made);
- ``router on ...; started A (pid ...), B (pid ...)``: the router is listening, the service processes started;
- the last service log's ``waiting for requests``: the service processes' interpreter, imports and session;
- the last ``found subsystem``: discovery (every subsystem's liveliness token seen by the coordinator; a
  service declares its token just before it says it waits, so discovery shows only what comes after that);
- step 0, summary.json's modification time less its ``loop_s``: the handshake (describe, plan, checks);
- summary.json written: stepping (``loop_s``);
- ``completed: ...``: shutdown (the services stopped, the router closed), plus the plots where drawn;
- the process's exit.

Plots: the same run with plots, its time from summary.json to ``completed:`` less that of the run without.
Each figure is the median over ``--repeat`` runs (five times as many of the three short commands); the runs
of every kind alternate. One more run of each transport under ``PYTHONPROFILEIMPORTTIME=1`` (``python -X
importtime`` for every process, the services included: they inherit the environment and log to
``logs/NAME.log``) gives what each process imports, and what the heavy packages cost; those figures are
inflated by the profiling itself and are shown apart. Last, opening a router's session alone, as ``cosim
run`` does and with Zenoh's default scouting delay. ``--write`` puts the tables into bench/README.md and the
numbers into bench/startup.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
import results_file

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
SYSTEM = "examples/paper/fig6a.toml"
PYTHON = sys.executable
COSIM = str(Path(PYTHON).parent / "cosim")
TRANSPORTS = ("memory", "zenoh")
#: packages whose import the tables of imports show, by their top module (first import in the process)
HEAVY = ("numpy", "pydantic", "msgpack", "zenoh", "cosim_bus.config.schema", "cosim_bus.protocol.messages",
         "matplotlib", "PIL", "scipy")
WATCH_S = 0.005
#: runs of the short commands (python -c pass, the CLI's import, --help) for each run of the others
SHORT = 5


def cached_bytecode(prefix: Path) -> dict[str, str]:
    """The environment of a run whose modules' bytecode is cached under ``prefix``."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    return dict(env, PYTHONPYCACHEPREFIX=str(prefix))


def no_bytecode() -> dict[str, str]:
    """The environment of a run that compiles the package's sources (nothing cached beside them: the
    repository's ``cosim_bus/__pycache__`` absent)."""
    return {k: v for k, v in os.environ.items() if k != "PYTHONPYCACHEPREFIX"} | {"PYTHONDONTWRITEBYTECODE": "1"}


def wall(command: Sequence[str], env: dict[str, str], cwd: Path = ROOT) -> float:
    """Seconds from the start of ``command`` (in ``cwd``) to its exit."""
    t0 = time.perf_counter()
    subprocess.run(command, cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
    return time.perf_counter() - t0


def run_command(transport: str, plots: bool, out: Path) -> list[str]:
    """The ``cosim run`` of a new user, into ``out``."""
    return [COSIM, "run", SYSTEM, "--transport", transport, "--out", str(out), *([] if plots else ["--no-plots"])]


def _watch_logs(logs: Path, seen: dict[str, float], t0: float, done: threading.Event) -> None:
    """Note when each service's log first says it waits for requests (seconds after ``t0``)."""
    while not done.wait(WATCH_S):
        for log in logs.glob("*.log") if logs.is_dir() else ():
            if log.name not in seen:
                try:
                    text = log.read_text(encoding="utf-8", errors="replace")
                except OSError:
                    continue
                if "waiting for requests" in text:
                    seen[log.name] = time.time() - t0


def traced_run(transport: str, plots: bool, out: Path, env: dict[str, str]) -> dict[str, Any]:
    """One run with every line of its output timestamped on arrival; the events (seconds from its start) and
    summary.json's ``loop_s``."""
    env = dict(env, PYTHONUNBUFFERED="1")
    lines: list[tuple[float, str]] = []
    served: dict[str, float] = {}
    done = threading.Event()
    t0 = time.time()
    proc = subprocess.Popen(run_command(transport, plots, out), cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    watcher = threading.Thread(target=_watch_logs, args=(out / "logs", served, t0, done), daemon=True)
    watcher.start()
    stderr: list[str] = []
    drain = threading.Thread(target=lambda: stderr.extend(proc.stderr or ()), daemon=True)
    drain.start()
    assert proc.stdout is not None
    for line in proc.stdout:
        lines.append((time.time() - t0, line.rstrip("\n")))
    code = proc.wait()
    t_exit = time.time() - t0
    done.set()
    watcher.join()
    drain.join()
    if code != 0:
        raise RuntimeError(f"{' '.join(run_command(transport, plots, out))} exited {code}:\n"
                           + "\n".join(text for _, text in lines) + "".join(stderr))

    summary_path = out / "summary.json"
    summary = json.loads(summary_path.read_text(encoding="utf-8"))
    t_summary = summary_path.stat().st_mtime - t0

    def first(test: Callable[[str], bool]) -> float:
        return next(t for t, text in lines if test(text))

    def last(test: Callable[[str], bool]) -> float:
        return max(t for t, text in lines if test(text))

    events = {
        "first_line": first(lambda text: text.startswith("cosim run ")),
        "step0": t_summary - summary["loop_s"],
        "summary": t_summary,
        "completed": first(lambda text: text.startswith("completed:")),
        "exit": t_exit,
    }
    if transport == "zenoh":
        events["router"] = first(lambda text: "router on " in text)
        events["found"] = last(lambda text: text.startswith("  found subsystem "))
        events["served"] = max(served.values()) if served else float("nan")
    return {"events": events, "loop_s": summary["loop_s"], "stderr": "".join(stderr), "out": str(out)}


def phases(no_plots: dict[str, float], with_plots: dict[str, float], transport: str,
           interpreter: float, cli_import: float, loop_s: float) -> dict[str, float]:
    """The phases of one transport's median run, in seconds (medians do not add up: the total is measured)."""
    e = no_plots
    p: dict[str, float] = {"interpreter": interpreter, "cli_import": cli_import - interpreter,
                           "first_line": e["first_line"] - cli_import}
    if transport == "zenoh":
        p["router"] = e["router"] - e["first_line"]
        # a service says it waits just after declaring its token: discovery is what the coordinator takes beyond
        up = min(e["served"], e["found"])
        p["services"] = up - e["router"]
        p["discovery"] = e["found"] - up
        p["handshake"] = e["step0"] - e["found"]
    else:
        p["handshake"] = e["step0"] - e["first_line"]
    p["stepping"] = loop_s
    p["shutdown"] = e["completed"] - e["summary"]
    p["exit"] = e["exit"] - e["completed"]
    p["total"] = e["exit"]
    p["plots"] = (with_plots["completed"] - with_plots["summary"]) - (e["completed"] - e["summary"])
    p["total_plots"] = with_plots["exit"]
    return p


def median_events(runs: list[dict[str, Any]]) -> dict[str, float]:
    return {key: statistics.median(r["events"][key] for r in runs) for key in runs[0]["events"]}


def import_profile(text: str) -> dict[str, Any]:
    """From ``-X importtime`` output: the process's import total (s), its module count and what each of
    :data:`HEAVY` cost (s; absent: not imported): the cumulative time of its modules imported from outside it,
    each with what it pulled in that was not loaded yet."""
    entries: list[tuple[int, str, float]] = []  # (depth, module, cumulative s), children before their parent
    for line in text.splitlines():
        if not line.startswith("import time:") or "self [us]" in line:
            continue
        _, cumulative, name = line[len("import time:"):].split("|", 2)
        module = name.rstrip()[1:]
        depth = (len(module) - len(module.lstrip())) // 2
        entries.append((depth, module.strip(), int(cumulative) / 1e6))
    parent: list[int | None] = []
    for i, (depth, _, _) in enumerate(entries):
        parent.append(next((j for j in range(i + 1, len(entries)) if entries[j][0] < depth), None))

    def belongs(module: str, package: str) -> bool:
        return module == package or module.startswith(package + ".")

    heavy: dict[str, float] = {}
    for i, (_, module, seconds) in enumerate(entries):
        for package in HEAVY:
            if not belongs(module, package):
                continue
            j, inside = parent[i], False
            while j is not None and not inside:
                inside, j = belongs(entries[j][1], package), parent[j]
            if not inside:
                heavy[package] = heavy.get(package, 0.0) + seconds
    return {"total_s": sum(c for d, _, c in entries if d == 0), "modules": len(entries), "heavy_s": heavy}


def profiled(work: Path, env: dict[str, str]) -> dict[str, dict[str, Any]]:
    """What each process imports: ``cosim --help``, ``cosim run`` under each transport (with plots: the
    plots' imports are the difference), and a service process of the Zenoh run."""
    env = dict(env, PYTHONPROFILEIMPORTTIME="1")
    found: dict[str, dict[str, Any]] = {}
    helped = subprocess.run([COSIM, "--help"], cwd=ROOT, env=env, capture_output=True, text=True, check=True)
    found["cosim --help"] = import_profile(helped.stderr)
    for transport in TRANSPORTS:
        for plots in (False, True):
            out = work / f"profile-{transport}-{'plots' if plots else 'no-plots'}"
            run = traced_run(transport, plots, out, env)
            found[f"cosim run --transport {transport}" + ("" if plots else " --no-plots")] = \
                import_profile(run["stderr"])
            if transport == "zenoh" and not plots:
                logs = sorted((out / "logs").glob("*.log"))
                found["cosim serve (a service of the Zenoh run)"] = import_profile(logs[0].read_text(encoding="utf-8"))
    return found


def router_open(repeat: int) -> dict[str, float]:
    """Seconds to open a Zenoh session in router mode listening on a free loopback port: as ``cosim run`` opens
    its router, and the same with Zenoh's default ``scouting/delay`` (500 ms: the time a router waits for peers
    to scout before it returns; with multicast scouting off and no endpoint to connect to there are none)."""
    from cosim_bus.runtime.distributed import free_port
    from cosim_bus.transport.zenoh_bus import BusOptions, open_session

    times: dict[str, list[float]] = {"cosim_run": [], "zenoh_default_delay": []}
    for _ in range(repeat):
        for key, extra in (("cosim_run", ()), ("zenoh_default_delay", (("scouting/delay", 500),))):
            opts = BusOptions(mode="router", listen=(f"tcp/127.0.0.1:{free_port()}",), extra=extra)
            t0 = time.perf_counter()
            session = open_session(opts)
            times[key].append(time.perf_counter() - t0)
            session.close()
    return {key: statistics.median(values) for key, values in times.items()}


def measure(repeat: int) -> dict[str, Any]:
    interpreter, cli_import, helps = [], [], []
    compiled: dict[str, list[float]] = {"help": [], **{t: [] for t in TRANSPORTS}}
    runs: dict[tuple[str, bool], list[dict[str, Any]]] = {(t, p): [] for t in TRANSPORTS for p in (False, True)}
    with tempfile.TemporaryDirectory(prefix="cosim-startup-") as tmp:
        work = Path(tmp)
        env = cached_bytecode(work / "pycache")
        for transport in TRANSPORTS:  # compile and cache every module a run imports, plots included
            traced_run(transport, True, work / f"warm-{transport}", env)
        # python -c puts its folder first on sys.path: away from the repository, the package is the installed one
        wall([PYTHON, "-c", "import cosim_bus.cli"], env, work)
        for i in range(repeat):
            for _ in range(SHORT):  # tens of ms each, as noisy as the runs: more of them
                interpreter.append(wall([PYTHON, "-c", "pass"], env, work))
                cli_import.append(wall([PYTHON, "-c", "import cosim_bus.cli"], env, work))
                helps.append(wall([COSIM, "--help"], env))
            for (transport, plots), kept in runs.items():
                kept.append(traced_run(transport, plots, work / f"{transport}-{plots}-{i}", env))
            compiled["help"].append(wall([COSIM, "--help"], no_bytecode()))
            for transport in TRANSPORTS:
                compiled[transport].append(traced_run(transport, False, work / f"compiled-{transport}-{i}",
                                                      no_bytecode())["events"]["exit"])
        imports = profiled(work, env)
    t_python, t_cli = statistics.median(interpreter), statistics.median(cli_import)
    result: dict[str, Any] = {
        "system": SYSTEM, "repeat": repeat, "python": platform.python_version(), "cores": os.cpu_count(),
        "interpreter_s": t_python, "import_cli_s": t_cli, "help_s": statistics.median(helps),
        "loop_s": {t: statistics.median(r["loop_s"] for r in runs[(t, False)]) for t in TRANSPORTS},
        "events": {f"{t}{'' if p else ' --no-plots'}": median_events(r) for (t, p), r in runs.items()},
        "imports": imports,
        "compiling_s": {key: statistics.median(values) for key, values in compiled.items()},
        "router_open_s": router_open(repeat),
    }
    result["phases"] = {t: phases(median_events(runs[(t, False)]), median_events(runs[(t, True)]), t, t_python,
                                  t_cli, result["loop_s"][t]) for t in TRANSPORTS}
    return result


ROWS = (
    ("interpreter", "interpreter start", "`python -c pass` exits"),
    ("cli_import", "import cosim_bus.cli", "`python -c \"import cosim_bus.cli\"` exits, less the above"),
    ("first_line", "the run's other imports, the system file, the results folder (memory: the subsystems "
     "and the handshake too)", "the run's first line"),
    ("router", "router listening, service processes started", "`router on ...; started A, B`"),
    ("services", "service processes: interpreter, imports, session", "the last log's `waiting for requests`"),
    ("discovery", "discovery (every subsystem found)", "the last `found subsystem`"),
    ("handshake", "handshake: describe, plan, checks", "step 0 (summary.json's time less loop_s)"),
    ("stepping", "stepping (summary.json's loop_s)", "summary.json written"),
    ("shutdown", "shutdown: services stopped, router closed", "`completed: ...`"),
    ("exit", "exit", "the process exits"),
    ("total", "**total, `--no-plots`**", ""),
    ("plots", "plots (4 PNGs)", "`completed:` later than without plots"),
    ("total_plots", "**total with plots**", ""),
)


def _s(value: float | None) -> str:
    return "" if value is None else f"{value:.3f}"


def render(res: dict[str, Any], repeat: int) -> str:
    p = res["phases"]
    lines = [f"```\n$ python bench/startup.py --repeat {repeat}\n```", "",
             f"`cosim run {res['system']}` from the repository's root, median of {repeat} runs of each "
             f"({SHORT * repeat} of the short commands; a phase is the difference of the medians of its two ends, "
             "so the phases need not add up to the total); CPython "
             f"{res['python']}, {res['cores']} cores. `cosim --help`: **{res['help_s']:.3f} s** (interpreter "
             f"{res['interpreter_s']:.3f} s, `import cosim_bus.cli` {res['import_cli_s']:.3f} s, both in a fresh "
             "interpreter).", "",
             "| phase | memory (s) | zenoh (s) | ends when |", "|---|---:|---:|---|"]
    for key, label, ends in ROWS:
        lines.append(f"| {label} | {_s(p['memory'].get(key))} | {_s(p['zenoh'].get(key))} | {ends} |")
    c = res["compiling_s"]
    lines += ["", f"Compiling the package's sources at every start instead (`PYTHONDONTWRITEBYTECODE=1`, no "
              f"`__pycache__`): `cosim --help` {c['help']:.3f} s, total `--no-plots` memory {c['memory']:.3f} s, "
              f"zenoh {c['zenoh']:.3f} s."]
    r = res["router_open_s"]
    lines += ["", "Opening the router's session (router mode, listening on loopback) as `cosim run` does: "
              f"{r['cosim_run']:.3f} s; with Zenoh's default `scouting/delay` of 500 ms: "
              f"{r['zenoh_default_delay']:.3f} s (a router waits that long for peers to scout before it returns; "
              "with multicast scouting off and nothing to connect to there are none)."]
    lines += ["", "What each process imports (`-X importtime`, one run each; the profiling inflates every figure). A "
              "package's figure is what its imports took with what they pulled in that was not loaded yet: pydantic "
              "itself goes to whichever of the messages and the schema comes first.",
              "", "| process | imports (s) | modules | " + " | ".join(f"`{h}`" for h in HEAVY) + " |",
              "|---|---:|---:|" + "---:|" * len(HEAVY)]
    for process, info in res["imports"].items():
        heavy = info["heavy_s"]
        lines.append(f"| `{process}` | {info['total_s']:.3f} | {info['modules']} | "
                     + " | ".join(f"{heavy[h]:.3f}" if h in heavy else "-" for h in HEAVY) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="runs of each kind (default 5)")
    parser.add_argument("--write", action="store_true", help="write bench/README.md and bench/startup.json")
    args = parser.parse_args(argv)
    res = measure(args.repeat)
    table = render(res, args.repeat)
    print(table)
    if args.write:
        results_file.write("startup", "startup", "Start-up", res, table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
