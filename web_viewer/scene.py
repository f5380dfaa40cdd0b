"""What the viewer draws, and where: fin placement read from the assembly, meshes, and the viser scene.

Frames: the simulation's inertial frame has Z down and the body frame z down (docs/model.md).  viser is
Z up, so every simulated thing hangs under one root node ``/world`` rotated 180° about X; below it,
positions and quaternions are the simulation's own, unchanged.  The fish node carries the body pose;
each fin is a child node at its hinge, rotated by its ζ about the body axis its block declares.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import RobofishError
from ..pose import euler_to_quaternion, rigid_body_name, with_role

#: 180° about X: maps the Z-down inertial frame onto viser's Z-up world (x, y, z) -> (x, -y, -z)
Z_DOWN_TO_UP = (0.0, 1.0, 0.0, 0.0)

# The paper's tank (4 m x 2 m x 0.9 m), in inertial coordinates as the rest of the project reads it:
# centred on the origin, surface at Z = 0 (Z is depth).  An assembly whose blocks declare
# tank_min / tank_max (the overhead camera does) moves the walls there.
TANK_X = (-2.0, 2.0)
TANK_Y = (-1.0, 1.0)
TANK_Z = (0.0, 0.9)  # (surface, bottom)

BODY_COLOR = (240, 110, 30)   # orange: tests look for it in screenshots (every fish of a school has it)
FIN_COLOR = (250, 190, 60)
SAND = (205, 195, 160)   # the tank's bottom, and the ground colour of the hemisphere light
BODY_LENGTH = 0.40            # the prototype, ~400 x 140 x 142 mm
BODY_HALF_WIDTH = 0.045
BODY_HALF_HEIGHT = 0.06


# ------------------------------------------------------------------------------------ geometry
@dataclass
class Fin:
    """One fin as displayed: its hinge in the body frame and how ζ turns it."""

    name: str                 # the kinematics block
    kind: str                 # "pectoral" or "caudal"
    hinge: np.ndarray         # fin-frame origin, body frame [m]
    axis: int                 # body axis it rotates about: 1 (y) pectoral, 2 (z) caudal
    sign: float               # displayed rotation = sign * ζ about that axis
    zeta_source: str          # the signal feeding the fin's ζ, e.g. "cpg.zeta[0]"
    zeta_channel: str | None  # the system output reading that signal (for replays), e.g. "zeta1"
    hydro: str | None         # the FinHydrodynamics block fed by this fin, if any
    vertices: np.ndarray      # mesh in the hinge frame
    faces: np.ndarray


@dataclass
class FishGeometry:
    body: str                                          # the RigidBody block
    prefix: str = ""                                   # its component in a school ("fish2"), "" alone
    fins: list[Fin] = field(default_factory=list)
    drag: list[str] = field(default_factory=list)      # BodyHydrodynamics blocks
    tail_x: float = -0.10
    nose_x: float = 0.30
    tank: tuple = (TANK_X, TANK_Y, TANK_Z)


def _param(layout, params, key) -> float:
    off, decl = layout.param_decl(key)
    return float(params[off])


def _param_vector(layout, params, key) -> np.ndarray:
    off, decl = layout.param_decl(key)
    return np.asarray(params[off:off + decl.size], float)


def _source_of(layout, block: str, port: str) -> str:
    for c in layout.diagram.connections:
        if c.dest.block == block and c.dest.port == port:
            return str(c.source)
    raise RobofishError(f"viewer: fin block '{block}' has no connection to its input '{port}'")


def _channel_reading(layout, source: str) -> str | None:
    for name, out in layout.diagram.outputs.items():
        if str(out.source) == source:
            return name
    return None


def _hydro_of(layout, fin: str) -> str | None:
    for c in layout.diagram.connections:
        src, dst = c.source, c.dest
        if src.block == fin and src.port == "r" and type(layout.blocks[dst.block]).__name__ == "FinHydrodynamics":
            return dst.block
    return None


def fish_prefixes(layout) -> list[str]:
    """The components holding a fish (a block with the role ``body``), in diagram order: ``[""]``
    for a single fish (its body at the top level), ``["fish1", ..., "fish4"]`` for a school."""
    bodies = with_role(layout, "body")
    if len(bodies) <= 1:
        return [""]
    return [b.rsplit(".", 1)[0] if "." in b else "" for b in bodies]


def school_geometry(layout, params: np.ndarray | None = None) -> list[FishGeometry]:
    """Every fish of the assembly (one for a single fish), each as :func:`fish_geometry`."""
    return [fish_geometry(layout, params, prefix) for prefix in fish_prefixes(layout)]


def fish_geometry(layout, params: np.ndarray | None = None, prefix: str = "") -> FishGeometry:
    """Find the body, fins (by block type, not name) and drag blocks and place the fins from their
    parameters (``params``: a member's parameter vector, default the assembly's values); in a
    school, those of component ``prefix`` only."""
    params = layout.default_params() if params is None else np.asarray(params)
    geom = FishGeometry(body=rigid_body_name(layout, prefix), prefix=prefix)
    for name, block in layout.blocks.items():
        if prefix and not name.startswith(prefix + "."):
            continue
        kind = type(block).__name__
        P = lambda k: _param(layout, params, f"{name}.{k}")  # noqa: E731
        if kind not in ("PectoralFin", "CaudalFin"):
            if kind == "BodyHydrodynamics":
                geom.drag.append(name)
            continue
        hydro = _hydro_of(layout, name)
        area = _param(layout, params, f"{hydro}.S") if hydro else None
        src = _source_of(layout, name, "zeta")
        if kind == "PectoralFin":
            side = 1.0 if P("side") >= 0 else -1.0
            hinge = np.array([P("a"), side * P("b"), P("c")])
            # eq. 3: the C.P. sits r_x behind the hinge at height z_sign*r_x*sin ζ; a rotation by
            # z_sign*ζ about body y moves the fin's chord exactly so
            verts, faces = pectoral_mesh(P("r_x"), P("r_y"), side, area)
            fin = Fin(name, "pectoral", hinge, 1, P("z_sign"), src, _channel_reading(layout, src), hydro, verts, faces)
        else:
            hinge = np.array([-P("a"), P("b"), P("c")])
            # eq. 3: the C.P. swings to +y for positive ζ: a rotation by -ζ about body z (z down)
            verts, faces = caudal_mesh(P("r_c"), area)
            fin = Fin(name, "caudal", hinge, 2, -1.0, src, _channel_reading(layout, src), hydro, verts, faces)
        geom.fins.append(fin)
    for name, block in layout.blocks.items():
        lo, hi = block.param("tank_min"), block.param("tank_max")
        if lo is not None and hi is not None and lo.size == hi.size == 2:
            a = [_param_vector(layout, params, f"{name}.tank_min"), _param_vector(layout, params, f"{name}.tank_max")]
            geom.tank = ((a[0][0], a[1][0]), (a[0][1], a[1][1]), TANK_Z)
    caudal = [f for f in geom.fins if f.kind == "caudal"]
    geom.tail_x = min((f.hinge[0] for f in caudal), default=-0.10)
    geom.nose_x = geom.tail_x + BODY_LENGTH - 0.14  # the caudal fin makes the rest of the 0.4 m
    return geom


def axis_quaternion(axis: int, angle: float) -> np.ndarray:
    """wxyz of a rotation by ``angle`` [rad] about body axis 0/1/2."""
    q = np.zeros(4)
    q[0] = np.cos(angle / 2)
    q[1 + axis] = np.sin(angle / 2)
    return q


# ------------------------------------------------------------------------------------- meshes
def body_mesh(tail_x: float, nose_x: float, rings: int = 40, around: int = 28):
    """A streamlined body of revolution along x with an elliptic section (body frame)."""
    u = np.linspace(0.0, 1.0, rings)                       # 0 at the nose, 1 at the tail
    profile = np.sqrt(np.clip(u, 0, 1)) * (1 - 0.8 * u) ** 1.2
    profile = 0.25 + 0.75 * profile / profile.max()        # keeps a peduncle at the tail
    profile[0] = 0.0
    x = nose_x - u * (nose_x - tail_x)
    phi = np.linspace(0, 2 * np.pi, around, endpoint=False)
    ring = np.stack([np.zeros_like(phi), BODY_HALF_WIDTH * np.cos(phi), BODY_HALF_HEIGHT * np.sin(phi)], 1)
    verts = [np.array([[x[0], 0.0, 0.0]])]
    for i in range(1, rings):
        r = ring * profile[i]
        r[:, 0] = x[i]
        verts.append(r)
    verts.append(np.array([[tail_x, 0.0, 0.0]]))
    verts = np.concatenate(verts)
    faces = []
    ring0 = lambda i: 1 + (i - 1) * around  # noqa: E731  first vertex of ring i (i >= 1)
    for j in range(around):
        faces.append((0, ring0(1) + (j + 1) % around, ring0(1) + j))
    for i in range(1, rings - 1):
        a, b = ring0(i), ring0(i + 1)
        for j in range(around):
            k = (j + 1) % around
            faces += [(a + j, a + k, b + j), (a + k, b + k, b + j)]
    last, tip = ring0(rings - 1), len(verts) - 1
    for j in range(around):
        faces.append((tip, last + j, last + (j + 1) % around))
    return verts, np.array(faces, dtype=np.uint32)


def _double_sided(verts, tris):
    """Flat parts are drawn with side="double"; duplicating reversed faces instead would average the
    vertex normals to zero and render them black."""
    return np.asarray(verts, float), np.asarray(tris, dtype=np.uint32)


def pectoral_mesh(r_x: float, r_y: float, side: float, area: float | None):
    """A tapered plate in the hinge frame: chord along -x, span along side*y, C.P. near its centre.
    Sized to the fin's area S with the chord:span ratio r_x:r_y (else 2r_x by 2r_y)."""
    chord, span = 2 * r_x, 2 * r_y
    if area and r_x > 0 and r_y > 0:
        span = np.sqrt(area * r_y / r_x)
        chord = area / span
    chord *= 1.25  # a taper to 0.6 of the root keeps the area
    v = [(0, 0, 0), (-chord, 0, 0), (-0.8 * chord, side * span, 0), (-0.2 * chord, side * span, 0)]
    return _double_sided(v, [(0, 1, 2), (0, 2, 3)])


