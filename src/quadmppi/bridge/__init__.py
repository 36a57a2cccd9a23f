"""PX4 offboard control over MAVLink (`quadmppi px4`): any controller flying a real vehicle.

    import quadmppi as qm
    from quadmppi.bridge import Airframe, BridgeConfig, MavlinkLink, OffboardBridge
    airframe = Airframe.load("my_quad.toml")               # VehicleParams + thrust map
    ctrl = qm.MPPIController(airframe.vehicle, qm.MPPIConfig())
    with MavlinkLink("udpin://0.0.0.0:14540") as link:     # PX4 SITL / quadmppi sitl send here
        log = OffboardBridge(link, airframe).fly(ctrl, qm.trajectories.get("circle"), loops=2)
    print(log.since(log.lead_in).metrics())

Parts: `frames` (NED/FRD ↔ ENU/FLU), `thrust` (the thrust map), `airframe` (the vehicle file),
`link` (UDP, telemetry in), `offboard` (the protocol and the fixed-rate loop).
"""
from .airframe import Airframe
from .link import Estimate, MavlinkLink, parse_url
from .offboard import BridgeConfig, BridgeError, OffboardBridge
from .thrust import ThrustMap

__all__ = ["Airframe", "BridgeConfig", "BridgeError", "Estimate", "MavlinkLink", "OffboardBridge", "ThrustMap",
           "parse_url"]
