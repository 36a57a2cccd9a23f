"""The plant as a MAVLink vehicle (`quadmppi sitl`): PX4's offboard protocol over real UDP sockets.

    from quadmppi.sitl import SitlServer, SitlParams
    with SitlServer(SitlParams(start=(0, 0, 0))) as sitl:   # sends to udp 14540 and 14550
        ...                                                  # fly it with the bridge or MAVSDK

`SimVehicle` (sitl/vehicle.py) is the state machine around the plant; `SitlServer`
(sitl/server.py) the sockets and pacing; `px4` the modes, frames and motor curve it imitates.
"""
from .px4 import MotorCurve
from .server import GCS_LINK, OFFBOARD_LINK, Endpoint, SitlServer
from .vehicle import SimVehicle, SitlParams

__all__ = ["Endpoint", "GCS_LINK", "MotorCurve", "OFFBOARD_LINK", "SimVehicle", "SitlParams", "SitlServer"]