def caudal_mesh(r_c: float, area: float | None):
    """Peduncle strip from the hinge plus a forked tail fin centred on the C.P. (x-z plane)."""
    height = 0.15 if not area else float(np.clip(np.sqrt(area * 2.5), 0.05, 0.3))
    half, c = height / 2, -r_c
    v = [(0, 0, -0.012), (0, 0, 0.012), (c + 0.03, 0, 0.012), (c + 0.03, 0, -0.012),   # peduncle
         (c + 0.005, 0, 0), (c + 0.03, 0, 0.015), (c - 0.04, 0, half), (c - 0.01, 0, 0),
         (c - 0.04, 0, -half), (c + 0.03, 0, -0.015)]
    fan = [(4, 5, 6), (4, 6, 7), (4, 7, 8), (4, 8, 9), (4, 9, 5)]
    return _double_sided(v, [(0, 1, 2), (0, 2, 3)] + fan)


def tank_edges(tank_x, tank_y, tank_z) -> np.ndarray:
    """The tank's 12 edges as (12, 2, 3) segments, inertial frame."""
    corners = np.array([[x, y, z] for x in tank_x for y in tank_y for z in tank_z])
    edges = [(i, j) for i in range(8) for j in range(i + 1, 8)
             if np.count_nonzero(corners[i] != corners[j]) == 1]
    return corners[np.array(edges)]


