r"""The MCPM model: rigid bodies, legs, module units and the assembled manipulator.

Frames and conventions (``docs/conventions.md``, SI units, z up):

* ``{O}`` base frame; module base frames ``{O_ij}`` parallel to it, at
  ``(x_j, y_i, 0)`` with ``x_j = (j - (N+1)/2) pitch``, ``y_i = (i - (M+1)/2) pitch``.
* ``{P}`` integrated moving platform frame at its centre ``P``; home pose
  ``P = (0, 0, 0.7776)``, no rotation.
* Pose ``q = (x, y, z, phi_x, phi_y, phi_z)``, ``R = Rz(phi_z) Ry(phi_y) Rx(phi_x)``.
* Forces are ordered module row-major (11, 12, ..., 1N, 21, ...), legs k = 1..6 within;
  module names are ``ij`` up to 9 x 9 and ``i.j`` when a dimension is 10 or more.

Everything above the legs (load, integrated platform, module platforms) is one rigid body;
its parts are kept separate here (:attr:`MCPM.bodies`) so that the model can be exported.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .errors import ConfigError
from .resources import check_memory, model_memory

__all__ = [
    "RigidBody",
    "LegUnit",
    "ModuleUnit",
    "MCPM",
    "paper_module",
    "paper_model",
    "plate_platform",
    "parse_layout",
    "parse_module",
]

# ------------------------------------------ paper data (docs/conventions.md, default model)
_PAPER_A = np.array([
    [-0.1488, -0.1416, 0.1],
    [-0.04818, -0.1997, 0.1],
    [0.1970, -0.05810, 0.1],
    [0.1970, 0.05810, 0.1],
    [-0.04818, 0.1997, 0.1],
    [-0.1488, 0.1416, 0.1],
])
_PAPER_B = np.array([
    [-0.1530, -0.04837, 0.6651],
    [0.03463, -0.1567, 0.6651],
    [0.1184, -0.1084, 0.6651],
    [0.1184, 0.1084, 0.6651],
    [0.03463, 0.1567, 0.6651],
    [-0.1530, 0.04837, 0.6651],
])
_PAPER_HOME_Z = 0.7776
_PLATE_DENSITY = 7730.0  # kg/m^3
_PLATE_THICKNESS = 0.0417  # m


def _vec(key: str, value, n: int = 3) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n,):
        raise ConfigError(key, f"expected {n} numbers, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ConfigError(key, "must be finite")
    return arr


def _inertia(key: str, value) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape == (3,):
        arr = np.diag(arr)
    if arr.shape != (3, 3):
        raise ConfigError(key, f"expected 3 diagonal entries or a 3x3 matrix, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ConfigError(key, "must be finite")
    if not np.allclose(arr, arr.T, rtol=0, atol=1e-12 * max(1.0, np.abs(arr).max())):
        raise ConfigError(key, "must be symmetric")
    ev = np.linalg.eigvalsh(arr)
    if ev.min() < 0:
        raise ConfigError(key, f"must be positive semidefinite (eigenvalues {ev})")
    # triangle inequality of principal moments (physical realisability), halved: no overflow
    tol = 1e-9 * max(ev.max(), 1e-300)
    if ev[0] / 2 + ev[1] / 2 < (ev[2] - tol) / 2:
        raise ConfigError(key, f"principal moments {ev} violate the triangle inequality")
    return arr


def _mass(key: str, value) -> float:
    try:
        m = float(value)
    except (TypeError, ValueError) as err:
        raise ConfigError(key, f"not a number: {value!r}") from err
    if not np.isfinite(m) or m < 0:
        raise ConfigError(key, f"mass must be finite and >= 0, got {m}")
    return m


def _positive(key: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as err:
        raise ConfigError(key, f"not a number: {value!r}") from err
    if not np.isfinite(v) or v <= 0:
        raise ConfigError(key, f"must be finite and > 0, got {v}")
    return v


@dataclass(frozen=True)
class RigidBody:
    """A rigid body.

    Attributes
    ----------
    name : str
    mass : float [kg]
    com : (3,) [m]
        Centroid; for platform-side bodies in ``{P}`` relative to ``P`` at home.
    inertia : (3, 3) [kg·m²]
        About the centroid; platform-side bodies in ``{P}`` axes, leg bodies in ``{A}`` axes.
    """

    name: str
    mass: float
    com: np.ndarray = field(default_factory=lambda: np.zeros(3))
    inertia: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))

    def __post_init__(self):
        object.__setattr__(self, "mass", _mass(f"{self.name}.mass", self.mass))
        object.__setattr__(self, "com", _vec(f"{self.name}.com", self.com))
        object.__setattr__(self, "inertia", _inertia(f"{self.name}.inertia", self.inertia))


@dataclass(frozen=True)
class LegUnit:
    """One UPU leg type (all legs of a module share it).

    Attributes
    ----------
    l1 : float [m]
        Distance from joint ``a`` to the cylinder centroid.
    l2 : float [m]
        Distance from joint ``b`` to the piston centroid.
    cylinder, piston : RigidBody
        Mass and centroidal inertia in the leg frame ``{A}`` (``com`` unused).
    min_length, max_length : float [m]
        Admissible stroke (joint-to-joint distance). Not in the paper; our default
        [0.30, 0.85] m brackets the home length 0.5727 m and every leg of every layout up to
        6 x 6 on the paper's trajectory (its 0.1 rad tilt about the centre takes the corner
        legs of 6 x 6 to 0.338--0.817 m; 2 x 2 stays within 0.512--0.638 m).
    """

    l1: float = 0.1495
    l2: float = 0.1221
    cylinder: RigidBody = field(default_factory=lambda: RigidBody(
        "cylinder", 3.089, inertia=np.diag([0.0413, 0.0414, 0.002])))
    piston: RigidBody = field(default_factory=lambda: RigidBody(
        "piston", 1.825, inertia=np.diag([0.0147, 0.0150, 0.001])))
    min_length: float = 0.30
    max_length: float = 0.85

    def __post_init__(self):
        object.__setattr__(self, "l1", _positive("leg.l1", self.l1))
        object.__setattr__(self, "l2", _positive("leg.l2", self.l2))
        lo = _positive("leg.min_length", self.min_length)
        hi = _positive("leg.max_length", self.max_length)
        if hi <= lo:
            raise ConfigError("leg.max_length", f"must exceed min_length ({hi} <= {lo})")
        object.__setattr__(self, "min_length", lo)
        object.__setattr__(self, "max_length", hi)


@dataclass(frozen=True)
class ModuleUnit:
    """A 6-UPU Stewart module, described in its base frame ``{O_ij}`` at home.

    Attributes
    ----------
    a : (6, 3) [m]
        Base joint centres in ``{O_ij}``.
    b : (6, 3) [m]
        Platform joint centres in ``{O_ij}`` at the home pose.
    platform_center : (3,) [m]
        Module platform centre ``P_ij`` in ``{O_ij}`` at home (its centroid).
    platform : RigidBody
        Module moving platform (inertia in ``{P}`` axes).
    leg : LegUnit
    """

    a: np.ndarray = field(default_factory=lambda: _PAPER_A.copy())
    b: np.ndarray = field(default_factory=lambda: _PAPER_B.copy())
    platform_center: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.7288]))
    platform: RigidBody = field(default_factory=lambda: RigidBody(
        "module_platform", 30.68, inertia=np.diag([0.404, 0.404, 0.779])))
    leg: LegUnit = field(default_factory=LegUnit)

    def __post_init__(self):
        for key in ("a", "b"):
            arr = np.asarray(getattr(self, key), dtype=float)
            if arr.shape != (6, 3) or not np.isfinite(arr).all():
                raise ConfigError(f"module.{key}", f"expected 6 x 3 finite numbers, got "
                                  f"shape {arr.shape}")
            object.__setattr__(self, key, arr)
        object.__setattr__(self, "platform_center",
                           _vec("module.platform_center", self.platform_center))
        with np.errstate(over="ignore", invalid="ignore"):
            L = np.linalg.norm(self.b - self.a, axis=1)
        if (L <= 0).any():
            raise ConfigError("module.b", "a leg has zero length at home")


def plate_platform(rows: int, cols: int) -> RigidBody:
    """The integrated platform as a uniform steel plate (the plate rule of docs/conventions.md).

    Footprint ``(0.839 + 0.51 (N-2)) x (0.380 + 0.51 (M-1))`` m, thickness 0.0417 m,
    density 7730 kg/m³, centred at ``P``.
    """
    lx = 0.839 + 0.51 * (cols - 2)
    ly = 0.380 + 0.51 * (rows - 1)
    t = _PLATE_THICKNESS
    m = _PLATE_DENSITY * t * lx * ly
    inertia = m / 12.0 * np.diag([ly**2 + t**2, lx**2 + t**2, lx**2 + ly**2])
    return RigidBody("platform", m, np.zeros(3), inertia)


def _paper_platform(rows: int, cols: int) -> RigidBody:
    if (rows, cols) == (1, 2):
        return RigidBody("platform", 103.5, np.zeros(3), np.diag([1.26, 6.08, 7.31]))
    return plate_platform(rows, cols)


def paper_module() -> ModuleUnit:
    """The paper's module unit (corrected Table 1)."""
    return ModuleUnit()


