"""The MuJoCo cell, built from the task spec itself: the robots are the URDF files the compiler
read (MuJoCo imports them; nothing is modelled twice), placed at the spec's base poses; the
workpiece, probe, laser and cameras sit at the spec's frames.

- physics at 2 kHz, control at 500 Hz; each arm joint has an industrial velocity interface:
  MuJoCo's integrated-velocity servo (the command integrates into a position reference, held
  by force = kp (q_ref - q) - kv qdot), with gravity compensation in the arm bodies;
- robot 1 holds a plate whose contour is ``Contour`` (unknown to the controller) and whose
  front face is offset and tilted from the modelled ``workpiece`` frame by ``front_plane_error``
  (height, rotation about x, about y: the task's front-plane uncertainty, same order);
- robot 2 holds the probe (a cylinder of the spec's radius R) through a 6-axis force/torque
  sensor and a compliant mount: two slide joints across the probe axis with stiffness K (the
  spec's contact stiffness, 5000 N/m) and critical damping. The contact itself is stiff, so
  the mount sets the contact stiffness, as a compliant probe does on a real robot;
- a rangefinder at the ``laser`` frame measures along the beam to the front face.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from itascc import se3
from itascc.sim.paper.contour import Contour, default_contour
from itascc.sim.plant import add_velocity_servo
from itascc.spec.schema import TaskSpec
from itascc.vision.geometry import CameraRig


@dataclass(frozen=True)
class SceneConfig:
    # 2 kHz physics: at 1 kHz the stiff probe contact chatters (experiment 1's force RMS 2.5 N
    # against 1.5 N at 2 kHz)
    timestep: float = 0.0005
    servo_kp: float = 100000.0  # N m / rad (an industrial arm is stiff in position)
    servo_kv: float = 2000.0  # N m s / rad
    armature: float = 0.05  # kg m^2, rotor inertia at each joint
    contour: Contour = field(default_factory=default_contour)
    thickness: float = 0.03  # m, plate behind its front face
    front_plane_error: tuple[float, float, float] = (0.002, 0.01, -0.008)  # m, rad, rad
    probe_length: float = 0.08
    probe_mass: float = 0.2
    # contacts are found this far out (sliding contact would flicker without) and MuJoCo pushes
    # from there: the collision cylinder is that much thinner, so the probe acts with radius R
    contact_margin: float = 0.002
    friction: float = 0.05
    # "velocity": the joints behind integrated-velocity servos (the velocity scheme's
    # industrial interface); "torque": motors at the joints, torques limited to the URDF's
    # effort (the UR5 datasheet's 150 / 150 / 150 / 28 / 28 / 28 N m), no gravity
    # compensation in the arms (the acceleration scheme's controller holds them through h)
    actuation: str = "velocity"
    # the probe mount's stiffness in the plant (N/m); None: the spec's K (the model's)
    mount_stiffness: float | None = None
    # frame roles: names of the spec's frames
    workpiece: str = "workpiece"
    probe: str = "probe"
    laser: str = "laser"
    camera1: str = "camera1"
    camera2: str = "camera2"
    holder: str = "robot1"
    prober: str = "robot2"
    n_persons: int = 3
    # the horizontal laser scanner, fixed in the cell behind robot 1 at leg height, looking at
    # the people's side of the cell (a SICK-like 180 degrees, 1 degree a beam, 8 m)
    scanner_pos: tuple[float, float, float] = (-0.6, 0.0, 0.3)
    scanner_heading: float = np.pi  # rad, the direction of the middle beam in the world
    scanner_beams: int = 181
    scanner_range: float = 8.0


@dataclass
class Scene:
    model: mujoco.MjModel
    spec: TaskSpec
    config: SceneConfig
    qpos_adr: np.ndarray  # (n_q,) qpos address of each task joint, in the task's q order
    qvel_adr: np.ndarray
    actuators: np.ndarray  # (n_q,) actuator of each task joint
    sensors: dict[str, tuple[int, int]]  # name -> (address, dimension) in sensordata

    def read(self, data: mujoco.MjData, name: str) -> np.ndarray:
        adr, dim = self.sensors[name]
        return data.sensordata[adr:adr + dim].copy()


def _quat(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).ravel())
    return q


def _frame(spec: TaskSpec, name: str):
    for f in spec.frames:
        if f.name == name:
            return f
    raise KeyError(f"the task has no frame {name!r}")


def const_pose(spec: TaskSpec, name: str) -> tuple[str, np.ndarray]:
    """(robot/link parent, T_link_frame) of a frame fixed to a robot link by constants."""
    f = _frame(spec, name)
    T = se3.pose_matrix(f.offset.xyz, f.offset.rpy)
    if f.motions:
        raise ValueError(f"frame {name} moves with uncertainty coordinates; the scene places "
                         "only constant frames")
    if "/" not in f.parent:
        parent, T_pp = const_pose(spec, f.parent)
        return parent, T_pp @ T
    return f.parent, T


def plate_mesh(contour: Contour, thickness: float, ds: float = 0.002) -> list[float]:
    """Vertices of the plate (MuJoCo takes their convex hull): the contour at z = 0 and at
    z = -thickness."""
    pts, _, _ = contour.sample(ds)
    top = np.c_[pts, np.zeros(len(pts))]
    bot = np.c_[pts, -thickness * np.ones(len(pts))]
    return np.vstack([top, bot]).ravel().tolist()


def wood_texture(n: int = 512, seed: int = 7) -> np.ndarray:
    """(n, n, 3) uint8 procedural wood: growth rings distorted by smooth noise, light earlywood
    and dark latewood bands, fine grain streaks and a per-pixel speckle (the plate is no one
    colour: its hue, saturation and value all vary)."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:n, 0:n] / n

    def smooth_noise(cells: int) -> np.ndarray:
        g = rng.standard_normal((cells + 1, cells + 1))
        u = x * cells
        v = y * cells
        i, j = np.minimum(u.astype(int), cells - 1), np.minimum(v.astype(int), cells - 1)
        fu, fv = u - i, v - j
        fu, fv = fu * fu * (3 - 2 * fu), fv * fv * (3 - 2 * fv)
        return ((g[j, i] * (1 - fu) + g[j, i + 1] * fu) * (1 - fv)
                + (g[j + 1, i] * (1 - fu) + g[j + 1, i + 1] * fu) * fv)

    warp = 0.08 * smooth_noise(4) + 0.03 * smooth_noise(12)
    r = np.hypot(x - 0.3 + warp, 0.15 * (y - 1.7)) * 14.0 + 2.0 * smooth_noise(3)
    ring = 0.5 + 0.5 * np.sin(2 * np.pi * r) ** 3
    streak = 0.5 + 0.5 * smooth_noise(64) * 0.6
    light = np.array([0.80, 0.60, 0.36])
    dark = np.array([0.50, 0.30, 0.14])
    c = light + (dark - light) * (0.7 * ring + 0.3 * streak)[..., None]
    c *= 1.0 + 0.06 * rng.standard_normal((n, n, 1))
    c += 0.03 * rng.standard_normal((n, n, 3))
    return (np.clip(c, 0, 1) * 255).astype(np.uint8)


