"""Inputs, outputs, values and options as a careless user gives them: each class of mistake is
bad input with one ``error:`` line (exit 2), or the contract's code, and no file is replaced or
left half-written (docs/conventions.md, "Files" and "Command line")."""

from __future__ import annotations

import argparse
import errno
import json
import os
import stat
import tempfile

import numpy as np
import pytest
from _cli import one_error_line, run

from dynamics import inverse_dynamics, paper_model, paper_trajectory, write_trajectory_csv
from dynamics.trajectory import write_csv_atomic


@pytest.fixture
def short_trajectory(tmp_path):
    """A 12-sample trajectory CSV (Eq. (27) at 0.1 s)."""
    path = tmp_path / "t.csv"
    write_trajectory_csv(paper_trajectory(n_samples=12), path)
    return path


def _tree(path):
    """Every entry below ``path`` with its kind, for "nothing changed" checks."""
    return sorted((str(p.relative_to(path)), stat.S_IFMT(p.lstat().st_mode))
                  for p in path.rglob("*"))


# ----------------------------------------------------------------------------- 1. --out
def _special(tmp_path, kind):
    """An output path that is not a regular file (or a link to one that is not)."""
    p = tmp_path / f"{kind}.out"
    if kind == "fifo":
        os.mkfifo(p)
    elif kind == "folder":
        p.mkdir()
    elif kind == "device":
        try:  # a character device of our own: /dev/null's numbers, in tmp_path
            os.mknod(p, stat.S_IFCHR | 0o666, os.makedev(1, 3))
        except (PermissionError, OSError):
            pytest.skip("cannot create a device node here")
    elif kind == "link to a fifo":
        os.mkfifo(tmp_path / "fifo.target")
        p.symlink_to(tmp_path / "fifo.target")
    elif kind == "link loop":
        p.symlink_to(tmp_path / "loop.b")
        (tmp_path / "loop.b").symlink_to(p)
    return p


@pytest.mark.parametrize("kind", ["fifo", "folder", "device", "link to a fifo", "link loop"])
@pytest.mark.parametrize("command", ["allocate", "trajectory"])
def test_out_writes_regular_files_only_and_never_an_input(tmp_path, capfd, short_trajectory,
                                                          kind, command):
    """--out of anything but a regular file is refused, and the thing is left as it was; a
    symbolic link is written through; --out onto an input of the command is refused."""
    argv = {"allocate": ["allocate", "--method", "mp", "--trajectory", str(short_trajectory),
                         "--quiet"],
            "trajectory": ["trajectory", "--from", str(short_trajectory), "--samples", "5"]}
    target = _special(tmp_path, kind)
    before = _tree(tmp_path)
    code, _, err = run([*argv[command], "--out", str(target)], capfd)
    assert code == 2 and "--out" in one_error_line(err)
    assert _tree(tmp_path) == before

    # a symbolic link to a regular file, or to a path that does not exist yet: written through
    for name, exists in (("old.csv", True), ("new.csv", False)):
        real = tmp_path / "real" / name
        real.parent.mkdir(exist_ok=True)
        if exists:
            real.write_text("old")
        link = tmp_path / f"link-{name}"
        link.symlink_to(real)
        code, _, err = run([*argv[command], "--out", str(link)], capfd)
        assert code == 0, err
        assert link.is_symlink() and real.read_text().startswith("t,")

    # onto an input: the same path, a link to it, a hard link to it
    original = short_trajectory.read_bytes()
    (tmp_path / "alias.csv").symlink_to(short_trajectory)
    os.link(short_trajectory, tmp_path / "hard.csv")
    for out in (short_trajectory, tmp_path / "alias.csv", tmp_path / "hard.csv"):
        code, _, err = run([*argv[command], "--out", str(out)], capfd)
        line = one_error_line(err)
        assert code == 2 and "is the input file of" in line and str(out) in line
        assert short_trajectory.read_bytes() == original