def parse_layout(text: str) -> tuple[int, int]:
    """Parse ``"MxN"`` (e.g. ``"2x2"``) into ``(M, N)``."""
    try:
        m, n = (int(v) for v in str(text).lower().split("x"))
    except ValueError as err:
        raise ConfigError("layout", f"expected MxN such as 2x2, got {text!r}") from err
    if m < 1 or n < 1:
        raise ConfigError("layout", f"rows and columns must be >= 1, got {text!r}")
    return m, n


def parse_module(text: str) -> tuple[int, int]:
    """Parse a module name into ``(i, j)`` (1-based row and column).

    Accepts the two digits of :meth:`MCPM.module_label` on small layouts (``"12"``) and a row
    and a column separated by a dot or a comma on any layout (``"1.10"``, ``"1,10"``).
    """
    raw = str(text).strip()
    parts = raw.replace(",", ".").split(".")
    if len(parts) == 1 and len(raw) == 2 and raw.isdigit():
        parts = [raw[0], raw[1]]
    if len(parts) != 2 or not all(p.strip().isascii() and p.strip().isdigit() for p in parts):
        raise ConfigError("module", f"expected a row and a column such as 12 or 1.10, got "
                          f"{text!r}")
    i, j = (int(p) for p in parts)
    if i < 1 or j < 1:
        raise ConfigError("module", f"rows and columns count from 1, got {text!r}")
    return i, j


