"""The TOML study file: the inputs of a fault or a sizing study in one file.

Every key is optional; a key given on the command line overrides the file's. Paths are
relative to the study file's folder. docs/studies.md has an example::

    [faults]
    modules = "2x2"                 # layout M x N
    config = "model.toml"           # model overrides (docs/conventions.md)
    trajectory = "trajectory.csv"   # default: the paper's Eq. (27)
    samples = 628                   # resample the trajectory to N samples
    lower = -3000.0                 # [N], a number or one per leg
    upper = 3000.0
    methods = ["minmax", "constrained"]   # minmax always; penalty, constrained on request
    w = 500.0                       # penalty weight
    horizon = "trajectory"          # penalty horizon: trajectory or step
    max_mutation = 3.0              # K [N] of the constrained form
    kinds = ["leg", "module"]       # which failures
    capacity = true                 # also each case's capacity margin

    [sizing]
    config = "model.toml"
    trajectory = "trajectory.csv"
    samples = 628
    layouts = ["1x2", "2x2", "2x3"]
    payload_kg = [500.0, 1000.0, 1500.0]
    speed = [1.0, 10.0]
    max_mutation = [3.0, 10.0]
    rating = 2000.0                 # actuator rating [N]

    [engine]
    workers = 2                     # embedded cluster size (at most the cores)
    scheduler = "tcp://10.0.0.5:8786"
    connect_timeout = 5.0           # [s] for the scheduler to connect, and to answer

A wrong key, type or value raises :class:`StudyFileError` naming the file and the dotted key.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

__all__ = ["StudyFileError", "load_study_file", "SCHEMA"]


class StudyFileError(ValueError):
    """A study file that cannot be read or holds a wrong key or value; the message names the
    file and the dotted key."""


def _str(v):
    return isinstance(v, str)


def _num(v):
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _pos_int(v):
    return isinstance(v, int) and not isinstance(v, bool) and v >= 2


def _bound(v):
    return _num(v) or (isinstance(v, list) and bool(v) and all(_num(x) for x in v))


def _list_of(check):
    return lambda v: isinstance(v, list) and bool(v) and all(check(x) for x in v)


_PATH = (_str, "a path (string)")
SCHEMA = {
    "faults": {
        "modules": (_str, "a layout such as \"2x2\""), "config": _PATH, "trajectory": _PATH,
        "samples": (_pos_int, "an integer >= 2"),
        "lower": (_bound, "a number or a list of numbers [N]"),
        "upper": (_bound, "a number or a list of numbers [N]"),
        "methods": (_list_of(_str), "a list of method names"),
        "w": (lambda v: _num(v) and v >= 0, "a number >= 0"),
        "horizon": (lambda v: v in ("trajectory", "step"), "\"trajectory\" or \"step\""),
        "max_mutation": (lambda v: _num(v) and v > 0, "a number > 0 [N]"),
        "kinds": (_list_of(lambda x: x in ("leg", "module")), "a list of \"leg\", \"module\""),
        "capacity": (lambda v: isinstance(v, bool), "true or false"),
    },
    "sizing": {
        "config": _PATH, "trajectory": _PATH, "samples": (_pos_int, "an integer >= 2"),
        "layouts": (_list_of(_str), "a list of layouts such as [\"1x2\", \"2x2\"]"),
        "payload_kg": (_list_of(lambda x: _num(x) and x >= 0), "a list of masses >= 0 [kg]"),
        "speed": (_list_of(lambda x: _num(x) and x > 0), "a list of speed factors > 0"),
        "max_mutation": (_list_of(lambda x: _num(x) and x > 0), "a list of K > 0 [N]"),
        "rating": (lambda v: _num(v) and v > 0, "a number > 0 [N]"),
    },
    "engine": {
        "workers": (lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 1,
                    "an integer >= 1"),
        "scheduler": (_str, "a scheduler address such as \"tcp://host:8786\""),
        "connect_timeout": (lambda v: _num(v) and v > 0, "a number of seconds > 0"),
    },
}
"""Sections, keys, their checks and what they must be."""
_PATHS = ("config", "trajectory")


def load_study_file(path) -> dict:
    """Read and check a study file; returns ``{section: {key: value}}`` with paths resolved
    against the file's folder.

    Raises
    ------
    StudyFileError
        The file cannot be read, is not UTF-8 TOML, or holds an unknown section or key or a
        value of the wrong type; the message names the file and the dotted key.
    """
    from dynamics.textfile import read_text

    path = Path(path)
    # a regular file within the size limit, read in chunks (Ctrl-C works), UTF-8 without NUL
    text = read_text(path, lambda why: StudyFileError(f"{path}: {why}"), what="a study file")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise StudyFileError(f"{path}: malformed TOML: {err}") from err
    out = {}
    for section, body in data.items():
        if section not in SCHEMA:
            raise StudyFileError(f"{path}: {section}: unknown section; one of "
                                 f"{', '.join(SCHEMA)}")
        if not isinstance(body, dict):
            raise StudyFileError(f"{path}: {section}: expected a table [{section}]")
        keys = SCHEMA[section]
        for key, value in body.items():
            if key not in keys:
                raise StudyFileError(f"{path}: {section}.{key}: unknown key; one of "
                                     f"{', '.join(keys)}")
            check, what = keys[key]
            if not check(value):
                raise StudyFileError(f"{path}: {section}.{key}: must be {what}, got "
                                     f"{value!r}")
        resolved = dict(body)
        for key in _PATHS:
            if key in resolved:
                resolved[key] = str(path.parent / resolved[key])
        out[section] = resolved
    return out