def _add_materials(s: mujoco.MjSpec) -> None:
    """The visual look only (no effect on geometry, collision or physics): a wood plate, a
    speckled concrete floor, plaster walls and a grey-blue sky (camera 2 looks past the plate
    at whatever is behind it: the plate must not be separable by one colour channel)."""
    n = 512
    wood = s.add_texture(name="wood", type=mujoco.mjtTexture.mjTEXTURE_2D, width=n, height=n,
                         nchannel=3)
    wood.data = wood_texture(n).tobytes()
    mat = s.add_material(name="wood", texrepeat=[2.5, 2.5], texuniform=True)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "wood"
    floor = s.add_texture(name="floor", type=mujoco.mjtTexture.mjTEXTURE_2D,
                          builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, width=256, height=256,
                          rgb1=[0.55, 0.50, 0.42], rgb2=[0.47, 0.43, 0.38],
                          mark=mujoco.mjtMark.mjMARK_RANDOM, random=0.15,
                          markrgb=[0.70, 0.55, 0.35])
    mat = s.add_material(name="floor", texrepeat=[4, 4], texuniform=True)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = floor.name
    wall = s.add_texture(name="wall", type=mujoco.mjtTexture.mjTEXTURE_2D,
                         builtin=mujoco.mjtBuiltin.mjBUILTIN_FLAT, width=128, height=128,
                         rgb1=[0.78, 0.74, 0.66], mark=mujoco.mjtMark.mjMARK_RANDOM,
                         random=0.3, markrgb=[0.6, 0.5, 0.4])
    mat = s.add_material(name="wall", texrepeat=[3, 3], texuniform=True)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = wall.name
    s.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                  builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, width=256, height=256,
                  rgb1=[0.62, 0.66, 0.72], rgb2=[0.25, 0.24, 0.22])