@dataclass(frozen=True)
class MCPM:
    """A modular combination parallel manipulator: ``rows x cols`` modules under one platform.

    Attributes
    ----------
    rows, cols : int
        ``M`` and ``N``.
    pitch : float [m]
        Distance between neighbouring module centres.
    module : ModuleUnit
    load : RigidBody
        Payload; ``com`` in ``{P}`` relative to ``P`` at home.
    platform : RigidBody
        Integrated moving platform; ``com`` relative to ``P``.
    gravity : (3,) [m/s²]
    home_pose : (6,) [m, rad]
    max_condition : float
        Largest admissible condition number of ``J_t`` (2-norm, on the rows scaled by
        :attr:`moment_scale`).
    moment_scale : float [m]
        Length by which the moment rows of ``J_t`` are divided before the condition number is
        computed (makes it unit-consistent).
    """

    rows: int = 1
    cols: int = 2
    pitch: float = 0.51
    module: ModuleUnit = field(default_factory=ModuleUnit)
    load: RigidBody = field(default_factory=lambda: RigidBody(
        "load", 1000.0, np.array([0.0, 0.0, 0.9776 - _PAPER_HOME_Z]),
        np.diag([43.4, 36.5, 58.3])))
    platform: RigidBody | None = None
    gravity: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -10.0]))
    home_pose: np.ndarray = field(default_factory=lambda: np.array(
        [0.0, 0.0, _PAPER_HOME_Z, 0.0, 0.0, 0.0]))
    max_condition: float = 1e4
    moment_scale: float = 0.5

    def __post_init__(self):
        for key in ("rows", "cols"):
            v = getattr(self, key)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
                raise ConfigError(f"layout.{key}", f"must be an integer >= 1, got {v!r}")
        n_legs = 6 * int(self.rows) * int(self.cols)
        check_memory(model_memory(n_legs), f"a {self.rows} x {self.cols} layout ({n_legs} legs)",
                     "layout")
        object.__setattr__(self, "pitch", _positive("layout.pitch", self.pitch))
        if self.platform is None:
            object.__setattr__(self, "platform", _paper_platform(self.rows, self.cols))
        object.__setattr__(self, "gravity", _vec("gravity", self.gravity))
        object.__setattr__(self, "home_pose", _vec("home_pose", self.home_pose, 6))
        object.__setattr__(self, "max_condition",
                           _positive("checks.max_condition", self.max_condition))
        object.__setattr__(self, "moment_scale",
                           _positive("checks.moment_scale", self.moment_scale))

    # ------------------------------------------------------------------ layout
    @property
    def n_modules(self) -> int:
        return self.rows * self.cols

    @property
    def n_legs(self) -> int:
        """``6 M N``."""
        return 6 * self.n_modules

    @property
    def module_indices(self) -> list[tuple[int, int]]:
        """``(i, j)`` (1-based) in force order (row-major)."""
        return [(i, j) for i in range(1, self.rows + 1) for j in range(1, self.cols + 1)]

    @property
    def module_origins(self) -> np.ndarray:
        """Origins of ``{O_ij}`` in ``{O}``, ``(MN, 3)`` [m], force order."""
        out = []
        for i, j in self.module_indices:
            out.append([(j - (self.cols + 1) / 2) * self.pitch,
                        (i - (self.rows + 1) / 2) * self.pitch, 0.0])
        return np.array(out)

    def module_label(self, i: int, j: int) -> str:
        """Name of module ``(i, j)``: ``"12"`` on layouts up to 9 x 9, ``"1.10"`` (row, dot,
        column) when a dimension is 10 or more, so that every name is unambiguous."""
        return f"{i}.{j}" if self.rows >= 10 or self.cols >= 10 else f"{i}{j}"

    @property
    def module_labels(self) -> list[str]:
        """:meth:`module_label` of every module, in force order."""
        return [self.module_label(i, j) for i, j in self.module_indices]

    @property
    def leg_labels(self) -> list[str]:
        """Force-file column names in force order: ``f<module>_<k>``, ``f11_1 ... fMN_6`` up to
        9 x 9, ``f1.1_1 ... fM.N_6`` when a dimension is 10 or more (:meth:`module_label`)."""
        return [f"f{m}_{k}" for m in self.module_labels for k in range(1, 7)]

    # ------------------------------------------------------------- geometry
    @property
    def _home_p(self) -> np.ndarray:
        return self.home_pose[:3]

    @property
    def base_joints(self) -> np.ndarray:
        """Joint centres ``a`` in ``{O}``, ``(n, 3)`` [m]."""
        return (self.module_origins[:, None, :] + self.module.a[None]).reshape(-1, 3)

    @property
    def platform_joints(self) -> np.ndarray:
        """Joint centres ``b`` in ``{P}`` relative to ``P``, ``(n, 3)`` [m].

        Defined at the home pose (``b`` world minus ``P`` home, rotated by ``R_home^T``).
        """
        bw = (self.module_origins[:, None, :] + self.module.b[None]).reshape(-1, 3)
        return (bw - self._home_p) @ _rot(self.home_pose[3:])

    @property
    def bodies(self) -> list[RigidBody]:
        """Platform-side bodies: load, integrated platform, module platforms (force order).

        ``com`` in ``{P}`` relative to ``P``, inertia about the centroid in ``{P}`` axes.
        """
        R0 = _rot(self.home_pose[3:])
        out = [self.load, self.platform]
        for (i, j), origin in zip(self.module_indices, self.module_origins, strict=True):
            c = (origin + self.module.platform_center - self._home_p) @ R0
            out.append(replace(self.module.platform,
                               name=f"module_platform_{self.module_label(i, j)}", com=c))
        return out

    def with_layout(self, rows: int, cols: int) -> MCPM:
        """Same module and load on another layout (platform by the plate rule)."""
        return replace(self, rows=rows, cols=cols, platform=None)


def _rot(phi: np.ndarray) -> np.ndarray:
    """``Rz(phi_z) Ry(phi_y) Rx(phi_x)`` for one angle triple."""
    from .kinematics import rotation_matrix

    return rotation_matrix(np.asarray(phi, dtype=float)[None])[0]


def paper_model(layout: str | tuple[int, int] = "1x2") -> MCPM:
    """The paper's MCPM for a layout (``"1x2"`` uses Table 2, others the plate rule)."""
    rows, cols = parse_layout(layout) if isinstance(layout, str) else layout
    return MCPM(rows=rows, cols=cols)
