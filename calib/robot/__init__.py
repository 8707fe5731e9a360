"""Robot models, the only package importing pinocchio.

- :mod:`.urdf`: reading a URDF (defusedxml) and building its Pinocchio model;
- :mod:`.joints`: the moving joints (revolute, continuous, prismatic; fixed ones merged),
  SI inside (rad, m), degrees and metres at the boundary;
- :mod:`.kinematics`: forward kinematics of many postures at once;
- :mod:`.model`: gravity torques of the moving joints (check-joints, gravity);
- :mod:`.ft_sensor`: the expected reading of an FT sensor (ft-insitu, payload);
- :mod:`.icub`: the iCub's names, parts, ports and shoulder coupling.
"""

from __future__ import annotations

from .ft_sensor import FTSensorModel, load_ft_sensor, require_carried_load
from .icub import available_models
from .model import DEFAULT_GRAVITY, RobotModel, load_robot

__all__ = ["DEFAULT_GRAVITY", "FTSensorModel", "RobotModel", "available_models", "load_ft_sensor", "load_robot",
           "require_carried_load"]
