"""Input files as common tools export them, and files that are no text at all: the trajectory
CSV, the TOML model file and the force CSV read the same with CRLF, a byte-order mark or
trailing blank lines, and an unreadable file is a bad-input error naming it."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from dynamics import (
    ConfigError,
    PoseError,
    Trajectory,
    TrajectoryError,
    inverse_dynamics,
    load_config,
    paper_model,
    paper_trajectory,
    read_trajectory_csv,
    write_trajectory_csv,
)
from dynamics.errors import ForceFileError, NonFiniteError
from dynamics.forcefile import read_force_csv
from dynamics.model import parse_module
from dynamics.trajectory import write_csv_atomic


def _variants(text: str) -> dict[str, bytes]:
    """The same CSV as other tools write it."""
    return {
        "crlf": text.replace("\n", "\r\n").encode(),
        "bom": b"\xef\xbb\xbf" + text.encode(),
        "trailing blank lines": (text + "\n\n   \n").encode(),
        "all three": b"\xef\xbb\xbf" + (text + "\n\n").replace("\n", "\r\n").encode(),
        "cr": text.replace("\n", "\r").encode(),
    }


BINARY = {
    "binary": bytes(range(256)) * 4,
    "latin-1": "t,x,y,z,phi_x,phi_y,phi_z\n# température µ\n".encode("latin-1"),
    "utf-16": "t,x,y,z,phi_x,phi_y,phi_z\n".encode("utf-16"),
}


UNREADABLE = "(a binary file|not UTF-8 text|UTF-16 text)"


@pytest.fixture
def trajectory_text(tmp_path):
    path = tmp_path / "plain.csv"
    write_trajectory_csv(paper_trajectory(n_samples=20), path, derivatives=False)
    return path.read_text()


@pytest.mark.parametrize("variant", list(_variants("x")))
def test_trajectory_csv_variants_read_like_the_plain_file(tmp_path, trajectory_text, variant):
    plain = read_trajectory_csv(tmp_path / "plain.csv")
    path = tmp_path / f"{variant}.csv"
    path.write_bytes(_variants(trajectory_text)[variant])
    got = read_trajectory_csv(path)
    np.testing.assert_array_equal(got.t, plain.t)
    np.testing.assert_array_equal(got.q, plain.q)
    np.testing.assert_array_equal(got.qd, plain.qd)


@pytest.mark.parametrize("kind", list(BINARY))
def test_undecodable_trajectory_is_an_error_naming_the_file(tmp_path, kind):
    path = tmp_path / f"{kind}.csv"
    path.write_bytes(BINARY[kind])
    with pytest.raises(TrajectoryError, match=rf"^{path}: {UNREADABLE}"):
        read_trajectory_csv(path)


def test_blank_line_inside_the_data_names_its_row(tmp_path, trajectory_text):
    lines = trajectory_text.splitlines()
    path = tmp_path / "gap.csv"
    path.write_text("\n".join([*lines[:4], "", *lines[4:]]) + "\n")
    with pytest.raises(TrajectoryError, match="row 4: empty line inside the data"):
        read_trajectory_csv(path)


def test_toml_with_bom_and_crlf_reads_like_the_plain_file(tmp_path):
    path = tmp_path / "m.toml"
    path.write_bytes(b"\xef\xbb\xbf[load]\r\nmass = 500.0\r\n")
    assert load_config(path).load.mass == 500.0


@pytest.mark.parametrize("kind", list(BINARY))
def test_undecodable_toml_is_a_config_error_naming_the_file(tmp_path, kind):
    path = tmp_path / f"{kind}.toml"
    path.write_bytes(BINARY[kind])
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert info.value.key == str(path)
    assert "binary" in str(info.value) or "UTF-8" in str(info.value)
    assert str(path) in str(info.value)


def _force_file(tmp_path, model, traj):
    F = np.arange(len(traj) * model.n_legs, dtype=float).reshape(len(traj), -1)
    path = tmp_path / "plain_forces.csv"
    write_csv_atomic(path, ["t", *model.leg_labels], np.column_stack([traj.t, F]))
    return path, F


@pytest.mark.parametrize("variant", list(_variants("x")))
def test_force_csv_variants_read_like_the_plain_file(tmp_path, variant):
    model, traj = paper_model("1x2"), paper_trajectory(n_samples=12)
    plain, F = _force_file(tmp_path, model, traj)
    path = tmp_path / f"{variant}.csv"
    path.write_bytes(_variants(plain.read_text())[variant])
    np.testing.assert_array_equal(read_force_csv(path, model.leg_labels, traj.t), F)


@pytest.mark.parametrize("kind", list(BINARY))
def test_undecodable_force_file_is_an_error_naming_the_file(tmp_path, kind):
    path = tmp_path / f"{kind}.csv"
    path.write_bytes(BINARY[kind])
    model = paper_model("1x2")
    with pytest.raises(ForceFileError, match=rf"^{path}: {UNREADABLE}"):
        read_force_csv(path, model.leg_labels, paper_trajectory(n_samples=5).t)


# ----------------------------------------------------------------------------- labels
def test_leg_labels_are_unambiguous_on_every_layout():
    assert paper_model("2x2").leg_labels[:7] == ["f11_1", "f11_2", "f11_3", "f11_4", "f11_5",
                                                 "f11_6", "f12_1"]
    assert paper_model("9x9").leg_labels[-1] == "f99_6"
    wide = paper_model((1, 11))
    assert wide.leg_labels[6 * 9] == "f1.10_1" and wide.leg_labels[-1] == "f1.11_6"
    tall = paper_model((11, 1))
    assert tall.leg_labels[6 * 10] == "f11.1_1"
    for layout in ((1, 11), (11, 1), (10, 10), (2, 12)):
        labels = paper_model(layout).leg_labels
        assert len(set(labels)) == len(labels)
        names = [b.name for b in paper_model(layout).bodies]
        assert len(set(names)) == len(names)


@pytest.mark.parametrize("text, ij", [("12", (1, 2)), ("1.10", (1, 10)), ("1,10", (1, 10)),
                                      (" 11.1 ", (11, 1)), ("3.4", (3, 4))])
def test_module_names_parse(text, ij):
    assert parse_module(text) == ij


@pytest.mark.parametrize("text", ["1x2", "123", "1.", ".1", "0.3", "a.b", "1.2.3", ""])
def test_bad_module_names_are_errors(text):
    with pytest.raises(ConfigError, match="module"):
        parse_module(text)


def test_wide_layout_force_file_round_trip(tmp_path):
    model, traj = paper_model((1, 10)), paper_trajectory(n_samples=5)
    path, F = _force_file(tmp_path, model, traj)
    assert "f1.10_6" in path.read_text().splitlines()[0].split(",")
    np.testing.assert_array_equal(read_force_csv(path, model.leg_labels, traj.t), F)
    with pytest.raises(ForceFileError, match="another layout"):
        read_force_csv(path, paper_model((1, 10)).with_layout(10, 1).leg_labels, traj.t)


# ----------------------------------------------------------------------------- magnitudes
def _absurd(column: int, value: float, n: int = 8):
    t = 0.1 * np.arange(1, n + 1)
    q = np.tile([0.0, 0.0, 0.7776, 0.0, 0.0, 0.0], (n, 1))
    q[2:, column] = value
    return t, q


@pytest.mark.parametrize("column", [0, 2])
def test_absurd_pose_is_a_pose_error_without_warnings(column):
    from dynamics import from_samples

    t, q = _absurd(column, 1e308)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises((PoseError, TrajectoryError), match=r"sample 3|row \d"):
            inverse_dynamics(paper_model("1x2"), from_samples(t, q))


def test_overflowing_rates_are_a_non_finite_error_naming_the_sample():
    base = paper_trajectory(n_samples=5)
    qd = base.qd.copy()
    qd[3, 3] = 1e200  # finite, but its square overflows
    traj = Trajectory(base.t, base.q, qd, base.qdd)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(NonFiniteError, match=r"^sample 4: the leg velocities") as info:
            inverse_dynamics(paper_model("1x2"), traj)
    assert info.value.sample == 3


@pytest.mark.parametrize("data", [{"load": {"mass": 1e308}}, {"gravity": [0, 0, -1e308]},
                                  {"module": {"platform_center": [0, 0, 1e308]}}])
def test_overflowing_model_is_a_non_finite_error(data):
    from dynamics import model_from_dict

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(NonFiniteError, match="sample 1: the wrench b_t is not finite"):
            inverse_dynamics(model_from_dict(data), paper_trajectory(n_samples=4))


def test_spline_overflow_names_the_row(tmp_path):
    path = tmp_path / "t.csv"
    rows = [f"{1e-300 * k!r},0,0,0.7776,{1e-3 * k},0,0" for k in range(1, 7)]
    path.write_text("t,x,y,z,phi_x,phi_y,phi_z\n" + "\n".join(rows) + "\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(TrajectoryError, match=rf"^{path}: row 1, column 'dphi_x'"):
            read_trajectory_csv(path)


@pytest.mark.parametrize("convert", [lambda a: a + 0j, lambda a: a.astype(str)],
                         ids=["complex", "strings"])
def test_trajectory_arrays_must_be_real(convert):
    from dynamics import from_samples

    base = paper_trajectory(n_samples=6)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(TrajectoryError, match="q must hold real numbers"):
            Trajectory(base.t, convert(base.q), base.qd, base.qdd)
        with pytest.raises(TrajectoryError, match="t must hold real numbers"):
            from_samples(convert(base.t), base.q)