def test_library_writes_refuse_special_files_and_write_through_links(tmp_path):
    from dynamics.textfile import OutputPathError, write_text_atomic

    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(OutputPathError, match=r"a FIFO \(named pipe\), not a regular file"):
        write_text_atomic(fifo, "x")
    assert stat.S_ISFIFO(fifo.lstat().st_mode)
    (tmp_path / "real.txt").write_text("old")
    (tmp_path / "real.txt").chmod(0o600)
    (tmp_path / "link.txt").symlink_to("real.txt")
    write_text_atomic(tmp_path / "link.txt", "new")
    assert (tmp_path / "link.txt").is_symlink() and (tmp_path / "real.txt").read_text() == "new"
    assert stat.S_IMODE((tmp_path / "real.txt").stat().st_mode) == 0o600
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fifo", "link.txt", "real.txt"]


def test_cosim_report_files_are_not_inputs_nor_special(tmp_path, capfd):
    out = tmp_path / "report"
    out.mkdir()
    (out / "cosim.csv").write_text("t\n")
    code, _, err = run(["cosim", "--forces", str(out / "cosim.csv"), "--out", str(out)], capfd)
    assert code == 2 and "cosim.csv: is the input file of --forces" in one_error_line(err)
    os.mkfifo(out / "cosim.json")
    code, _, err = run(["cosim", "--out", str(out)], capfd)
    assert code == 2 and "cosim.json is a FIFO" in one_error_line(err)
    assert (out / "cosim.csv").read_text() == "t\n"


# ----------------------------------------------------------------------------- 2. bounded reads
@pytest.mark.parametrize("option", ["--trajectory", "--config"])
@pytest.mark.parametrize("kind", ["/dev/zero", "/dev/urandom", "fifo", "folder"])
def test_inputs_are_regular_files_read_within_a_limit(tmp_path, capfd, option, kind):
    """A device, a FIFO (no writer: the read must not wait) or a folder as an input file is
    bad input naming it, at once."""
    path = kind if kind.startswith("/dev/") else tmp_path / kind
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "folder":
        path.mkdir()
    out = tmp_path / "f.csv"
    code, _, err = run(["allocate", "--method", "mp", option, str(path), "--out", str(out)],
                       capfd)
    line = one_error_line(err)
    assert code == 2 and str(path) in line and "not a regular file" in line
    assert not out.exists()


def test_a_file_beyond_its_size_limit_is_refused_naming_the_limit(tmp_path, capfd,
                                                                   short_trajectory,
                                                                   monkeypatch):
    import dynamics.config
    import dynamics.forcefile
    import dynamics.trajectory
    from dynamics.textfile import read_text

    monkeypatch.setattr(dynamics.trajectory, "TRAJECTORY_MAX_BYTES", 1000)
    code, _, err = run(["trajectory", "--from", str(short_trajectory), "--out",
                        str(tmp_path / "o.csv")], capfd)
    line = one_error_line(err)
    assert code == 2 and str(short_trajectory) in line
    assert "more than the limit of 1,000 bytes for a trajectory file" in line
    cfg = tmp_path / "m.toml"
    cfg.write_text("# " + "x" * 200 + "\n")
    monkeypatch.setattr(dynamics.config, "CONFIG_MAX_BYTES", 100)
    code, _, err = run(["model", "--config", str(cfg)], capfd)
    assert code == 2 and "limit of 100 bytes for a model file" in one_error_line(err)
    # a file whose size is not known in advance (/proc) is stopped by the chunked read
    with pytest.raises(ValueError, match="more than the limit of 10 bytes"):
        read_text("/proc/self/maps", ValueError, limit=10)
    # a force file
    model, traj = paper_model("1x2"), paper_trajectory(n_samples=12)
    forces = tmp_path / "F.csv"
    write_csv_atomic(forces, ["t", *model.leg_labels], np.zeros((12, 13)) + traj.t[:, None])
    monkeypatch.setattr(dynamics.forcefile, "FORCE_FILE_MAX_BYTES", 100)
    from dynamics.errors import ForceFileError
    from dynamics.forcefile import read_force_csv

    with pytest.raises(ForceFileError, match="limit of 100 bytes for a force file"):
        read_force_csv(forces, model.leg_labels, traj.t)