def rect(xs, ys, z):
    v = np.array([[xs[0], ys[0], z], [xs[1], ys[0], z], [xs[1], ys[1], z], [xs[0], ys[1], z]])
    return _double_sided(v, [(0, 1, 2), (0, 2, 3)])


# --------------------------------------------------------------------------------- snapshots
@dataclass
class Frame:
    """One moment to display: pose, fin angles, forces (body frame) and the named channels."""

    t: float
    position: np.ndarray                       # inertial [m], Z down
    q: np.ndarray                              # body -> inertial, scalar first
    zeta: dict                                 # fin block -> ζ [rad]
    forces: list = field(default_factory=list)  # (label, origin (3,), force (3,)) in the body frame
    channels: dict = field(default_factory=dict)
    inputs: dict = field(default_factory=dict)
    loops: dict = field(default_factory=dict)  # closed-loop values for LoopMarkers and the read-out
    fish: list = field(default_factory=list)   # a school: every fish's own Frame (this one is the picked fish's)

    def of_each(self) -> list:
        """One Frame per fish drawn: the school's, or just this one."""
        return self.fish or [self]


def school_frame(sim, geoms: list, picked: int = 0) -> Frame:
    """Read member 0 of a running simulator for every fish; the picked fish's Frame carries them all."""
    if len(geoms) == 1:
        return frame_from_sim(sim, geoms[0])
    channels = {k: float(v[0]) for k, v in sim.channels().items()}
    inputs = {k: float(v[0]) for k, v in sim.inputs().items()}
    frames = [frame_from_sim(sim, g, channels, inputs) for g in geoms]
    main = frames[picked]
    return Frame(main.t, main.position, main.q, main.zeta, main.forces, channels, inputs, fish=frames)


