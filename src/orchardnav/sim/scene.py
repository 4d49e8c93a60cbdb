"""Build the MuJoCo model of an orchard and the quadrotor from an `OrchardSpec` (MjSpec API).

Trunks, canopies and branches are static collision geometry; the quadrotor is a free body
driven by four rotor thrusts (site actuators with a first-order lag). Quaternions (w, x, y, z).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from scipy.ndimage import zoom

from orchardnav.sim import constants as C
from orchardnav.world.spec import OrchardSpec

GROUND_TEXTURE_PX = 256
"""Side of the ground texture tile, pixels (one tile spans one row spacing)."""


def ground_texture(spec: OrchardSpec, seed: int) -> np.ndarray:
    """(H, W, 3) uint8 tile: soil with noise, a grass strip centred on the tile's top/bottom edge.

    The tile spans one row spacing along y (image rows) so the strips line up with the tree rows.
    """
    n = GROUND_TEXTURE_PX
    rng = np.random.default_rng(seed)
    v = (np.arange(n) + 0.5) / n * spec.row_spacing  # metres across the tile
    dist = np.minimum(v, spec.row_spacing - v)  # to the nearest tree row
    grass = (dist < spec.ground.grass_strip_width / 2)[:, None]
    soil = np.asarray(spec.ground.soil_rgb)
    grass_rgb = np.asarray(spec.ground.grass_rgb)
    base = np.where(grass[..., None], grass_rgb, soil)  # (n, 1, 3)
    noise = rng.normal(0.0, 1.0, (n, n, 1))
    # Coarse blotches plus fine grain, so the ground shows motion and texture.
    coarse = zoom(rng.normal(0.0, 1.0, (n // 16, n // 16)), 16, order=1, mode="grid-wrap")[..., None]
    img = base * (1.0 + 0.10 * noise + 0.08 * coarse)
    return (np.clip(img, 0.0, 1.0) * 255).astype(np.uint8)


def _add_ground_and_sky(ms: mujoco.MjSpec, spec: OrchardSpec) -> None:
    light = spec.lighting
    sky = ms.add_texture(
        name="sky",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        width=64,
        height=64,
    )
    sky.rgb1 = list(light.sky_top_rgb)
    sky.rgb2 = list(light.sky_horizon_rgb)
    img = ground_texture(spec, spec.seed)
    tex = ms.add_texture(
        name="ground",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        width=img.shape[1],
        height=img.shape[0],
        nchannel=3,
    )
    tex.data = img.tobytes()
    # MuJoCo repeats a uniform texture ``texrepeat`` times per two metres on a plane: one tile
    # per row spacing.
    mat = ms.add_material(
        name="ground",
        texuniform=True,
        texrepeat=[2.0 / spec.row_spacing, 2.0 / spec.row_spacing],
        reflectance=0.0,
    )
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "ground"
    # Half sizes in whole row spacings and the centre on a tree row, so the texture tiles (one
    # row spacing each) put their grass strips under the tree rows.
    rs = spec.row_spacing
    half_x = math.ceil((spec.row_length / 2 + 60.0) / rs) * rs
    half_y = math.ceil((spec.n_tree_rows * rs / 2 + 40.0) / rs) * rs
    cy = round((spec.n_tree_rows - 1) / 2) * rs
    cx = round(spec.row_length / 2 / rs) * rs
    ms.worldbody.add_geom(
        name=C.GROUND_GEOM,
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[half_x, half_y, 0.1],
        pos=[cx, cy, 0.0],
        material="ground",
        contype=0,
        conaffinity=1,
    )
    ms.worldbody.add_light(
        name="sun",
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        dir=list(light.sun_direction),
        diffuse=list(light.sun_rgb),
        ambient=list(light.ambient_rgb),
        specular=[0.1, 0.1, 0.1],
        castshadow=False,
        pos=[0, 0, 50],
    )


def _add_trees(ms: mujoco.MjSpec, spec: OrchardSpec) -> None:
    for k, tree in enumerate(spec.trees):
        prefix = f"{C.TREE_GEOM_PREFIX}{k}_"
        base = [tree.base[0], tree.base[1], 0.0]
        ms.worldbody.add_geom(
            name=prefix + "trunk",
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            size=[tree.trunk_radius, 0, 0],
            fromto=base + [tree.top[0], tree.top[1], tree.top[2] + 0.3],
            rgba=list(tree.bark_rgba),
            contype=0,
            conaffinity=1,
        )
        for j, c in enumerate(tree.canopies):
            ms.worldbody.add_geom(
                name=f"{prefix}canopy{j}",
                type=mujoco.mjtGeom.mjGEOM_ELLIPSOID,
                size=list(c.radii),
                pos=list(c.center),
                rgba=list(c.rgba),
                contype=0,
                conaffinity=1,
            )
        for j, b in enumerate(tree.branches):
            ms.worldbody.add_geom(
                name=f"{prefix}branch{j}",
                type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                size=[b.radius, 0, 0],
                fromto=list(b.start) + list(b.end),
                rgba=list(tree.bark_rgba),
                contype=0,
                conaffinity=1,
            )


def _add_drone(ms: mujoco.MjSpec, camera_pitch: float) -> None:
    body = ms.worldbody.add_body(name=C.DRONE_BODY, pos=[C.START_X, 0.0, 1.8])
    body.add_freejoint(name="drone_free")
    body.mass = C.MASS
    body.inertia = list(C.INERTIA)
    body.ipos = [0.0, 0.0, 0.0]
    body.iquat = [1.0, 0.0, 0.0, 0.0]
    body.explicitinertial = True
    body.add_geom(
        name=C.DRONE_GEOM,
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[C.COLLISION_RADIUS, C.COLLISION_HALF_HEIGHT, 0],
        rgba=[0.1, 0.1, 0.1, 0.0],
        contype=1,
        conaffinity=0,
        mass=0.0,
        group=3,
    )
    for i, (name, ang) in enumerate(zip(C.ROTOR_SITES, C.ROTOR_ANGLES, strict=True)):
        pos = [C.ARM_LENGTH * math.cos(ang), C.ARM_LENGTH * math.sin(ang), 0.03]
        body.add_site(name=name, pos=pos, size=[0.01, 0, 0])
        body.add_geom(
            name=f"arm{i}",
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            size=[0.012, 0, 0],
            fromto=[0, 0, 0] + pos,
            rgba=[0.15, 0.15, 0.15, 1],
            contype=0,
            conaffinity=0,
            mass=0.0,
            group=2,
        )
    # Camera looking along body +x (MuJoCo cameras look along their −z, with +y up), pitched
    # down by ``camera_pitch`` (rad) about body y.
    c, s = math.cos(camera_pitch), math.sin(camera_pitch)
    body.add_camera(
        name=C.CAMERA_NAME,
        pos=list(C.CAMERA_OFFSET),
        xyaxes=[0.0, -1.0, 0.0, s, 0.0, c],
        fovy=C.CAMERA_HFOV_DEG,
    )


def build_model(spec: OrchardSpec, physics_dt: float, camera_pitch: float = 0.0) -> mujoco.MjModel:
    """Compile the orchard and the quadrotor into an `MjModel`.

    Args:
        spec: the orchard.
        physics_dt: physics time step, s.
        camera_pitch: downward tilt of the front camera, rad (positive looks down).
    """
    ms = mujoco.MjSpec()
    ms.modelname = f"orchard_{spec.preset}_{spec.seed}"
    ms.option.timestep = physics_dt
    ms.option.gravity = [0.0, 0.0, -C.GRAVITY]
    ms.option.integrator = mujoco.mjtIntegrator.mjINT_RK4
    # Rendering settings that keep a CPU (llvmpipe) frame cheap: no shadows, no multisampling,
    # few slices per primitive (REFERENCE.md: 367 ms → ≈ 22 ms a frame).
    ms.visual.quality.shadowsize = 0
    ms.visual.quality.offsamples = 0
    ms.visual.quality.numslices = 10
    ms.visual.quality.numstacks = 6
    ms.visual.headlight.active = False
    ms.visual.map.znear = 0.05
    ms.visual.map.zfar = 12.0
    ms.stat.extent = 20.0
    _add_ground_and_sky(ms, spec)
    _add_trees(ms, spec)
    _add_drone(ms, camera_pitch)
    for name, spin in zip(C.ROTOR_SITES, C.ROTOR_SPIN, strict=True):
        ms.add_actuator(
            name=name,
            target=name,
            trntype=mujoco.mjtTrn.mjTRN_SITE,
            dyntype=mujoco.mjtDyn.mjDYN_FILTEREXACT,
            dynprm=[C.ROTOR_TIME_CONSTANT] + [0] * 9,
            gear=[0, 0, 1, 0, 0, spin * C.YAW_MOMENT_COEFF],
            ctrlrange=[0.0, C.ROTOR_MAX_THRUST],
            ctrllimited=True,
        )
    return ms.compile()