def test_a_read_is_interruptible_between_chunks(tmp_path, monkeypatch):
    """Ctrl-C reaches the reader: the file is read chunk by chunk, not in one call."""
    from dynamics.textfile import CHUNK_BYTES, read_text

    path = tmp_path / "big.txt"
    path.write_text("x" * (3 * CHUNK_BYTES))
    calls = []
    real = os.read

    def read(fd, n):
        calls.append(n)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(fd, n)

    monkeypatch.setattr(os, "read", read)
    with pytest.raises(KeyboardInterrupt):
        read_text(path, ValueError, limit=10 * CHUNK_BYTES)
    assert calls == [CHUNK_BYTES, CHUNK_BYTES]


# ----------------------------------------------------------------------------- 3. absurd values
@pytest.mark.parametrize("column, value", [("x", 1e308), ("dphi_y", 1e300), ("ddz", -1e200),
                                           ("t", 1e300)])
def test_absurd_trajectory_values_are_named_at_their_row_and_column(tmp_path, capfd, column,
                                                                    value):
    traj = paper_trajectory(n_samples=60)
    path = tmp_path / "t.csv"
    write_trajectory_csv(traj, path)
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    row = lines[51].split(",")  # data row 51
    row[header.index(column)] = repr(value)
    lines[51] = ",".join(row)
    path.write_text("\n".join(lines) + "\n")
    out = tmp_path / "f.csv"
    code, _, err = run(["allocate", "--method", "mp", "--trajectory", str(path), "--out",
                        str(out)], capfd)
    line = one_error_line(err)
    assert code == 2 and f"row 51, column '{column}'" in line and "physical range" in line
    assert not out.exists()


def test_absurd_forces_are_named_at_their_row_and_column(tmp_path, capfd):
    pytest.importorskip("mujoco")
    model = paper_model("1x2")
    traj = paper_trajectory()
    F = np.full((len(traj), model.n_legs), 100.0)
    F[40, 5] = 1e308
    path = tmp_path / "F.csv"
    write_csv_atomic(path, ["t", *model.leg_labels], np.column_stack([traj.t, F]))
    out = tmp_path / "report"
    code, _, err = run(["cosim", "--forces", str(path), "--out", str(out)], capfd)
    line = one_error_line(err)
    assert code == 2 and f"row 41, column '{model.leg_labels[5]}'" in line
    assert "1e+12 N" in line and not out.exists()


# ----------------------------------------------------------------------------- 4. TOML types
@pytest.mark.parametrize("text, key", [
    ("[load]\nmass = true\n", "load.mass"),
    ("[load]\nmass = \"1000\"\n", "load.mass"),
    ("[load]\ncom = [0, true, 0.2]\n", "load.com"),
    ("[platform]\ninertia = [\"1\", 1, 1]\n", "platform.inertia"),
    ("gravity = [0, 0, false]\n", "gravity"),
    ("[layout]\npitch = true\n", "layout.pitch"),
    ("[layout]\nrows = true\n", "layout.rows"),
    ("[leg]\nl1 = 1979-05-27\n", "leg.l1"),
    ("[checks]\nmax_condition = false\n", "checks.max_condition"),
    ("[module]\na = [[0, 0, 0.1], [0, 0, 0.1], [0, 0, 0.1], [0, 0, 0.1], [0, 0, 0.1], "
     "[0, 0, true]]\n", "module.a"),
])
def test_toml_values_of_the_wrong_type_are_refused_naming_file_and_key(tmp_path, capfd, text,
                                                                       key):
    cfg = tmp_path / "m.toml"
    cfg.write_text(text)
    code, out, err = run(["model", "--config", str(cfg)], capfd)
    line = one_error_line(err)
    assert code == 2 and out == "" and line.startswith(f"error: {cfg}: {key}: ")


def test_toml_integers_are_numbers(tmp_path, capfd):
    cfg = tmp_path / "m.toml"
    cfg.write_text("gravity = [0, 0, -10]\n[load]\nmass = 500\ncom = [0, 0, 0]\n")
    code, out, _ = run(["model", "--config", str(cfg)], capfd)
    assert code == 0 and json.loads(out)["bodies"][0]["mass"] == 500.0


# ----------------------------------------------------------------------------- 5. option ranges
COMMANDS = ("allocate", "search-w", "cosim", "trajectory", "study")
"""The commands whose numeric options :func:`test_every_numeric_option_has_one_range` checks
(with their subcommands, e.g. ``study faults``)."""
_OWN_RANGES = {"--workers", "--limit", "--connect-timeout", "--rating", "--case-timeout"}
"""Options of one command only, whose range is theirs alone."""


