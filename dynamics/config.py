"""Model configuration: TOML in (every parameter overridable), JSON-ready dict out.

TOML schema (every key optional; defaults are the paper's values, docs/conventions.md)::

    gravity = [0.0, 0.0, -10.0]            # m/s^2
    home_pose = [0, 0, 0.7776, 0, 0, 0]    # m, rad
    [layout]   rows = 2, cols = 2, pitch = 0.51
    [load]     mass = 1000.0, com = [0, 0, 0.2], inertia = [43.4, 36.5, 58.3]
    [platform] mass = ..., com = ..., inertia = ...  # default: Table 2 (1x2) or plate rule
    [module]   a = [[x, y, z] x 6], b = [[x, y, z] x 6], platform_center = [0, 0, 0.7288],
               platform_mass = 30.68, platform_inertia = [0.404, 0.404, 0.779]
    [leg]      l1 = 0.1495, l2 = 0.1221, cylinder_mass = 3.089,
               cylinder_inertia = [0.0413, 0.0414, 0.002], piston_mass = 1.825,
               piston_inertia = [0.0147, 0.0150, 0.001], min_length = 0.30, max_length = 0.85
    [checks]   max_condition = 1e4, moment_scale = 0.5

``com`` of load and platform is in ``{P}`` relative to ``P``; inertias are 3 diagonal entries or
a 3x3 matrix about the centroid (``{P}`` axes; leg bodies in ``{A}`` axes). Unknown keys, wrong
types (a boolean, a string or a date where a number is expected; an integer is a number),
wrong shapes and non-physical values raise :class:`ConfigError` naming the key.
"""

from __future__ import annotations

import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np

from .errors import ConfigError
from .model import MCPM, LegUnit, ModuleUnit, RigidBody, _inertia, _mass, _positive, _vec
from .textfile import read_text

__all__ = ["load_config", "model_from_dict", "model_to_dict", "CONFIG_MAX_BYTES"]

_SCHEMA = {
    "gravity": None,
    "home_pose": None,
    "layout": {"rows", "cols", "pitch"},
    "load": {"mass", "com", "inertia"},
    "platform": {"mass", "com", "inertia"},
    "module": {"a", "b", "platform_center", "platform_mass", "platform_inertia"},
    "leg": {"l1", "l2", "cylinder_mass", "cylinder_inertia", "piston_mass", "piston_inertia",
            "min_length", "max_length"},
    "checks": {"max_condition", "moment_scale"},
}


def _check_keys(data: dict) -> None:
    for key, value in data.items():
        if key not in _SCHEMA:
            raise ConfigError(key, f"unknown key (known: {', '.join(sorted(_SCHEMA))})")
        sub = _SCHEMA[key]
        if sub is None:
            if isinstance(value, dict):
                raise ConfigError(key, "expected a list of numbers, got a table")
            continue
        if not isinstance(value, dict):
            raise ConfigError(key, "expected a table")
        for k in value:
            if k not in sub:
                raise ConfigError(f"{key}.{k}", f"unknown key (known: {', '.join(sorted(sub))})")


CONFIG_MAX_BYTES = 16 * 2**20
"""Size limit of a TOML model file (16 MiB)."""


def _type_name(value) -> str:
    """The TOML type of ``value``, for messages."""
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return "an array"
    return f"a {type(value).__name__}"


def _number(key: str, value) -> float | int:
    """``value`` if it is a TOML integer or float; a boolean, a string, a date or a table
    raises :class:`ConfigError` naming ``key``."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        shown = str(value).lower() if isinstance(value, bool) else repr(value)
        raise ConfigError(key, f"expected a number, got {shown} ({_type_name(value)})")
    return value


def _numbers(key: str, value):
    """``value`` if it is a number or (nested) arrays of numbers; any other element raises
    :class:`ConfigError` naming ``key`` and the element's position."""
    def check(v, where):
        if isinstance(v, list):
            for i, item in enumerate(v):
                check(item, [*where, i])
            return
        if isinstance(v, bool) or not isinstance(v, int | float):
            shown = str(v).lower() if isinstance(v, bool) else repr(v)
            at = "".join(f"[{i}]" for i in where)
            what = f"element {at}" if where else "value"
            raise ConfigError(key, f"expected numbers, got {shown} ({_type_name(v)}) as "
                                   f"{what}")

    check(value, [])
    return value