def frame_from_sim(sim, geom: FishGeometry, channels: dict | None = None, inputs: dict | None = None) -> Frame:
    """Read member 0 of a running simulator (``channels``/``inputs``: already read, for a school)."""
    if channels is None:
        channels = {k: float(v[0]) for k, v in sim.channels().items()}
    if inputs is None:
        inputs = {k: float(v[0]) for k, v in sim.inputs().items()}
    zeta = {f.name: float(sim.output(f.zeta_source)[0, 0]) for f in geom.fins}
    forces = []
    for f in geom.fins:
        if f.hydro:
            forces.append((f.name, sim.output(f"{f.name}.r")[0], sim.output(f"{f.hydro}.F")[0]))
    for d in geom.drag:
        forces.append((d, np.zeros(3), sim.output(f"{d}.F")[0]))
    return Frame(sim.t, sim.output(f"{geom.body}.position")[0], sim.output(f"{geom.body}.q")[0], zeta, forces,
                 channels, inputs)


class Replay:
    """A run recorded by ``robofish simulate`` (CSV), sampled at any time by linear interpolation.
    A school's CSV prefixes each fish's columns with its component (``fish2.X``)."""

    NEEDED = ("t", "X", "Y", "Z")

    def __init__(self, path, geom):
        from ..io import read_csv
        cols = read_csv(path)
        self.geoms = list(geom) if isinstance(geom, (list, tuple)) else [geom]
        self.path, self.geom = path, self.geoms[0]
        if "t" not in cols:
            raise RobofishError(f"{path}: replay needs a 't' column (has {', '.join(cols)})")
        self.cols = {k: np.asarray(v, float) for k, v in cols.items()}
        t = self.cols["t"]
        if len(t) < 2 or np.any(np.diff(t) <= 0):
            raise RobofishError(f"{path}: column 't' must hold at least two increasing times")
        self.q = [self._attitude(cols, g.prefix) for g in self.geoms]
        self.missing_fins = [f.name for g in self.geoms for f in g.fins if f.zeta_channel not in cols]

    def _attitude(self, cols, prefix: str) -> np.ndarray:
        col = lambda k: f"{prefix}.{k}" if prefix else k  # noqa: E731
        for k in self.NEEDED[1:]:
            if col(k) not in cols:
                raise RobofishError(f"{self.path}: replay needs a '{col(k)}' column (has {', '.join(cols)})")
        if all(col(f"q{i}") in cols for i in range(4)):
            return np.stack([self.cols[col(f"q{i}")] for i in range(4)], 1)
        if all(col(k) in cols for k in ("roll", "pitch", "yaw")):
            return np.array([euler_to_quaternion(r, p, y) for r, p, y in
                             zip(self.cols[col("roll")], self.cols[col("pitch")], self.cols[col("yaw")])])
        raise RobofishError(f"{self.path}: replay needs {col('q0')}..{col('q3')} or {col('roll')}, "
                            f"{col('pitch')}, {col('yaw')} columns")

    @property
    def duration(self) -> float:
        return float(self.cols["t"][-1])

    def frame_at(self, t: float, picked: int = 0) -> Frame:
        ts = self.cols["t"]
        t = float(np.clip(t, ts[0], ts[-1]))
        i = int(np.clip(np.searchsorted(ts, t) - 1, 0, len(ts) - 2))
        w = (t - ts[i]) / (ts[i + 1] - ts[i])
        lerp = lambda a: (1 - w) * a[i] + w * a[i + 1]  # noqa: E731
        channels = {k: float(lerp(v)) for k, v in self.cols.items() if k != "t"}
        frames = []
        for g, qs in zip(self.geoms, self.q):
            q = lerp(qs)
            q /= np.linalg.norm(q)
            pos = np.array([lerp(self.cols[f"{g.prefix}.{k}" if g.prefix else k]) for k in "XYZ"])
            zeta = {f.name: np.radians(lerp(self.cols[f.zeta_channel])) if f.zeta_channel in self.cols else 0.0
                    for f in g.fins}
            frames.append(Frame(t, pos, q, zeta, [], channels))
        if len(frames) == 1:
            return frames[0]
        main = frames[picked]
        return Frame(t, main.position, main.q, main.zeta, [], channels, fish=frames)


