"""The optional extras (pyproject.toml, mcpm_cli/extras.py): the core imports and allocates
without MuJoCo, Dask, matplotlib and PIQP; a command that needs one of them exits 2 with one
``error:`` line naming the extra to install, before any work and without leaving a file.

Nothing is uninstalled: a missing module is simulated, by a meta path hook that refuses it
in a fresh interpreter, or by ``sys.modules[name] = None`` in this one (``import name`` then
raises ``ModuleNotFoundError``, as for a module that is not installed).
"""

from __future__ import annotations

import importlib
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from _cli import one_error_line, run

from mcpm_cli import extras

ROOT = Path(__file__).resolve().parents[1]
OPTIONAL = ("mujoco", "dask", "distributed", "matplotlib", "piqp")

_BLOCK = """
import sys

class _Refuse:
    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] in {blocked!r}:
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
        return None

sys.meta_path.insert(0, _Refuse())
"""


def _python(code: str, blocked=OPTIONAL) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter where the ``blocked`` modules cannot be imported."""
    return subprocess.run([sys.executable, "-c", _BLOCK.format(blocked=set(blocked)) + code],
                          capture_output=True, text=True, cwd=ROOT, timeout=600)


# ----------------------------------------------------------------------------- the core
def _dist(requirement: str) -> str:
    """The distribution a requirement names (``dask[distributed]>=1`` -> ``dask``)."""
    return re.match(r"[A-Za-z0-9_.-]+", requirement).group(0).lower()


def test_the_core_imports_and_allocates_without_any_optional_module():
    code = """
import importlib, pkgutil

for name in sorted({blocked!r}):  # the hook works: each optional module is refused
    try:
        importlib.import_module(name)
    except ModuleNotFoundError:
        pass
    else:
        raise SystemExit(f"{{name}} was imported")

import allocator
import dynamics
from allocator.synthetic import synthetic_problem
from dynamics import inverse_dynamics, paper_model, paper_trajectory

# every module of the packages imports (the optional imports are inside functions)
import benchmarks, mcpm_cli, studies
for pkg in (allocator, dynamics, studies, benchmarks, mcpm_cli):
    for info in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
        importlib.import_module(info.name)
from mcpm_cli.main import build_parser
build_parser()

