"""The command line: outputs, exit codes, one-line errors, no partial files."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dynamics import paper_model, read_trajectory_csv
from mcpm_cli.main import main


def run(argv, capsys):
    code = main(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_model_json_matches_spec(capsys):
    code, out, _ = run(["model", "--modules", "2x2", "--json"], capsys)
    assert code == 0
    d = json.loads(out)
    assert d["gravity"] == [0.0, 0.0, -10.0]
    assert len(d["home_pose"]) == 6
    names = [b["name"] for b in d["bodies"]]
    assert names[:2] == ["load", "platform"] and len(names) == 6
    assert len(d["legs"]) == 24
    leg = d["legs"][6]
    assert leg["module"] == [1, 2] and leg["k"] == 1
    # a is in {O}: module 12's origin is at x = +0.255 for 2 columns
    assert leg["a"][0] == pytest.approx(0.255 - 0.1488)
    # b in {P}, relative to P: home length is 0.5727 m
    b_world = np.array(leg["b"]) + [0, 0, 0.7776]
    assert np.linalg.norm(b_world - leg["a"]) == pytest.approx(0.57275, abs=1e-4)
    # the plate rule: mass = 7730 * 0.0417 * (0.839) * (0.380 + 0.51) for 2x2
    assert d["bodies"][1]["mass"] == pytest.approx(7730 * 0.0417 * 0.839 * 0.89)
    assert d["bodies"][0]["com"] == pytest.approx([0, 0, 0.2])


def test_config_override_and_unknown_key(tmp_path, capsys):
    cfg = tmp_path / "m.toml"
    cfg.write_text("[layout]\nrows = 2\ncols = 3\n[load]\nmass = 500.0\n")
    code, out, _ = run(["model", "--config", str(cfg), "--json"], capsys)
    d = json.loads(out)
    assert code == 0 and len(d["legs"]) == 36 and d["bodies"][0]["mass"] == 500.0
    cfg.write_text("[load]\nmas = 500.0\n")
    code, out, err = run(["model", "--config", str(cfg), "--json"], capsys)
    assert code == 2 and out == ""
    assert err.startswith(f"error: {cfg}: load.mas: unknown key") and err.count("\n") == 1


def test_trajectory_roundtrip(tmp_path, capsys):
    out = tmp_path / "t.csv"
    assert run(["trajectory", "--out", str(out)], capsys)[0] == 0
    tr = read_trajectory_csv(out)
    assert len(tr) == 628 and tr.t[0] == pytest.approx(0.1)
    assert tr.q[:, 2] == pytest.approx(0.778 + 0.003 * np.sin(0.1 * tr.t))
    # pose only: derivatives come back from the spline
    out2 = tmp_path / "p.csv"
    run(["trajectory", "--out", str(out2), "--no-derivatives"], capsys)
    tr2 = read_trajectory_csv(out2)
    np.testing.assert_allclose(tr2.qd[5:-5], tr.qd[5:-5], atol=1e-7)


@pytest.mark.parametrize("args", [["--method", "mp"], ["--method", "minmax"],
                                  ["--method", "penalty", "--w", "500"]])
def test_allocate_writes_force_file(tmp_path, capsys, args):
    out = tmp_path / "f.csv"
    code, text, _ = run(["allocate", "--modules", "1x2", *args, "--out", str(out)], capsys)
    assert code == 0 and "H " in text and "gap" in text
    header = out.read_text().splitlines()[0].split(",")
    assert header[:3] == ["t", "f11_1", "f11_2"] and header[-1] == "f12_6" and len(header) == 13
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    assert data.shape == (628, 13)


@pytest.mark.parametrize("argv, code, msg", [
    (["allocate", "--method", "penalty", "--w", "-1"], 2, "w: must be"),
    (["allocate", "--method", "constrained"], 2, "--max-mutation"),
    (["allocate", "--method", "penalty", "--modules", "0x2"], 2, "layout"),
    (["allocate", "--method", "penalty", "--w", "10", "--lower", "0", "--upper", "10"], 3,
     "infeasible"),
])
def test_allocate_errors(tmp_path, capsys, argv, code, msg):
    out = tmp_path / "f.csv"
    got, _, err = run([*argv, "--out", str(out)], capsys)
    assert got == code
    assert err.startswith("error:") and msg in err and err.count("\n") == 1
    assert not out.exists()


def test_bad_trajectory_file_exit_2(tmp_path, capsys):
    tr = tmp_path / "t.csv"
    tr.write_text("t,x,y,z,phi_x,phi_y,phi_z\n0.1,0,0,0.7776,0,0,0\n0.2,0,0,abc,0,0,0\n")
    out = tmp_path / "f.csv"
    code, _, err = run(["allocate", "--method", "mp", "--trajectory", str(tr), "--out",
                        str(out)], capsys)
    assert code == 2 and "row 2" in err and "'z'" in err and not out.exists()


def test_paper_model_matches_table_2():
    m = paper_model("1x2")
    assert m.platform.mass == 103.5
    assert m.n_legs == 12


@pytest.mark.slow
def test_ctrl_c_exits_130_with_one_line_and_no_file(tmp_path):
    """SIGINT during a long trajectory allocation (2 x 2, 20,000 samples, both stages in
    threads): exit 130 without finishing the solve, one ``error:`` line, no force file."""
    import signal
    import subprocess
    import sys
    import time

    from mcpm_cli.main import main

    traj = tmp_path / "t.csv"
    assert main(["trajectory", "--samples", "20000", "--out", str(traj)]) == 0
    out = tmp_path / "f.csv"
    proc = subprocess.Popen([sys.executable, "-m", "mcpm_cli.main", "allocate", "--modules",
                             "2x2", "--trajectory", str(traj), "--method", "penalty", "--w",
                             "500", "--horizon", "trajectory", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            # a child of a shell job that ignores SIGINT would inherit that
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    time.sleep(6.0)  # well inside stage 1 (the whole solve takes about a minute)
    assert proc.poll() is None
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)  # the solve itself would run on for about a minute
    assert proc.returncode == 130
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert lines[-1] == "error: interrupted", err  # after the solve's progress lines, if any
    assert all(ln.startswith(("INFO allocator.progress: ", "note: ")) for ln in lines[:-1]), err
    assert not any("done in" in ln for ln in lines), err  # an interrupted run did not finish
    assert not out.exists() and not list(tmp_path.glob("*.tmp"))


@pytest.mark.slow
def test_first_run_after_install_says_it_compiles_the_kernels_once(tmp_path):
    """With an empty numba cache the first trajectory allocation says, in one line, that it
    compiles the kernels; the next one, with the cache filled, says nothing."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba-cache")}
    argv = [sys.executable, "-m", "mcpm_cli.main", "allocate", "--method", "penalty", "--w",
            "500", "--horizon", "trajectory", "--quiet", "--out", str(tmp_path / "f.csv")]
    first = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=600)
    second = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=600)
    assert first.returncode == 0 and second.returncode == 0, first.stderr
    notes = [ln for ln in first.stderr.splitlines() if "compiling" in ln]
    assert len(notes) == 1 and notes[0].startswith("note: compiling the interior-point kernels")
    assert "compiling" not in second.stderr