# -------------------------------------------------------------------------------------- scene
def _to_viser(p_inertial: np.ndarray) -> np.ndarray:
    """Inertial (Z down) point -> viser world (Z up), for the camera which lives outside /world."""
    p = np.asarray(p_inertial, float)
    return np.array([p[0], -p[1], -p[2]])


class FishNodes:
    """The scene nodes of one fish: its pose frame (body, fins, axes, force arrows) and its trail."""

    TRAIL_POINTS = 400
    TRAIL_FADED = np.array([200, 220, 235])

    def __init__(self, server, geom: FishGeometry, root: str, trail: str, trail_color, label: str | None = None):
        sc = server.scene
        self.server, self.geom, self.root = server, geom, root
        self.trail_color = np.asarray(trail_color)
        self.fish = sc.add_frame(root, show_axes=False)
        v, f = body_mesh(geom.tail_x, geom.nose_x)
        self.body = sc.add_mesh_simple(f"{root}/body", v, f, color=BODY_COLOR)
        self.fins = {}
        for fin in geom.fins:
            short = fin.name[len(geom.prefix) + 1:] if geom.prefix else fin.name
            self.fins[fin.name] = sc.add_mesh_simple(f"{root}/{short}", fin.vertices, fin.faces,
                                                     color=FIN_COLOR, position=fin.hinge, side="double")
        self.axes = sc.add_frame(f"{root}/axes", axes_length=0.15, axes_radius=0.004, visible=False)
        # ahead of the nose, so that the text never hides the body
        self.label = (sc.add_label(f"{root}/name", label, position=(geom.nose_x + 0.06, 0.0, 0.0),
                                   anchor="bottom-center") if label else None)
        self.arrows = None
        self.trail_xyz = np.zeros((0, 3))
        self.trail = sc.add_line_segments(trail, np.zeros((1, 2, 3)), self.trail_color, thickness=0.004)

    def show(self, frame: Frame, forces: bool, force_scale: float) -> None:
        self.fish.position = frame.position
        self.fish.wxyz = frame.q
        for fin in self.geom.fins:
            self.fins[fin.name].wxyz = axis_quaternion(fin.axis, fin.sign * frame.zeta[fin.name])
        if forces and frame.forces:
            pts = np.array([[o, o + force_scale * F] for _, o, F in frame.forces], dtype=float)
            colors = np.array([(40, 160, 60) if lbl in self.fins else (200, 40, 160) for lbl, _, _ in frame.forces])
            if self.arrows is None:
                self.arrows = self.server.scene.add_arrows(f"{self.root}/forces", pts, colors, shaft_radius=0.003,
                                                           head_radius=0.008, head_length=0.015)
            else:
                self.arrows.points = pts
                self.arrows.visible = True
        elif self.arrows is not None:
            self.arrows.visible = False

    def add_trail_point(self, position) -> None:
        self.trail_xyz = np.vstack([self.trail_xyz, position])[-self.TRAIL_POINTS:]

    def clear_trail(self) -> None:
        self.trail_xyz = np.zeros((0, 3))
        self.trail.points = np.zeros((1, 2, 3))

    def draw_trail(self) -> None:
        """Segments between stored points, fading from the trail colour (newest) to pale (oldest)."""
        p = self.trail_xyz
        if len(p) < 2:
            return
        seg = np.stack([p[:-1], p[1:]], 1)
        age = np.linspace(1.0, 0.0, len(seg))[:, None]      # 1 = oldest
        col = (age * self.TRAIL_FADED + (1 - age) * self.trail_color).astype(np.uint8)
        self.trail.points = seg
        self.trail.colors = np.stack([col, col], 1)