def _numeric_options():
    """``(command, flag, type)`` of every option of COMMANDS that takes a numeric type."""
    from mcpm_cli.main import build_parser

    def walk(name, parser):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for sub_name, sub_parser in action.choices.items():
                    yield from walk(f"{name} {sub_name}", sub_parser)
            elif getattr(action.type, "__name__", None) in ("number", "count"):
                for flag in action.option_strings:
                    if flag not in _OWN_RANGES:
                        yield name, flag, action.type

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    for command in COMMANDS:
        yield from walk(command, sub.choices[command])


def test_every_numeric_option_has_one_range():
    """Every numeric option is parsed by the one type of OPTION_TYPES, whatever the command."""
    from mcpm_cli.common import OPTION_TYPES

    seen = list(_numeric_options())
    assert {flag for _, flag, _ in seen} >= {"--w", "--w-rate", "--max-mutation", "--max-rate",
                                             "--gap", "--samples", "--dw", "--w-max", "--seed",
                                             "--particles", "--iterations", "--timestep",
                                             "--drift"}
    for command, flag, kind in seen:
        assert kind is OPTION_TYPES[flag], (command, flag)


def _required(command):
    return {"search-w": ["--max-mutation", "3"], "allocate": ["--method", "penalty"],
            "cosim": [], "trajectory": []}[command]


@pytest.mark.parametrize("command, flag, value", [
    (c, f, v) for c, f, v in [
        ("allocate", "--w", "1e15"), ("cosim", "--w", "1e15"), ("search-w", "--w-max", "1e15"),
        ("allocate", "--gap", "1e-9"), ("allocate", "--gap", "1"),
        ("allocate", "--particles", "1"), ("search-w", "--particles", "1000000"),
        ("allocate", "--iterations", "0"), ("search-w", "--iterations", "1000001"),
        ("trajectory", "--samples", "20000000"), ("cosim", "--timestep", "1e-9"),
        ("cosim", "--timestep", "10"), ("allocate", "--max-mutation", "-1"),
        ("search-w", "--max-mutation", "inf"),
    ]])
def test_a_value_out_of_range_is_refused_on_every_command(tmp_path, capfd, command, flag,
                                                           value):
    if command == "search-w" and flag == "--max-mutation":
        argv = ["search-w", flag, value]
    else:
        argv = [command, *_required(command), flag, value]
    if command in ("allocate", "trajectory"):
        argv += ["--out", str(tmp_path / "o.csv")]
    elif command == "cosim":
        argv += ["--out", str(tmp_path / "o")]
    code, out, err = run(argv, capfd)
    assert code == 2 and f"argument {flag}: must be" in one_error_line(err) and out == ""
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("argv, flag", [
    (["allocate", "--method", "minmax", "--upper", "1e300"], "--upper"),
    (["allocate", "--method", "minmax", "--lower", "-1e13,-3000,-3000,-3000,-3000,-3000,-3000,"
      "-3000,-3000,-3000,-3000,-3000"], "--lower"),
    (["allocate", "--method", "minmax", "--leg-max-mutation", "1e20"], "--leg-max-mutation"),
    (["allocate", "--method", "penalty", "--horizon", "trajectory", "--upper", "1e11"],
     "--upper"),
    (["allocate", "--method", "penalty", "--horizon", "trajectory", "--leg-max-mutation",
      "1e11"], "--leg-max-mutation"),
    (["allocate", "--method", "constrained", "--max-mutation", "1e300"], "--max-mutation"),
    (["search-w", "--max-mutation", "1e300"], "--max-mutation"),
])
def test_a_value_beyond_what_the_problem_allows_is_bad_input_naming_the_option(
        tmp_path, capfd, short_trajectory, argv, flag):
    argv = [*argv, "--trajectory", str(short_trajectory)]
    if argv[0] == "allocate":
        argv += ["--out", str(tmp_path / "o.csv")]
    code, _, err = run(argv, capfd)
    assert code == 2 and one_error_line(err).startswith(f"error: {flag}")
    assert not (tmp_path / "o.csv").exists()


