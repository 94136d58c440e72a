"""The optional extras of ``mcpm-alloc``, and which commands need them.

The core (``pip install mcpm-alloc``) runs ``mcpm model``, ``trajectory``, ``allocate`` and
``search-w``; co-simulation needs MuJoCo, the studies Dask, and the figures matplotlib. A command
whose modules are missing stops before any work with one line naming the extra to install
(``error: mcpm cosim needs MuJoCo: pip install 'mcpm-alloc[sim]'``, exit 2) and leaves no file.
"""

from __future__ import annotations

import importlib

from .common import UsageError

__all__ = ["NEEDS", "MissingExtraError", "command_name", "require", "explain"]

NEEDS: dict[str, tuple[str, tuple[str, ...]]] = {
    "cosim": ("sim", ("mujoco", "matplotlib")),
    "study faults": ("studies", ("dask", "distributed", "matplotlib")),
    "study sizing": ("studies", ("dask", "distributed", "matplotlib")),
    "study workspace": ("studies", ("dask", "distributed", "matplotlib")),
    "bench paper": ("bench", ("mujoco", "matplotlib")),
    "bench study": ("bench", ("dask", "distributed", "matplotlib")),
    "bench layouts": ("bench", ("piqp", "ortools")),
}
"""``command -> (extra, modules)``: the extra of ``pyproject.toml`` that installs the modules
the command imports (the other commands need the core alone)."""

_NAMES = {"mujoco": "MuJoCo", "dask": "Dask", "distributed": "Dask (distributed)",
          "matplotlib": "matplotlib", "piqp": "PIQP", "ortools": "OR-Tools"}
"""The optional modules, by the name a user knows them."""


class MissingExtraError(UsageError):
    """A command needs a module of an extra that is not installed (exit 2, as bad input: the
    command cannot run as installed)."""

    def __init__(self, command: str, module: str, extra: str):
        self.command, self.module, self.extra = command, module, extra
        super().__init__(f"mcpm {command} needs {_NAMES.get(module, module)}: "
                         f"pip install 'mcpm-alloc[{extra}]'")


def command_name(args) -> str:
    """The words of the command ``args`` runs: ``"cosim"``, ``"study faults"``, ..."""
    words = [args.command]
    for attr in ("suite", "study_kind"):
        if getattr(args, attr, None):
            words.append(getattr(args, attr))
    return " ".join(words)


def require(command: str) -> None:
    """Import the optional modules ``command`` needs (:data:`NEEDS`).

    Raises
    ------
    MissingExtraError
        The first of them that cannot be imported, with the extra that installs it.
    """
    extra, modules = NEEDS.get(command, (None, ()))
    for module in modules:
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as err:  # not installed (a broken install is an error)
            raise MissingExtraError(command, module, extra) from err


def explain(err: BaseException, command: str) -> BaseException:
    """``err`` as a :class:`MissingExtraError` if it is the import of an optional module that
    failed (a path :data:`NEEDS` does not cover: the command's extra, else ``[all]``); any
    other error unchanged."""
    if not isinstance(err, ModuleNotFoundError) or err.name is None:
        return err
    module = err.name.partition(".")[0]
    if module not in _NAMES:
        return err
    extra = NEEDS.get(command, ("all",))[0]
    return MissingExtraError(command, module, extra)