def _paint_robots(s: mujoco.MjSpec, robots: list[str]) -> None:
    """The UR5's own colours on the arms' visual geoms: light grey-blue links alternating with
    dark grey joints (robot 1 a shade lighter)."""
    paints = [([0.70, 0.74, 0.78, 1], [0.28, 0.28, 0.30, 1]),
              ([0.55, 0.62, 0.70, 1], [0.22, 0.23, 0.26, 1])]
    for k, name in enumerate(robots):
        main, dark = paints[k % len(paints)]
        geoms = [g for b in s.bodies if b.name.startswith(f"{name}/") for g in b.geoms]
        for i, g in enumerate(geoms):
            g.rgba = main if i % 2 == 0 else dark


def build_scene(spec: TaskSpec, config: SceneConfig | None = None) -> Scene:
    cfg = config or SceneConfig()
    s = mujoco.MjSpec()
    s.compiler.degree = False
    s.option.timestep = cfg.timestep
    s.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    s.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    s.visual.global_.offwidth = 640
    s.visual.global_.offheight = 480
    w = s.worldbody
    _add_materials(s)
    w.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[8, 8, 0.1],
               rgba=[1, 1, 1, 1], material="floor", contype=0, conaffinity=0)
    w.add_light(pos=[0, 0, 4], dir=[0, 0, -1], diffuse=[0.8, 0.8, 0.8])
    w.add_light(pos=[-3, 0, 3], dir=[0, 0, -1], diffuse=[0.6, 0.6, 0.6])
    s.visual.headlight.ambient = [0.35, 0.35, 0.35]
    s.visual.map.znear = 0.001  # of the model's extent (~10 m): camera 2 is 16 cm from its target
    for r in spec.robots:
        arm = mujoco.MjSpec.from_file(str(r.urdf))
        T = se3.pose_matrix(r.base.xyz, r.base.rpy)
        frame = w.add_frame(pos=T[:3, 3], quat=_quat(T[:3, :3]))
        root = arm.worldbody.first_body()
        frame.attach_body(root, f"{r.name}/", "")
    for b in s.bodies:
        if "/" in b.name and cfg.actuation == "velocity":
            b.gravcomp = 1.0
    payload = []  # torque mode: the tools' weight compensated, as a payload setting does
    for g in s.geoms:  # the arms do not collide (the task keeps them apart)
        if "/" in g.name or g.name == "":
            g.contype = 0
            g.conaffinity = 0
    _paint_robots(s, [r.name for r in spec.robots])

    # the workpiece on robot 1, with its front-plane error
    parent, T_lw = const_pose(spec, cfg.workpiece)
    dz, ax, ay = cfg.front_plane_error
    T_err = se3.pose_matrix((0, 0, dz), (0, 0, 0))
    T_err[:3, :3] = se3.rpy_matrix((ax, 0, 0)) @ se3.rpy_matrix((0, ay, 0))
    T_plate = T_lw @ T_err
    holder = s.body(parent)
    plate = holder.add_body(name="plate", pos=T_plate[:3, 3], quat=_quat(T_plate[:3, :3]))
    payload.append(plate)
    verts = plate_mesh(cfg.contour, cfg.thickness)
    s.add_mesh(name="plate_mesh", uservert=verts)
    plate.add_geom(name="plate", type=mujoco.mjtGeom.mjGEOM_MESH, meshname="plate_mesh",
                   rgba=[1, 1, 1, 1], material="wood", friction=[cfg.friction, 0.005, 0.0001],
                   solref=[0.002, 1.0], solimp=[0.99, 0.999, 0.0005, 0.5, 2], mass=0.8)
    plate.add_site(name="front_face", pos=[0, 0, 0])

    # the probe on robot 2: F/T sensor, compliant mount, cylinder
    K = float(spec.constants.get("K", 5000.0))
    if cfg.mount_stiffness is not None:
        K = float(cfg.mount_stiffness)
    R = float(spec.constants.get("R", 0.01))
    parent, T_lp = const_pose(spec, cfg.probe)
    flange = s.body(parent)
    mount = flange.add_body(name="probe_mount", pos=[0, 0, 0])
    mount.add_site(name="ft", pos=[0, 0, 0])
    c = 2.0 * np.sqrt(K * cfg.probe_mass)  # critical damping
    probe = mount.add_body(name="probe", pos=[0, 0, 0])
    payload += [mount, probe]
    if cfg.actuation == "torque":
        for b in payload:
            b.gravcomp = 1.0
    for axis, jn in ((T_lp[:3, 0], "probe_x"), (T_lp[:3, 1], "probe_y")):
        jnt = probe.add_joint(name=jn, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=axis,
                              range=[-0.03, 0.03])
        jnt.stiffness = [K, 0.0, 0.0] if np.ndim(jnt.stiffness) else K
        jnt.damping = [c, 0.0, 0.0] if np.ndim(jnt.damping) else c
    probe.add_geom(name="probe", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                   pos=T_lp[:3, 3], quat=_quat(T_lp[:3, :3]),
                   size=[R - cfg.contact_margin, cfg.probe_length / 2], rgba=[0.2, 0.2, 0.25, 1],
                   friction=[cfg.friction, 0.005, 0.0001], mass=cfg.probe_mass,
                   solref=[0.004, 1.0], solimp=[0.99, 0.999, 0.0005, 0.5, 2],
                   margin=cfg.contact_margin, gap=cfg.contact_margin)
    probe.add_site(name="probe_tip", pos=T_lp[:3, 3], quat=_quat(T_lp[:3, :3]))
    mount.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.03, 0.01], mass=0.3,
                   contype=0, conaffinity=0, rgba=[0.5, 0.5, 0.55, 1])

    # laser distance sensor: MuJoCo's rangefinder looks along its site's +z (the task's laser
    # frame has z back along the beam)
    parent, T_ll = const_pose(spec, cfg.laser)
    T_beam = T_ll @ se3.pose_matrix((0, 0, 0), (np.pi, 0, 0))
    s.body(parent).add_site(name="laser", pos=T_beam[:3, 3], quat=_quat(T_beam[:3, :3]))

    # cameras: the task's camera frames have z along the ray and x up in the image; MuJoCo's
    # look along -z with y up
    for name in (cfg.camera1, cfg.camera2):
        parent, T_lc = const_pose(spec, name)
        Rm = np.column_stack([T_lc[:3, 1], T_lc[:3, 0], -T_lc[:3, 2]])
        s.body(parent).add_camera(name=name, pos=T_lc[:3, 3], quat=_quat(Rm), fovy=50.0)

    # persons: mocap bodies (legs, body, head) moved along their scripted paths
    for i in range(cfg.n_persons):
        body = w.add_body(name=f"person{i}", mocap=True, pos=[-6.0 - i, 0.0, 0.0])
        for side in (-0.1, 0.1):
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0, side, 0.05, 0, side, 0.85],
                          size=[0.07, 0, 0], rgba=[0.2, 0.25, 0.5, 1], contype=0, conaffinity=0)
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0, 0, 0.95, 0, 0, 1.45],
                      size=[0.18, 0, 0], rgba=[0.7, 0.3, 0.25, 1], contype=0, conaffinity=0)
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, pos=[0, 0, 1.7], size=[0.11, 0, 0],
                      rgba=[0.9, 0.75, 0.6, 1], contype=0, conaffinity=0)
    # the cell's walls and a pillar: the static environment the people tracker learns
    for name, pos, size in (("wall_back", [-7.5, 0, 1.2], [0.1, 6.0, 1.2]),
                            ("wall_left", [-3.5, 6.0, 1.2], [4.0, 0.1, 1.2]),
                            ("wall_right", [-3.5, -6.0, 1.2], [4.0, 0.1, 1.2])):
        w.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, pos=pos, size=size,
                   rgba=[1, 1, 1, 1], material="wall", contype=0, conaffinity=0, group=3)
    w.add_geom(name="pillar", type=mujoco.mjtGeom.mjGEOM_CYLINDER, pos=[-5.5, -2.5, 1.2],
               size=[0.2, 1.2, 0], rgba=[0.6, 0.6, 0.6, 1], contype=0, conaffinity=0)
    sx, sy, sz = cfg.scanner_pos
    w.add_geom(name="scanner", type=mujoco.mjtGeom.mjGEOM_BOX, pos=[sx, sy, sz / 2],
               size=[0.05, 0.05, sz / 2], rgba=[0.9, 0.8, 0.1, 1], contype=0, conaffinity=0)
    w.add_camera(name="overview", pos=[1.9, -1.7, 1.5], fovy=60.0,
                 mode=mujoco.mjtCamLight.mjCAMLIGHT_TARGETBODY, targetbody="world")

    # velocity servos (or motors) on the task's joints
    q_names = [(r.name, j) for r in spec.robots for j in r.joints or ()]
    efforts = {r.name: _efforts(r.urdf) for r in spec.robots} if cfg.actuation == "torque" \
        else {}
    for rname, j in q_names:
        jt = s.joint(f"{rname}/{j}")
        jt.armature = cfg.armature
        if cfg.actuation == "torque":  # a motor: force = ctrl, within the joint's effort
            act = s.add_actuator(name=f"{rname}/{j}", target=f"{rname}/{j}",
                                 trntype=mujoco.mjtTrn.mjTRN_JOINT)
            act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
            act.gainprm[0] = 1.0
            act.biastype = mujoco.mjtBias.mjBIAS_NONE
            if j not in efforts[rname]:
                raise ValueError(f"robot {rname}: joint {j} has no effort limit in its URDF "
                                 "(a torque-mode plant needs it)")
            act.ctrllimited = True
            act.ctrlrange = [-efforts[rname][j], efforts[rname][j]]
            continue
        act = add_velocity_servo(s, f"{rname}/{j}", cfg.servo_kp, cfg.servo_kv, 2 * np.pi)
        act.forcelimited = True
        act.forcerange = [-600.0, 600.0]

    s.add_sensor(name="ft_force", type=mujoco.mjtSensor.mjSENS_FORCE, objname="ft",
                 objtype=mujoco.mjtObj.mjOBJ_SITE)
    s.add_sensor(name="ft_torque", type=mujoco.mjtSensor.mjSENS_TORQUE, objname="ft",
                 objtype=mujoco.mjtObj.mjOBJ_SITE)
    rf = s.add_sensor(name="laser", type=mujoco.mjtSensor.mjSENS_RANGEFINDER, objname="laser",
                      objtype=mujoco.mjtObj.mjOBJ_SITE)
    rf.intprm[0] = 1  # data: the distance
    model = s.compile()
    qpos = np.array([model.joint(f"{r}/{j}").qposadr[0] for r, j in q_names])
    qvel = np.array([model.joint(f"{r}/{j}").dofadr[0] for r, j in q_names])
    acts = np.array([model.actuator(f"{r}/{j}").id for r, j in q_names])
    sensors = {model.sensor(i).name: (int(model.sensor_adr[i]), int(model.sensor_dim[i]))
               for i in range(model.nsensor)}
    return Scene(model, spec, cfg, qpos, qvel, acts, sensors)


