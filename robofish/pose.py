"""Initial pose helpers: Euler angles (deg) and positions onto a diagram's rigid-body state."""
from __future__ import annotations

import numpy as np

from .errors import RobofishError

POSE_KEYS = ("X", "Y", "Z", "roll", "pitch", "yaw", "Vx", "Vy", "Vz", "wx", "wy", "wz")


def with_role(layout, role: str) -> list[str]:
    """The blocks that declare ``role`` (Block.roles), in diagram order."""
    return [n for n, b in layout.blocks.items() if role in getattr(b, "roles", ())]


def rigid_body_name(layout, prefix: str = "") -> str:
    """The (single) block with the role ``body``: the rigid body whose states are the pose (inside
    component ``prefix``, e.g. ``fish2``, if given)."""
    names = [n for n in with_role(layout, "body") if not prefix or n.startswith(prefix + ".")]
    if len(names) != 1:
        where = f" in component '{prefix}'" if prefix else ""
        hint = (f" ({', '.join(names)}): prefix the pose keys with the component, e.g. "
                f"{names[1].rsplit('.', 1)[0]}.Y" if len(names) > 1 and "." in names[1]
                else (f": {', '.join(names)}" if names else ""))
        raise RobofishError(f"expected exactly one block with the role 'body' (a RigidBody){where}, "
                            f"found {len(names)}{hint}")
    return names[0]


def split_pose(pose: dict) -> dict:
    """{``fish2.Y``: 0.3, ``X``: 1} -> {``fish2``: {Y: 0.3}, "": {X: 1}} (the last segment is the key)."""
    groups: dict = {}
    for key, value in pose.items():
        prefix, _, k = str(key).rpartition(".")
        groups.setdefault(prefix, {})[k] = value
    return groups


def _check_keys(pose: dict, prefix: str = "") -> None:
    unknown = set(pose) - set(POSE_KEYS)
    if unknown:
        name = f"{prefix}.{sorted(unknown)[0]}" if prefix else sorted(unknown)[0]
        raise RobofishError(f"--init: unknown key '{name}' (keys: {', '.join(POSE_KEYS)}, "
                            f"prefixed with a component in an assembly of several: fish2.Y)")


def pose_states(pose: dict, position, V, omega) -> dict:
    """The rigid-body states {position, q?, V, omega} a pose sets (angles in deg, rates in deg/s),
    from the current ``position``, ``V``, ``omega``; q only if an angle is given."""
    pos, V, w = np.array(position, float), np.array(V, float), np.array(omega, float)
    for i, k in enumerate("XYZ"):
        if k in pose:
            pos[i] = pose[k]
    for i, k in enumerate(("Vx", "Vy", "Vz")):
        if k in pose:
            V[i] = pose[k]
    for i, k in enumerate(("wx", "wy", "wz")):
        if k in pose:
            w[i] = np.radians(pose[k])
    out = {"position": pos, "V": V, "omega": w}
    if {"roll", "pitch", "yaw"} & set(pose):
        out["q"] = euler_to_quaternion(pose.get("roll", 0.0), pose.get("pitch", 0.0), pose.get("yaw", 0.0))
    return out


def pose_initial_values(diagram, prefix: str, pose: dict) -> None:
    """An assembly's ``init:`` pose of component ``prefix``: {key: (value, where)} onto the initial
    values of its rigid body."""
    from .errors import AssemblyError

    where = next(iter(pose.values()))[1] if pose else ""
    values = {k: v for k, (v, _) in pose.items()}
    try:
        _check_keys(values, prefix)
        body = rigid_body_name(diagram, prefix)
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values.values()):
            raise RobofishError(f"init: {prefix or 'the pose'}: every value is a number (m, deg, m/s, deg/s)")
    except RobofishError as e:
        raise AssemblyError(f"{where}{str(e).replace('--init: ', 'init: ')}") from None
    b = diagram.blocks[body]
    start = {s.name: diagram.initial_values.get((body, s.name), s.start_vector()) for s in b.states}
    for name, value in pose_states(values, start["position"], start["V"], start["omega"]).items():
        diagram.set_initial(body, name, value, where)


def euler_to_quaternion(roll_deg, pitch_deg, yaw_deg) -> np.ndarray:
    """Z-Y-X Euler angles (pitch nose-up positive) -> scalar-first quaternion, body to inertial."""
    from scipy.spatial.transform import Rotation  # here: importing scipy.spatial costs ~0.4 s

    r = Rotation.from_euler("ZYX", [yaw_deg, pitch_deg, roll_deg], degrees=True)
    x, y, z, w = r.as_quat()
    return np.array([w, x, y, z])


def apply_pose(sim, pose: dict) -> None:
    """Set the rigid body's initial position/attitude/velocities from ``pose`` (angles in deg,
    rates in deg/s); missing keys keep the diagram's start values.  In an assembly of several
    fish a key names its component: ``fish2.Y``."""
    for prefix, keys in split_pose(pose).items():
        _check_keys(keys, prefix)
        if not keys:
            continue
        body = rigid_body_name(sim.layout, prefix)
        states = pose_states(keys, sim.state(f"{body}.position")[0], sim.state(f"{body}.V")[0],
                             sim.state(f"{body}.omega")[0])
        for name, value in states.items():
            sim.set_initial(f"{body}.{name}", value)