@pytest.mark.parametrize("horizon", ["step", "trajectory"])
def test_the_largest_accepted_values_solve(tmp_path, capfd, short_trajectory, horizon):
    """--w and the per-leg limits at the top of their ranges solve: a value accepted is a
    value that solves."""
    from allocator import AllocationProblem
    from allocator.api import W_MAX
    from dynamics import read_trajectory_csv
    from mcpm_cli.common import BOUND_SCALE

    dyn = inverse_dynamics(paper_model("1x2"), read_trajectory_csv(short_trajectory))
    top = repr(0.99 * BOUND_SCALE * AllocationProblem(dyn.J, dyn.b).force_scale)
    out = tmp_path / "f.csv"
    for extra in (["--w", repr(W_MAX)], ["--w", "500", "--upper", top, "--lower", f"-{top}",
                                         "--leg-max-mutation", top]):
        code, _, err = run(["allocate", "--method", "penalty", *extra, "--horizon", horizon,
                            "--trajectory", str(short_trajectory), "--out", str(out),
                            "--quiet"], capfd)
        assert code == 0, err
        assert out.exists()
        out.unlink()


# ----------------------------------------------------------------------------- 6. output places
def _refuse_probes(monkeypatch, root):
    """Make every new file below ``root`` fail as on a read-only file system."""
    real = tempfile.mkstemp

    def mkstemp(*args, dir=None, **kw):
        if dir is not None and os.path.realpath(dir).startswith(os.path.realpath(root)):
            raise OSError(errno.EROFS, "Read-only file system")
        return real(*args, dir=dir, **kw)

    monkeypatch.setattr(tempfile, "mkstemp", mkstemp)


@pytest.mark.parametrize("argv", [
    ["allocate", "--method", "minmax", "--out", "{ro}/f.csv"],
    ["trajectory", "--out", "{ro}/t.csv"],
    ["cosim", "--out", "{ro}/report"],
    ["cosim", "--out", "{ro}/new/deeper/report"],
])
def test_an_unwritable_output_place_is_bad_input_before_any_work(tmp_path, capfd, monkeypatch,
                                                                argv):
    import mcpm_cli.common

    ro = tmp_path / "ro"
    ro.mkdir()
    _refuse_probes(monkeypatch, ro)

    def no_work(*a, **kw):
        raise AssertionError("work started")

    monkeypatch.setattr(mcpm_cli.common, "inverse_dynamics", no_work)
    code, _, err = run([a.format(ro=ro) for a in argv], capfd)
    line = one_error_line(err)
    assert code == 2 and "--out" in line and "Read-only file system" in line
    assert list(ro.iterdir()) == []


def _tiny_result(k=3, diverged=None):
    from dynamics.cosim import CosimResult, CosimSettings

    t = 0.1 * np.arange(1, k + 1)
    z6 = np.zeros((k, 6))
    return CosimResult(t, z6, z6, np.zeros(k), np.zeros(k), np.arange(6),
                       tuple(f"f12_{i}" for i in range(1, 7)), z6, z6 + 1.0, 1.0, 0.1,
                       CosimSettings(), diverged=diverged)


def test_a_report_that_cannot_be_written_leaves_no_folder(tmp_path, monkeypatch):
    pytest.importorskip("matplotlib")
    from dynamics import textfile
    from dynamics.cosim_report import write_cosim

    real = textfile.StagedFiles.write
    calls = []

    def full_disk(self, path, write, binary=False):
        calls.append(path)
        if len(calls) == 3:
            raise OSError(f"cannot write {path}: No space left on device")
        return real(self, path, write, binary)

    monkeypatch.setattr(textfile.StagedFiles, "write", full_disk)
    with pytest.raises(OSError, match="No space left on device"):
        write_cosim(_tiny_result(), tmp_path / "new" / "report")
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "kept").mkdir()
    calls.clear()
    with pytest.raises(OSError):
        write_cosim(_tiny_result(), tmp_path / "kept")
    assert list((tmp_path / "kept").iterdir()) == []  # an existing folder stays, empty