class FishScene:
    """The tank and the scene nodes of every fish in it (one, or a school's), and :meth:`show` to pose
    them from a :class:`Frame`.  ``fish``, ``body``, ``fins``, ``axes``, ``arrows`` and ``trail`` are
    the first fish's; ``members`` holds every fish's :class:`FishNodes`."""

    TRAIL_POINTS = FishNodes.TRAIL_POINTS
    TRAIL_COLOR = np.array([120, 40, 200])  # violet: nothing else in the scene has it (the first fish's)
    TRAIL_FADED = FishNodes.TRAIL_FADED
    #: the other fishes' trails: blue, teal, magenta, olive, ... (none orange: the body's colour)
    SCHOOL_TRAILS = ((120, 40, 200), (30, 90, 220), (0, 150, 140), (200, 30, 120), (110, 120, 20),
                     (60, 60, 60))

    def __init__(self, server, geom, force_scale: float = 1.0):
        geoms = list(geom) if isinstance(geom, (list, tuple)) else [geom]
        self.server, self.geoms, self.geom = server, geoms, geoms[0]
        self.force_scale = force_scale  # m of arrow per N
        sc = server.scene
        sc.set_up_direction("+z")
        # viser's default fog washes a 0.4 m fish out at 1 m; a faint far blue fog reads as water
        sc.configure_fog(1.5, 9.0, color=(215, 232, 245))
        # a sky-and-sand hemisphere light instead of viser's image-based one: it looks the same on a
        # matte fish, and software WebGL (no GPU) drew the first lit frame after 6-8 s of filtering the
        # environment map, 1-2 s without it
        sc.configure_environment_map(hdri=None)
        sc.add_light_hemisphere("/lights/water", sky_color=(235, 245, 255), ground_color=SAND,
                                intensity=2.0)
        self.world = sc.add_frame("/world", wxyz=Z_DOWN_TO_UP, show_axes=False)
        TX, TY, TZ = self.geom.tank
        sc.add_line_segments("/world/tank/edges", tank_edges(TX, TY, TZ), (90, 110, 130), thickness=0.006)
        # the water surface as a blue grid: a translucent mesh here washed out the whole view
        self.water = sc.add_grid("/world/tank/surface", width=TX[1] - TX[0], height=TY[1] - TY[0],
                                 position=(np.mean(TX), np.mean(TY), TZ[0]), cell_size=0.1,
                                 section_size=0.5, cell_color=(150, 200, 240), section_color=(60, 140, 220),
                                 plane_color=(70, 150, 220), plane_opacity=0.08, shadow_opacity=0.0)
        v, f = rect(TX, TY, TZ[1])
        sc.add_mesh_simple("/world/tank/bottom", v, f, color=SAND, side="double", cast_shadow=False)
        sc.add_grid("/world/tank/grid", width=TX[1] - TX[0], height=TY[1] - TY[0],
                    position=(np.mean(TX), np.mean(TY), TZ[1] - 0.002), cell_size=0.25,
                    section_size=1.0, plane="xy")
        if len(geoms) == 1:  # a single fish: the nodes it always had
            self.members = [FishNodes(server, self.geom, "/world/fish", "/world/trail", self.TRAIL_COLOR)]
        else:
            sc.add_frame("/world/school", show_axes=False)
            sc.add_frame("/world/trails", show_axes=False)
            self.members = [FishNodes(server, g, f"/world/school/{g.prefix}", f"/world/trails/{g.prefix}",
                                      self.SCHOOL_TRAILS[i % len(self.SCHOOL_TRAILS)], label=g.prefix)
                            for i, g in enumerate(geoms)]
        self.last: Frame | None = None

    # the first fish's nodes, by the names a single-fish scene always had
    fish = property(lambda self: self.members[0].fish)
    body = property(lambda self: self.members[0].body)
    fins = property(lambda self: self.members[0].fins)
    axes = property(lambda self: self.members[0].axes)
    arrows = property(lambda self: self.members[0].arrows)
    trail = property(lambda self: self.members[0].trail)
    trail_xyz = property(lambda self: self.members[0].trail_xyz)

    # ----------------------------------------------------------------------------- per frame
    def fin_quaternion(self, fin: Fin, zeta: float) -> np.ndarray:
        return axis_quaternion(fin.axis, fin.sign * zeta)

    def show(self, frame: Frame, forces: bool = False, follow: bool = False) -> None:
        """Pose every node (call inside ``server.atomic()`` so a client sees one consistent frame).

        ``follow`` keeps the (picked) fish at the viewer's origin by shifting the whole world instead
        of steering each client's camera: every tab follows, and the user's orbiting is never fought.
        """
        self.world.position = -_to_viser(frame.position) if follow else np.zeros(3)
        for nodes, own in zip(self.members, frame.of_each()):
            nodes.show(own, forces, self.force_scale)
        self.last = frame

    def set_visible(self, what: str, visible: bool) -> None:
        """``what``: "axes" or "trail", on every fish."""
        for nodes in self.members:
            setattr(getattr(nodes, what), "visible", bool(visible))

    def add_trail_point(self, frame_or_position) -> None:
        """Every fish's position of a :class:`Frame` (or one position, for a single fish)."""
        if isinstance(frame_or_position, Frame):
            for nodes, own in zip(self.members, frame_or_position.of_each()):
                nodes.add_trail_point(own.position)
        else:
            self.members[0].add_trail_point(frame_or_position)

    def clear_trail(self) -> None:
        for nodes in self.members:
            nodes.clear_trail()

    def draw_trail(self) -> None:
        for nodes in self.members:
            nodes.draw_trail()