def _efforts(urdf) -> dict[str, float]:
    """The URDF's effort limits (N m or N), by joint."""
    import xml.etree.ElementTree as ET

    out = {}
    for jt in ET.parse(urdf).getroot().findall("joint"):
        lim = jt.find("limit")
        if lim is not None and lim.get("effort"):
            out[jt.get("name")] = float(lim.get("effort"))
    return out


def scan_angles(cfg: SceneConfig) -> np.ndarray:
    """World headings of the scanner's beams, from its right to its left."""
    n = cfg.scanner_beams
    return cfg.scanner_heading + (np.arange(n) / (n - 1) - 0.5) * np.pi


def scan_origin(cfg: SceneConfig) -> np.ndarray:
    """(x, y, z) in the world where the beams start: the front of the scanner's housing."""
    pnt = np.array(cfg.scanner_pos, dtype=float)
    pnt[0] += 0.06 * np.cos(cfg.scanner_heading)
    pnt[1] += 0.06 * np.sin(cfg.scanner_heading)
    return pnt


def scan(scene: Scene, data: mujoco.MjData, rng: np.random.Generator | None = None,
         sigma: float = 0.01) -> np.ndarray:
    """One sweep of the laser scanner: (beams,) ranges in m, the sensor's maximum where a beam
    hits nothing, Gaussian range noise ``sigma``. Beam k points at
    heading + (k / (n - 1) - 1/2) pi."""
    cfg = scene.config
    n = cfg.scanner_beams
    ang = scan_angles(cfg)
    vec = np.c_[np.cos(ang), np.sin(ang), np.zeros(n)].ravel()
    pnt = scan_origin(cfg)
    dist = np.zeros(n)
    geomid = np.zeros(n, dtype=np.int32)
    mujoco.mj_multiRay(scene.model, data, pnt, vec, None, 1, -1, geomid, dist, None, n,
                       cfg.scanner_range)
    dist[(dist < 0) | (dist > cfg.scanner_range)] = cfg.scanner_range
    if rng is not None and sigma > 0:
        hit = dist < cfg.scanner_range
        dist[hit] += sigma * rng.standard_normal(int(hit.sum()))
    return dist


def reset(scene: Scene, data: mujoco.MjData, q: np.ndarray) -> None:
    """Joints at q, their servos holding q."""
    mujoco.mj_resetData(scene.model, data)
    data.qpos[scene.qpos_adr] = q
    adr = scene.model.actuator_actadr[scene.actuators]
    if np.all(adr >= 0):  # servos: their references hold q (motors have no state)
        data.act[adr] = q
    mujoco.mj_forward(scene.model, data)


def camera_rig(scene: Scene) -> CameraRig:
    """What camera 2's estimator reads of the cell: the modelled workpiece frame's constant
    pose on its robot link (not the plate body, which carries the front-plane error), camera
    2, the probe's site and the spec's probe radius R."""
    cfg = scene.config
    parent, T_link_wp = const_pose(scene.spec, cfg.workpiece)
    return CameraRig(plane_body=parent, T_body_plane=T_link_wp, camera=cfg.camera2,
                     probe_site="probe_tip",
                     probe_radius=float(scene.spec.constants.get("R", 0.01)))
