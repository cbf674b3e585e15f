"""Body model: kinematic tables, pose parameterisation, forward kinematics, shape."""
from .kinematics import BodyModel, Kinematics
from .pose import DofSet, PoseSpace, available_dof_sets, full_parameter_names, load_dof_set
from .tables import BodyTables, load_tables

__all__ = ["BodyModel", "Kinematics", "DofSet", "PoseSpace", "available_dof_sets",
           "full_parameter_names", "load_dof_set", "BodyTables", "load_tables"]