problem = synthetic_problem(12, 12, seed=3)
res = allocator.allocate(problem, "penalty", w=100.0, progress=False)
assert res.residuals(problem)["dynamics_relative"] < 1e-8
dyn = inverse_dynamics(paper_model("1x2"), paper_trajectory(n_samples=20))
assert dyn.J.shape == (20, 6, 12)
loaded = sorted(m for m in sys.modules if m.partition(".")[0] in {blocked!r} and sys.modules[m])
print("loaded:", loaded)
""".format(blocked=set(OPTIONAL))
    out = _python(code)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "loaded: []"


def test_the_core_dependencies_hold_no_optional_package():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    core = {_dist(r) for r in project["dependencies"]}
    assert core and not core & {"mujoco", "dask", "matplotlib", "piqp"}


# ----------------------------------------------------------------------------- the extras
def _installs(extra: str, extras_table: dict) -> set[str]:
    """The distributions (with their own extras, ``dask[distributed]``) ``extra`` installs,
    its references to ``mcpm-alloc[...]`` followed."""
    found = set()
    for req in extras_table[extra]:
        name = _dist(req)
        inner = re.search(r"\[([^\]]*)\]", req)
        if name == "mcpm-alloc":
            for sub in inner.group(1).split(","):
                found |= _installs(sub.strip(), extras_table)
        else:
            found.add(name + (f"[{inner.group(1)}]" if inner else ""))
    return found


_PROVIDES = {"mujoco": "mujoco", "dask": "dask[distributed]", "distributed": "dask[distributed]",
             "matplotlib": "matplotlib", "piqp": "piqp", "ortools": "ortools"}
"""The distribution of ``pyproject.toml`` that installs each optional module."""


def test_each_command_s_extra_installs_the_modules_it_checks_and_all_installs_every_one():
    table = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"][
        "optional-dependencies"]
    for command, (extra, modules) in extras.NEEDS.items():
        missing = {_PROVIDES[m] for m in modules} - _installs(extra, table)
        assert not missing, f"[{extra}] of mcpm {command} does not install {missing}"
    assert set(_PROVIDES.values()) <= _installs("all", table)
    assert _installs("bench", table) >= _installs("sim", table) | _installs("studies", table)


def test_each_command_with_an_extra_is_a_command(capfd):
    from mcpm_cli.main import build_parser

    for command in extras.NEEDS:
        with pytest.raises(SystemExit) as stop:
            build_parser().parse_args([*command.split(), "--help"])
        assert stop.value.code == 0 and "usage: mcpm " + command in capfd.readouterr().out


# ----------------------------------------------------------------------------- the commands
CASES = [
    (["cosim"], "cmd_cosim.run", "mujoco",
     "mcpm cosim needs MuJoCo: pip install 'mcpm-alloc[sim]'"),
    (["cosim", "--open-loop"], "cmd_cosim.run", "matplotlib",
     "mcpm cosim needs matplotlib: pip install 'mcpm-alloc[sim]'"),
    (["study", "faults"], "cmd_study.run_faults", "dask",
     "mcpm study faults needs Dask: pip install 'mcpm-alloc[studies]'"),
    (["study", "sizing"], "cmd_study.run_sizing", "distributed",
     "mcpm study sizing needs Dask (distributed): pip install 'mcpm-alloc[studies]'"),
    (["bench", "paper", "--quick"], "cmd_bench.run", "matplotlib",
     "mcpm bench paper needs matplotlib: pip install 'mcpm-alloc[bench]'"),
    (["bench", "study"], "cmd_bench.run_study", "dask",
     "mcpm bench study needs Dask: pip install 'mcpm-alloc[bench]'"),
]


@pytest.mark.parametrize(("argv", "body", "missing", "message"), CASES,
                         ids=[f"{' '.join(c[0][:2])}-{c[2]}" for c in CASES])
def test_a_command_without_its_extra_exits_2_naming_it_before_any_work(
        tmp_path, capfd, monkeypatch, argv, body, missing, message):
    """The extra is checked before the command's body runs (the body here records a call: a
    late failure, after an allocation or a benchmark, would give the same line)."""
    module, func = body.split(".")
    calls = []
    monkeypatch.setattr(importlib.import_module(f"mcpm_cli.{module}"), func,
                        lambda args: calls.append(args) or 0)
    monkeypatch.setitem(sys.modules, missing, None)  # import missing -> ModuleNotFoundError
    out = tmp_path / "out"
    code, stdout, err = run([*argv, "--out", str(out)], capfd)
    assert code == 2 and one_error_line(err) == f"error: {message}"
    assert calls == [] and stdout == "" and not out.exists()


def test_with_the_extra_the_command_runs(tmp_path, capfd, monkeypatch):
    """The check passes when the modules import (the same patched body is reached)."""
    import mcpm_cli.cmd_cosim as cmd

    calls = []
    monkeypatch.setattr(cmd, "run", lambda args: calls.append(args) or 0)
    code, _, err = run(["cosim", "--out", str(tmp_path / "out")], capfd)
    assert code == 0 and err == "" and len(calls) == 1


def test_the_console_script_without_mujoco_prints_one_line_and_no_traceback(tmp_path):
    """``mcpm cosim`` as a user runs it (``entry``, a fresh interpreter, MuJoCo refused)."""
    out = tmp_path / "cosim"
    res = _python("from mcpm_cli.main import entry\n"
                  f"sys.argv = ['mcpm', 'cosim', '--out', {str(out)!r}]\nentry()\n",
                  blocked=("mujoco",))
    assert res.returncode == 2, res.stderr
    assert res.stderr == "error: mcpm cosim needs MuJoCo: pip install 'mcpm-alloc[sim]'\n"
    assert res.stdout == "" and not out.exists()


def test_the_other_commands_need_no_extra(tmp_path, capfd, monkeypatch):
    for name in OPTIONAL:
        monkeypatch.setitem(sys.modules, name, None)
    f = tmp_path / "f.csv"
    code, _, err = run(["allocate", "--method", "mp", "--out", str(f), "--quiet"], capfd)
    assert code == 0 and err == "" and f.exists()


# ----------------------------------------------------------------------------- a late import
def test_an_optional_import_on_a_path_the_table_misses_still_names_an_extra(
        tmp_path, capfd, monkeypatch):
    import mcpm_cli.cmd_trajectory as cmd

    def needs_matplotlib(args):
        import matplotlib  # noqa: F401 - refused below

    monkeypatch.setattr(cmd, "run", needs_matplotlib)
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    code, _, err = run(["trajectory", "--out", str(tmp_path / "t.csv")], capfd)
    assert code == 2
    assert one_error_line(err) == ("error: mcpm trajectory needs matplotlib: pip install "
                                   "'mcpm-alloc[all]'")


def test_explain_names_the_command_s_extra_and_leaves_other_errors_alone():
    err = extras.explain(ModuleNotFoundError("no", name="mujoco.viewer"), "cosim")
    assert isinstance(err, extras.MissingExtraError) and err.extra == "sim"
    assert err.module == "mujoco"
    for other in (ModuleNotFoundError("no", name="yaml"), ModuleNotFoundError("no"),
                  ImportError("libGL.so.1: cannot open shared object file", name="mujoco"),
                  ValueError("mujoco")):
        assert extras.explain(other, "cosim") is other


def test_an_unknown_missing_module_stays_an_error_exit_1(tmp_path, capfd, monkeypatch):
    import mcpm_cli.cmd_trajectory as cmd

    def needs_yaml(args):
        raise ModuleNotFoundError("No module named 'yaml'", name="yaml")

    monkeypatch.setattr(cmd, "run", needs_yaml)
    code, _, err = run(["trajectory", "--out", str(tmp_path / "t.csv")], capfd)
    assert code == 1 and one_error_line(err) == "error: No module named 'yaml'"


# ----------------------------------------------------------------------------- cold start
def test_the_cold_start_benchmark_s_warm_call_does_the_command_s_work(tmp_path, capfd):
    """The warm row of ``benchmarks.bench_cold_start`` times the library's functions (the
    benchmarks do not import the command line): they write the forces ``mcpm`` writes."""
    from benchmarks import bench_cold_start as bench

    cli, warm = tmp_path / "cli.csv", tmp_path / "warm.csv"
    code, _, _ = run([*bench.COMMAND, "--out", str(cli)], capfd)
    assert code == 0
    bench._warm(str(warm))
    a, b = (np.loadtxt(p, delimiter=",", skiprows=1) for p in (cli, warm))
    assert cli.read_text().splitlines()[0] == warm.read_text().splitlines()[0]
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-6 * np.abs(a).max())