def _int(key: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ConfigError(key, f"must be an integer >= 1, got {value!r}")
    return value


def _array(key: str, value, shape) -> np.ndarray:
    _numbers(key, value)
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as err:
        raise ConfigError(key, f"expected numbers of shape {shape}") from err
    if arr.shape != shape or not np.isfinite(arr).all():
        raise ConfigError(key, f"expected finite numbers of shape {shape}, got {arr.shape}")
    return arr


def _pos(key: str, value) -> float:
    """A number ``> 0`` (strictly typed)."""
    return _positive(key, _number(key, value))


def _vector(key: str, value, n: int = 3) -> np.ndarray:
    """``n`` numbers (strictly typed)."""
    return _vec(key, _numbers(key, value), n)


def _body(section: str, data: dict, default: RigidBody) -> RigidBody:
    mass = (_mass(f"{section}.mass", _number(f"{section}.mass", data["mass"]))
            if "mass" in data else default.mass)
    com = _vector(f"{section}.com", data["com"]) if "com" in data else default.com
    inertia = (_inertia(f"{section}.inertia", _numbers(f"{section}.inertia", data["inertia"]))
               if "inertia" in data else default.inertia)
    return RigidBody(default.name, mass, com, inertia)


def model_from_dict(data: dict, layout: tuple[int, int] | None = None) -> MCPM:
    """Build an :class:`MCPM` from a configuration mapping (the parsed TOML).

    ``layout`` (``(M, N)``, e.g. from ``--modules``) overrides ``[layout]``.
    """
    _check_keys(data)
    lay = data.get("layout", {})
    rows = _int("layout.rows", lay["rows"]) if "rows" in lay else 1
    cols = _int("layout.cols", lay["cols"]) if "cols" in lay else 2
    if layout is not None:
        rows, cols = layout
    base = MCPM(rows=rows, cols=cols)
    pitch = _pos("layout.pitch", lay["pitch"]) if "pitch" in lay else base.pitch

    lg = data.get("leg", {})
    dl = base.module.leg
    cyl = _body("leg.cylinder", {k[9:]: v for k, v in lg.items() if k.startswith("cylinder_")},
                dl.cylinder)
    pis = _body("leg.piston", {k[7:]: v for k, v in lg.items() if k.startswith("piston_")},
                dl.piston)
    leg = LegUnit(
        l1=_pos("leg.l1", lg["l1"]) if "l1" in lg else dl.l1,
        l2=_pos("leg.l2", lg["l2"]) if "l2" in lg else dl.l2,
        cylinder=cyl, piston=pis,
        min_length=_pos("leg.min_length", lg["min_length"]) if "min_length" in lg
        else dl.min_length,
        max_length=_pos("leg.max_length", lg["max_length"]) if "max_length" in lg
        else dl.max_length,
    )
    md = data.get("module", {})
    dm = base.module
    mplat = _body("module.platform", {k[9:]: v for k, v in md.items()
                                      if k.startswith("platform_") and k != "platform_center"},
                  dm.platform)
    module = ModuleUnit(
        a=_array("module.a", md["a"], (6, 3)) if "a" in md else dm.a,
        b=_array("module.b", md["b"], (6, 3)) if "b" in md else dm.b,
        platform_center=_vector("module.platform_center", md["platform_center"])
        if "platform_center" in md else dm.platform_center,
        platform=mplat, leg=leg,
    )
    load = _body("load", data.get("load", {}), base.load)
    platform = _body("platform", data.get("platform", {}), base.platform)
    ck = data.get("checks", {})
    model = replace(
        base, pitch=pitch, module=module, load=load, platform=platform,
        gravity=_vector("gravity", data["gravity"]) if "gravity" in data else base.gravity,
        home_pose=_vector("home_pose", data["home_pose"], 6) if "home_pose" in data
        else base.home_pose,
        max_condition=_pos("checks.max_condition", ck["max_condition"])
        if "max_condition" in ck else base.max_condition,
        moment_scale=_pos("checks.moment_scale", ck["moment_scale"])
        if "moment_scale" in ck else base.moment_scale,
    )
    with np.errstate(over="ignore", invalid="ignore"):
        L = np.linalg.norm(model.module.b - model.module.a, axis=1)
    for k, length in enumerate(L):
        if not leg.min_length <= length <= leg.max_length:
            raise ConfigError("module.b", f"leg {k + 1} has home length {length:.6g} m outside "
                              f"the stroke [{leg.min_length:g}, {leg.max_length:g}] m")
    return model


def load_config(path: str | Path | None, layout: tuple[int, int] | None = None) -> MCPM:
    """Read a TOML model file (``None``: the paper's model) for an optional ``(M, N)``.

    The file is UTF-8 text, with or without a byte-order mark, read from a regular file only
    and up to :data:`CONFIG_MAX_BYTES`; an unreadable, binary or undecodable file raises
    :class:`ConfigError` naming it (``key`` is the file). An error of a value names the
    file and the dotted key (``key`` is the dotted key).
    """
    if path is None:
        return model_from_dict({}, layout)
    path = Path(path)
    text = read_text(path, lambda why: ConfigError(str(path), why), CONFIG_MAX_BYTES,
                     "a model file")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(str(path), f"malformed TOML: {err}") from err
    try:
        return model_from_dict(data, layout)
    except ConfigError as err:
        located = ConfigError(err.key, str(err).removeprefix(f"{err.key}: "))
        located.args = (f"{path}: {err}",)
        raise located from err


def model_to_dict(model: MCPM) -> dict:
    """The resolved model as plain JSON-ready data (docs/conventions.md)."""
    def body(bd: RigidBody) -> dict:
        return {"name": bd.name, "mass": bd.mass, "com": bd.com.tolist(),
                "inertia": bd.inertia.tolist()}

    leg = model.module.leg
    legs = []
    a, b = model.base_joints, model.platform_joints
    for idx, (i, j) in enumerate(m for m in model.module_indices for _ in range(6)):
        legs.append({
            "module": [i, j], "k": idx % 6 + 1, "a": a[idx].tolist(), "b": b[idx].tolist(),
            "l1": leg.l1, "l2": leg.l2,
            "cylinder": {"mass": leg.cylinder.mass, "inertia": leg.cylinder.inertia.tolist()},
            "piston": {"mass": leg.piston.mass, "inertia": leg.piston.inertia.tolist()},
        })
    return {
        "layout": {"rows": model.rows, "cols": model.cols, "pitch": model.pitch},
        "gravity": model.gravity.tolist(),
        "home_pose": model.home_pose.tolist(),
        "bodies": [body(bd) for bd in model.bodies],
        "legs": legs,
        "stroke": [leg.min_length, leg.max_length],
        "checks": {"max_condition": model.max_condition, "moment_scale": model.moment_scale},
    }
