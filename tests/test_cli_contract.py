"""The command-line contract in every path (docs/conventions.md, "Command line"): exit codes
0 / 1 / 2 / 3, one ``error:`` line on stderr, no output file left behind, no library warning
on the terminal, options that do not apply refused, numbers as users type them, file modes
under the umask."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest
from _cli import one_error_line, run

from dynamics import paper_trajectory, write_trajectory_csv


@pytest.fixture
def printed_warnings():
    """Warnings print to stderr as they do outside pytest (which records them otherwise)."""
    def show(message, category, filename, lineno, file=None, line=None):
        sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))

    with warnings.catch_warnings():
        warnings.simplefilter("always")
        warnings.showwarning = show
        yield


@pytest.fixture
def umask_027():
    old = os.umask(0o027)
    try:
        yield
    finally:
        os.umask(old)


# ----------------------------------------------------------------------------- bad input files
BINARY = bytes(range(256)) * 8
LATIN1 = "t,x,y,z,phi_x,phi_y,phi_z\n# µ\n".encode("latin-1")


@pytest.mark.parametrize("content", [BINARY, LATIN1], ids=["binary", "latin-1"])
@pytest.mark.parametrize("option", ["--trajectory", "--config"])
def test_undecodable_input_file_is_bad_input_naming_it(tmp_path, capfd, content, option):
    bad = tmp_path / "input.bin"
    bad.write_bytes(content)
    out = tmp_path / "f.csv"
    code, _, err = run(["allocate", "--method", "mp", option, str(bad), "--out", str(out)],
                       capfd)
    assert code == 2 and str(bad) in one_error_line(err) and "codec" not in err
    assert not out.exists()


@pytest.mark.parametrize("content", [BINARY, LATIN1], ids=["binary", "latin-1"])
def test_undecodable_force_file_is_bad_input_naming_it(tmp_path, capfd, content):
    bad = tmp_path / "forces.csv"
    bad.write_bytes(content)
    out = tmp_path / "out"
    code, _, err = run(["cosim", "--forces", str(bad), "--out", str(out)], capfd)
    assert code == 2 and str(bad) in one_error_line(err)
    assert not out.exists()


def test_trajectory_from_undecodable_file_is_bad_input(tmp_path, capfd):
    bad = tmp_path / "t.csv"
    bad.write_bytes(BINARY)
    out = tmp_path / "out.csv"
    code, _, err = run(["trajectory", "--from", str(bad), "--out", str(out)], capfd)
    assert code == 2 and str(bad) in one_error_line(err) and not out.exists()


def test_exported_trajectory_reads_like_the_plain_one(tmp_path, capfd):
    plain = tmp_path / "plain.csv"
    write_trajectory_csv(paper_trajectory(n_samples=40), plain, derivatives=False)
    exported = tmp_path / "exported.csv"
    exported.write_bytes(b"\xef\xbb\xbf" + (plain.read_text() + "\n\n").replace(
        "\n", "\r\n").encode())
    outs = []
    for src in (plain, exported):
        out = tmp_path / f"F_{src.stem}.csv"
        code, _, err = run(["allocate", "--method", "minmax", "--trajectory", str(src),
                            "--out", str(out), "--quiet"], capfd)
        assert code == 0 and err == ""
        outs.append(out.read_bytes())
    assert outs[0] == outs[1]


# ----------------------------------------------------------------------------- exit codes
def test_least_norm_with_infeasible_bounds_is_infeasible_in_one_line(tmp_path, capfd,
                                                                      printed_warnings):
    out = tmp_path / "f.csv"
    code, _, err = run(["allocate", "--method", "least_norm", "--lower", "0", "--upper", "10",
                        "--out", str(out)], capfd)
    assert code == 3 and "first at sample 1," in one_error_line(err)
    assert not out.exists()


def test_least_norm_with_infeasible_mutation_bound_no_solver_warning(tmp_path, capfd,
                                                                      printed_warnings):
    out = tmp_path / "f.csv"
    code, _, err = run(["allocate", "--method", "mp", "--leg-max-mutation", "1e-3", "--out",
                        str(out)], capfd)
    assert code == 3 and "infeasible" in one_error_line(err)
    assert "Warning" not in err and not out.exists()


def test_no_library_warning_on_a_real_terminal_run(tmp_path):
    """The issue's case in a fresh interpreter, with Python's own warning display."""
    out = tmp_path / "f.csv"
    proc = subprocess.run([sys.executable, "-W", "default", "-m", "mcpm_cli.main", "allocate",
                           "--method", "least_norm", "--leg-max-mutation", "1e-3", "--out",
                           str(out)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 3 and "Warning" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and proc.stderr.startswith("error: ")


def test_library_warnings_go_to_logging_shown_with_verbose(tmp_path, capfd, monkeypatch,
                                                           printed_warnings):
    from mcpm_cli import cmd_model

    def noisy(args):
        warnings.warn("overflow encountered in multiply", RuntimeWarning, stacklevel=1)
        return 0

    monkeypatch.setattr(cmd_model, "run", noisy)
    code, _, err = run(["model"], capfd)
    assert code == 0 and err == ""
    for argv in (["-v", "model"], ["model", "-v"]):
        code, _, err = run(argv, capfd)
        assert code == 0 and "RuntimeWarning: overflow encountered in multiply" in err
        assert "warnings.warn" not in err  # logged as one record, not printed with the source


@pytest.mark.parametrize("config", ["[load]\nmass = 1e308\n", "gravity = [0, 0, -1e308]\n",
                                    "home_pose = [0, 0, 1e308, 0, 0, 0]\n"])
def test_absurd_values_are_bad_input_without_warnings(tmp_path, capfd, printed_warnings,
                                                      config):
    cfg = tmp_path / "m.toml"
    cfg.write_text(config)
    out = tmp_path / "f.csv"
    code, _, err = run(["allocate", "--method", "minmax", "--config", str(cfg), "--out",
                        str(out)], capfd)
    assert code == 2 and "sample 1:" in one_error_line(err) and not out.exists()


def test_absurd_trajectory_values_are_bad_input_without_warnings(tmp_path, capfd,
                                                                 printed_warnings):
    tr = tmp_path / "t.csv"
    tr.write_text("t,x,y,z,phi_x,phi_y,phi_z\n" + "\n".join(
        f"{0.1 * k},{1e308 if k > 2 else 0},0,0.7776,0,0,0" for k in range(1, 9)) + "\n")
    out = tmp_path / "f.csv"
    code, _, err = run(["allocate", "--method", "mp", "--trajectory", str(tr), "--out",
                        str(out)], capfd)
    assert code == 2 and not out.exists()
    line = one_error_line(err)
    assert "row 3, column 'x'" in line


# ----------------------------------------------------------------------------- options
@pytest.mark.parametrize("argv, option", [
    (["allocate", "--method", "mp", "--solver", "bogus"], "solver"),
    (["allocate", "--method", "minmax", "--solver", "bogus"], "solver"),
    (["allocate", "--method", "penalty", "--horizon", "trajectory", "--solver", "bogus"],
     "solver"),
    (["allocate", "--method", "mp", "--w", "500"], "--w"),
    (["allocate", "--method", "constrained", "--max-mutation", "3", "--w", "5"], "--w"),
    (["allocate", "--method", "minmax", "--horizon", "trajectory"], "--horizon"),
    (["allocate", "--method", "constrained", "--max-mutation", "3", "--horizon", "step"],
     "--horizon"),
    (["allocate", "--method", "penalty", "--seed", "3"], "--seed"),
    (["allocate", "--method", "penalty", "--max-mutation", "3"], "--max-mutation"),
    (["allocate", "--method", "penalty", "--optimizer", "pso", "--solver", "daqp"],
     "--solver"),
    (["allocate", "--method", "penalty", "--optimizer", "pso", "--horizon", "trajectory"],
     "--optimizer"),
    (["allocate", "--method", "penalty", "--w", "1e15"], "--w"),
    (["allocate", "--method", "penalty", "--w", "nan"], "--w"),
    (["allocate", "--method", "constrained", "--max-mutation", "0"], "--max-mutation"),
    (["allocate", "--method", "minmax", "--leg-max-mutation", "0"], "--leg-max-mutation"),
    (["allocate", "--method", "minmax", "--lower", "1,2"], "--lower"),
    (["trajectory", "--samples", "0"], "--samples"),
    (["trajectory", "--samples", "-3"], "--samples"),
    (["trajectory", "--samples", "1"], "--samples"),
    (["search-w", "--max-mutation", "3", "--seed", "2"], "--seed"),
    (["search-w", "--max-mutation", "3", "--dw", "0"], "--dw"),
    (["search-w", "--max-mutation", "3", "--dw", "1e-9"], "dw"),
    (["search-w", "--max-mutation", "-3"], "--max-mutation"),
    (["search-w", "--max-mutation", "3", "--w-max", "-1"], "--w-max"),
    (["cosim", "--method", "minmax", "--w", "5"], "--w"),
    (["cosim", "--forces", "F.csv", "--horizon", "step"], "--horizon"),
    (["cosim", "--forces", "F.csv", "--solver", "daqp"], "--solver"),
    (["cosim", "--drift", "0.01"], "--drift"),
    (["cosim", "--open-loop", "--motion-module", "12"], "--motion-module"),
    (["cosim", "--motion-module", "13"], "--motion-module"),
    (["cosim", "--motion-module", "1x2"], "--motion-module"),
    (["cosim", "--timestep", "0"], "--timestep"),
    (["cosim", "--timestep", "inf"], "--timestep"),
    (["cosim", "--method", "penalty", "--seed", "1"], "--seed"),
    (["cosim", "--method", "mp", "--max-mutation", "4"], "--max-mutation"),
    (["bench", "paper", "--seed", "-1"], "--seed"),
    (["bench", "growth", "--case-timeout", "0"], "--case-timeout"),
    (["bench", "coupling", "--lengths", "1"], "--lengths"),
])
def test_an_option_that_does_not_apply_or_is_invalid_is_bad_input(tmp_path, capfd, argv,
                                                                   option):
    out = tmp_path / ("out.csv" if argv[0] in ("allocate", "trajectory") else "out")
    extra = ["--out", str(out)] if argv[0] != "search-w" else []
    code, text, err = run([*argv, *extra], capfd)
    assert code == 2 and option in one_error_line(err) and text == ""
    assert not out.exists()


def test_unknown_solver_lists_the_valid_names(tmp_path, capfd):
    code, _, err = run(["allocate", "--method", "penalty", "--solver", "bogus", "--out",
                        str(tmp_path / "f.csv")], capfd)
    assert code == 2 and all(name in err for name in ("daqp", "highs", "clarabel"))


@pytest.mark.parametrize("argv", [
    ["--lower", "-3000", "--upper", "3000"],
    ["--lower", ",".join(["-3000"] * 12), "--upper", ",".join(["3e3"] * 12)],
    ["--lower", "-3e3", "--upper", "inf"],
    ["--lower", "-inf", "--upper", "3000"],
])
def test_negative_per_leg_values_work_as_typed(tmp_path, capfd, argv):
    out = tmp_path / "f.csv"
    code, _, err = run(["allocate", "--method", "minmax", *argv, "--out", str(out),
                        "--quiet"], capfd)
    assert code == 0 and err == ""
    ref = tmp_path / "ref.csv"
    eq = [f"{a}={b}" for a, b in zip(argv[::2], argv[1::2], strict=True)]
    assert run(["allocate", "--method", "minmax", *eq, "--out", str(ref), "--quiet"],
               capfd)[0] == 0
    assert out.read_bytes() == ref.read_bytes()


def test_negative_penalty_weight_is_refused_by_its_range(tmp_path, capfd):
    code, _, err = run(["allocate", "--method", "penalty", "--w", "-1e3", "--out",
                        str(tmp_path / "f.csv")], capfd)
    assert code == 2 and "argument --w: must be a finite number >= 0" in one_error_line(err)


@pytest.mark.parametrize("argv, message", [
    (["allocate", "--method", "mp", "--out", "{tmp}/missing/f.csv"], "does not exist"),
    (["allocate", "--method", "mp", "--out", "{tmp}"], "is a folder"),
    (["trajectory", "--out", "{tmp}/missing/t.csv"], "does not exist"),
    (["cosim", "--out", "{tmp}/file.txt"], "not a folder"),
    (["bench", "paper", "--out", "{tmp}/file.txt"], "not a folder"),
])
def test_unusable_output_path_is_bad_input_before_any_work(tmp_path, capfd, argv, message):
    (tmp_path / "file.txt").write_text("keep")
    code, _, err = run([a.format(tmp=tmp_path) for a in argv], capfd)
    assert code == 2 and message in one_error_line(err)
    assert (tmp_path / "file.txt").read_text() == "keep"


# ----------------------------------------------------------------------------- numbering
def test_messages_count_samples_as_the_csv_counts_rows(tmp_path, capfd):
    """Row k of the trajectory file is sample k in every message."""
    tr = tmp_path / "t.csv"
    rows = [f"{0.1 * k},0,0,{0.7776 if k != 5 else 1.5},0,0,0" for k in range(1, 9)]
    tr.write_text("t,x,y,z,phi_x,phi_y,phi_z\n" + "\n".join(rows) + "\n")
    code, _, err = run(["allocate", "--method", "mp", "--trajectory", str(tr), "--out",
                        str(tmp_path / "f.csv")], capfd)
    assert code == 2 and one_error_line(err).startswith("error: sample 5: leg f11_")
    rows[4] = "0.5,0,0,abc,0,0,0"
    tr.write_text("t,x,y,z,phi_x,phi_y,phi_z\n" + "\n".join(rows) + "\n")
    code, _, err = run(["allocate", "--method", "mp", "--trajectory", str(tr), "--out",
                        str(tmp_path / "f.csv")], capfd)
    assert code == 2 and "row 5, column 'z'" in one_error_line(err)


def test_infeasible_bound_is_reported_at_its_row(tmp_path, capfd, paper_problem):
    H = paper_problem("1x2").least_norm
    cap = float(np.abs(H).max(axis=1)[0]) * 0.5  # the first sample cannot be served
    code, _, err = run(["allocate", "--method", "minmax", "--lower", f"{-cap}", "--upper",
                        f"{cap}", "--out", str(tmp_path / "f.csv")], capfd)
    assert code == 3 and "first at sample 1," in one_error_line(err)


def test_wide_layout_labels_in_the_force_file(tmp_path, capfd):
    out = tmp_path / "f.csv"
    code, _, _ = run(["allocate", "--modules", "1x10", "--method", "mp", "--out", str(out),
                      "--quiet"], capfd)
    header = out.read_text().splitlines()[0].split(",")
    assert code == 0 and header[1] == "f1.1_1" and header[-1] == "f1.10_6"
    assert len(set(header)) == len(header) == 61


def test_model_json_names_wide_modules_unambiguously(capfd):
    code, out, _ = run(["model", "--modules", "11x1"], capfd)
    names = [b["name"] for b in json.loads(out)["bodies"]]
    assert code == 0 and "module_platform_11.1" in names and len(set(names)) == len(names)


# ----------------------------------------------------------------------------- file modes
def test_written_files_honour_the_umask(tmp_path, capfd, umask_027):
    traj = tmp_path / "t.csv"
    forces = tmp_path / "f.csv"
    assert run(["trajectory", "--out", str(traj), "--samples", "10"], capfd)[0] == 0
    assert run(["allocate", "--method", "mp", "--trajectory", str(traj), "--out",
                str(forces), "--quiet"], capfd)[0] == 0
    for path in (traj, forces):
        assert (path.stat().st_mode & 0o777) == 0o640, oct(path.stat().st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.csv", "t.csv"]  # no temp file


def test_a_replaced_file_keeps_its_mode(tmp_path, capfd):
    out = tmp_path / "t.csv"
    out.write_text("old")
    out.chmod(0o600)
    assert run(["trajectory", "--out", str(out), "--samples", "5"], capfd)[0] == 0
    assert (out.stat().st_mode & 0o777) == 0o600 and out.read_text().startswith("t,")


def test_atomic_writers_honour_the_umask(tmp_path, umask_027):
    from dynamics.cosim_report import _write_json
    from dynamics.textfile import write_text_atomic
    from dynamics.trajectory import write_csv_atomic

    write_csv_atomic(tmp_path / "a.csv", ["t"], np.zeros((2, 1)))
    _write_json(tmp_path / "b.json", {"x": 1})
    write_text_atomic(tmp_path / "c.txt", "text\n")
    for name in ("a.csv", "b.json", "c.txt"):
        assert ((tmp_path / name).stat().st_mode & 0o777) == 0o640, name
    os.umask(0o002)
    write_csv_atomic(tmp_path / "d.csv", ["t"], np.zeros((2, 1)))
    assert ((tmp_path / "d.csv").stat().st_mode & 0o777) == 0o664


def test_atomic_write_leaves_nothing_on_error(tmp_path):
    from dynamics.textfile import write_text_atomic

    def fail(fh):
        fh.write("partial")
        raise RuntimeError("stop")

    with pytest.raises(RuntimeError):
        write_text_atomic(tmp_path / "x.csv", fail)
    assert list(tmp_path.iterdir()) == []


def test_a_write_failure_names_the_file_not_the_temporary(tmp_path, monkeypatch):
    import tempfile

    from dynamics.textfile import write_text_atomic

    def refuse(**kw):
        raise PermissionError(13, "Permission denied", str(tmp_path / ".x.csv.abc.tmp"))

    monkeypatch.setattr(tempfile, "mkstemp", refuse)
    with pytest.raises(OSError, match=rf"^cannot write {tmp_path / 'x.csv'}: Permission denied$"):
        write_text_atomic(tmp_path / "x.csv", "text")


@pytest.mark.parametrize("argv, msg", [
    (["--method", "minmax", "--gap", "1e-3"],
     "--gap applies to --method penalty --horizon trajectory"),
    (["--method", "penalty", "--w", "500", "--gap", "1e-3"], "--gap applies to"),
    (["--method", "penalty", "--w", "500", "--horizon", "trajectory", "--gap", "1e-9"],
     "gap: must be a number in [1e-07, 1)"),
])
def test_gap_option_is_refused_where_it_does_not_apply(tmp_path, capfd, argv, msg):
    out = tmp_path / "f.csv"
    code, _, err = run(["allocate", "--modules", "1x2", *argv, "--out", str(out)], capfd)
    assert code == 2
    assert msg in one_error_line(err)
    assert not out.exists()