def test_a_diverged_cosimulation_writes_its_report_and_exits_1(tmp_path, capfd):
    pytest.importorskip("mujoco")
    from allocator import AllocationProblem, allocate

    model, traj = paper_model("1x2"), paper_trajectory(n_samples=10)
    dyn = inverse_dynamics(model, traj)
    F = 1e6 * allocate(AllocationProblem(dyn.J, dyn.b), "penalty", w=500.0).forces
    tr, forces = tmp_path / "t.csv", tmp_path / "F.csv"
    write_trajectory_csv(traj, tr)
    write_csv_atomic(forces, ["t", *model.leg_labels], np.column_stack([traj.t, F]))
    out = tmp_path / "report"
    code, _, err = run(["cosim", "--trajectory", str(tr), "--forces", str(forces), "--out",
                        str(out)], capfd)
    lines = [ln for ln in err.splitlines() if ln.startswith("error:")]
    assert code == 1 and len(lines) == 1 and "diverged before sample" in lines[0]
    summary = json.loads((out / "cosim.json").read_text())
    assert summary["diverged"].startswith("the simulation diverged before sample")
    assert not summary["passed"] and summary["failures"][0] == summary["diverged"]
    rows = (out / "cosim.csv").read_text().splitlines()
    assert len(rows) - 1 == summary["samples"] < len(traj)
    for fig in ("fig_cosim_pose.png", "fig_cosim_forces.png"):
        assert (out / fig).read_bytes()[:4] == b"\x89PNG"


def test_a_report_of_a_run_diverged_at_once_has_no_errors(tmp_path):
    pytest.importorskip("matplotlib")
    from dynamics.cosim_report import write_cosim

    res = _tiny_result(k=0, diverged="the simulation diverged before sample 1 (t = 0.1 s)")
    write_cosim(res, tmp_path / "r")
    summary = json.loads((tmp_path / "r" / "cosim.json").read_text())
    assert summary["samples"] == 0 and summary["max_position_error_m"] is None
    assert summary["failures"] == [res.diverged] and not summary["passed"]


# ----------------------------------------------------------------------------- 7. PSO options
def _spy(monkeypatch, module, name):
    seen = []
    real = getattr(module, name)

    def spy(*args, **kw):
        seen.append(kw)
        return real(*args, **kw)

    monkeypatch.setattr(module, name, spy)
    return seen


def test_pso_options_default_to_the_paper_benchmark_and_can_be_set(tmp_path, capfd,
                                                                   monkeypatch,
                                                                   short_trajectory):
    import allocator.search
    import mcpm_cli.cmd_allocate

    base = ["--trajectory", str(short_trajectory)]
    seen = _spy(monkeypatch, mcpm_cli.cmd_allocate, "allocate")
    pso = ["allocate", "--method", "penalty", "--w", "5", "--optimizer", "pso", *base,
           "--quiet"]
    assert run([*pso, "--out", str(tmp_path / "a.csv")], capfd)[0] == 0
    assert run([*pso, "--particles", "6", "--iterations", "7", "--seed", "3", "--out",
                str(tmp_path / "b.csv")], capfd)[0] == 0
    opts = [kw["pso_options"] for kw in seen]
    assert (opts[0].swarm_size, opts[0].max_iterations, seen[0]["seed"]) == (20, 100, 0)
    assert (opts[1].swarm_size, opts[1].max_iterations, seen[1]["seed"]) == (6, 7, 3)

    seen = _spy(monkeypatch, allocator.search, "search_penalty_weight")
    code, _, err = run(["search-w", "--max-mutation", "1e3", "--w-max", "2", "--optimizer",
                        "pso", "--particles", "4", "--iterations", "5", "--no-compare", *base],
                       capfd)
    assert code == 0, err
    assert (seen[0]["pso_options"].swarm_size, seen[0]["pso_options"].max_iterations) == (4, 5)

    for argv in (["allocate", "--method", "penalty", "--particles", "5"],
                 ["search-w", "--max-mutation", "3", "--iterations", "5"]):
        extra = ["--out", str(tmp_path / "c.csv")] if argv[0] == "allocate" else []
        code, _, err = run([*argv, *base, *extra], capfd)
        assert code == 2 and "applies to --optimizer pso" in one_error_line(err)
