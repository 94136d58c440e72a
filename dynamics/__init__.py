"""MCPM model, trajectories, inverse kinematics and inverse dynamics, and the forward
co-simulation in MuJoCo.

Data flow: :class:`MCPM` + :class:`Trajectory` -> :func:`leg_kinematics` ->
:func:`inverse_dynamics` -> ``J (T, 6, n)``, ``b (T, 6)`` with ``J_t tau_t = b_t``. Forces
from any allocation go back through :func:`dynamics.cosim.cosimulate` (MuJoCo, imported on
first use).
"""

from .config import load_config, model_from_dict, model_to_dict
from .errors import (
    ConfigError,
    CosimError,
    DynamicsError,
    ForceFileError,
    NonFiniteError,
    PoseError,
    SimulationError,
    SingularityError,
    TrajectoryError,
)
from .inverse import InverseDynamics, inverse_dynamics
from .kinematics import LegKinematics, angular_velocity, leg_kinematics, rotation_matrix
from .model import (
    MCPM,
    LegUnit,
    ModuleUnit,
    RigidBody,
    paper_model,
    parse_layout,
    parse_module,
    plate_platform,
)
from .trajectory import (
    Trajectory,
    from_samples,
    paper_trajectory,
    read_trajectory_csv,
    sinusoidal_trajectory,
    write_trajectory_csv,
)

__all__ = [
    "MCPM",
    "ConfigError",
    "CosimError",
    "DynamicsError",
    "ForceFileError",
    "NonFiniteError",
    "SimulationError",
    "InverseDynamics",
    "LegKinematics",
    "LegUnit",
    "ModuleUnit",
    "PoseError",
    "RigidBody",
    "SingularityError",
    "Trajectory",
    "TrajectoryError",
    "angular_velocity",
    "from_samples",
    "inverse_dynamics",
    "leg_kinematics",
    "load_config",
    "model_from_dict",
    "model_to_dict",
    "paper_model",
    "paper_trajectory",
    "parse_layout",
    "parse_module",
    "plate_platform",
    "read_trajectory_csv",
    "rotation_matrix",
    "sinusoidal_trajectory",
    "write_trajectory_csv",
]
