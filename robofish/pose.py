"""Initial pose helpers: Euler angles (deg) and positions onto a diagram's rigid-body state."""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from robofish.errors import RobofishError

POSE_KEYS = ("X", "Y", "Z", "roll", "pitch", "yaw", "Vx", "Vy", "Vz", "wx", "wy", "wz")


def with_role(layout, role: str) -> list[str]:
    """The blocks that declare ``role`` (Block.roles), in diagram order."""
    return [n for n, b in layout.blocks.items() if role in getattr(b, "roles", ())]


def rigid_body_name(layout) -> str:
    """The (single) block with the role ``body``: the rigid body whose states are the pose."""
    names = with_role(layout, "body")
    if len(names) != 1:
        raise RobofishError(f"expected exactly one block with the role 'body' (a RigidBody), found {len(names)}"
                            + (f": {', '.join(names)}" if names else ""))
    return names[0]


def euler_to_quaternion(roll_deg, pitch_deg, yaw_deg) -> np.ndarray:
    """Z-Y-X Euler angles (pitch nose-up positive) -> scalar-first quaternion, body to inertial."""
    r = Rotation.from_euler("ZYX", [yaw_deg, pitch_deg, roll_deg], degrees=True)
    x, y, z, w = r.as_quat()
    return np.array([w, x, y, z])


def apply_pose(sim, pose: dict) -> None:
    """Set the rigid body's initial position/attitude/velocities from ``pose`` (angles in deg,
    rates in deg/s); missing keys keep the diagram's start values."""
    unknown = set(pose) - set(POSE_KEYS)
    if unknown:
        raise RobofishError(f"--init: unknown key '{sorted(unknown)[0]}' (keys: {', '.join(POSE_KEYS)})")
    if not pose:
        return
    body = rigid_body_name(sim.layout)
    pos = sim.state(f"{body}.position")[0]
    for i, k in enumerate("XYZ"):
        if k in pose:
            pos[i] = pose[k]
    sim.set_initial(f"{body}.position", pos)
    if {"roll", "pitch", "yaw"} & set(pose):
        sim.set_initial(f"{body}.q", euler_to_quaternion(pose.get("roll", 0.0), pose.get("pitch", 0.0),
                                                         pose.get("yaw", 0.0)))
    V = sim.state(f"{body}.V")[0]
    w = sim.state(f"{body}.omega")[0]
    for i, k in enumerate(("Vx", "Vy", "Vz")):
        if k in pose:
            V[i] = pose[k]
    for i, k in enumerate(("wx", "wy", "wz")):
        if k in pose:
            w[i] = np.radians(pose[k])
    sim.set_initial(f"{body}.V", V)
    sim.set_initial(f"{body}.omega", w)