# ------------------------------------------------------------------------------ closed loops
class LoopMarkers:
    """What a closed-loop assembly adds to the scene: its waypoints (acceptance spheres, the current
    one green, reached ones grey), the depth set-point as a translucent plane under the fish, the
    heading set-point as an arrow from it, and the planar position readings of sensors (camera,
    track filter) as small spheres.  Everything hangs under ``/world`` (inertial, Z down)."""

    WAYPOINT = (220, 40, 40)
    CURRENT = (40, 180, 60)
    REACHED = (150, 150, 150)
    SETPOINT = (30, 120, 230)
    READING = {0: (90, 90, 90), 1: (0, 190, 200)}

    def __init__(self, server, loops, waypoints, readings=()):
        sc = server.scene
        self.loops, self.waypoints = loops, waypoints
        self.spheres, self.labels = [], []
        for w in waypoints:
            for k, p in enumerate(w.points):
                self.spheres.append(sc.add_icosphere(f"/world/waypoints/{w.block}/{k}", radius=max(w.radius, 0.03),
                                                     color=self.WAYPOINT, wireframe=True, position=p, cast_shadow=False))
                sc.add_icosphere(f"/world/waypoints/{w.block}/{k}/centre", radius=0.015, color=self.WAYPOINT,
                                 cast_shadow=False)
                self.labels.append(sc.add_label(f"/world/waypoints/{w.block}/{k}/label",
                                                f"waypoint {k} (Z {p[2]:.2f} m)", anchor="bottom-center"))
        self.depth_loop = next((lp for lp in loops if lp.true is not None and lp.true.channels == ["Z"]), None)
        self.heading_loop = next((lp for lp in loops if lp.measured.unit == "deg" and lp.quantity == "yaw"), None)
        self.depth_plane = self.heading = None
        if self.depth_loop is not None:
            v, f = rect((-0.3, 0.3), (-0.3, 0.3), 0.0)
            self.depth_plane = sc.add_mesh_simple("/world/setpoint/depth", v, f, color=self.SETPOINT, opacity=0.25,
                                                  side="double", cast_shadow=False)
            self.depth_label = sc.add_label("/world/setpoint/depth/label", "depth set-point", anchor="top-left")
            self.depth_label.position = (0.3, 0.3, 0.0)
        if self.heading_loop is not None:
            self.heading = sc.add_arrows("/world/setpoint/heading", np.zeros((1, 2, 3)), self.SETPOINT,
                                         shaft_radius=0.004, head_radius=0.012, head_length=0.03)
        self.readings = {}
        for k, (label, ref) in enumerate(readings):
            self.readings[ref] = sc.add_icosphere(f"/world/readings/{label}", radius=0.02,
                                                  color=self.READING[k % 2], cast_shadow=False)
        self.values: dict = {}

    def show(self, position, values: dict) -> None:
        """``values``: 'index' (current waypoint), 'depth_ref', 'yaw_ref' [deg], and per reading ref its
        planar position; absent keys leave a marker where it is."""
        self.values = values
        if "index" in values and self.waypoints:
            i = int(round(values["index"]))
            for k, s in enumerate(self.spheres):
                s.color = self.CURRENT if k == i else self.REACHED if k < i else self.WAYPOINT
        if self.depth_plane is not None and "depth_ref" in values:
            self.depth_plane.position = (position[0], position[1], values["depth_ref"])
        if self.heading is not None and "yaw_ref" in values:
            psi = np.radians(values["yaw_ref"])
            p = np.asarray(position, float)
            self.heading.points = np.array([[p, p + 0.35 * np.array([np.cos(psi), np.sin(psi), 0.0])]])
        for ref, handle in self.readings.items():
            if ref in values:
                xy = values[ref]
                handle.position = (xy[0], xy[1], position[2])
