"""The front camera: headless MuJoCo rendering that draws only what the camera can see.

Static geometry (trees, branches) outside the view frustum, beyond the fog, or thinner than
half a pixel is moved into a hidden geom group before each frame, so the cost per frame does
not grow with the orchard's size. Distant trees fade into haze (fog), so the far cut-off is
invisible. Images are uint8 (H, W, 3) RGB.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from orchardnav.sim import constants as C

HIDDEN_GROUP = 5
"""Geom group the culled geoms are moved to; it is switched off when rendering."""
FOG_START = 22.0
"""Distance where haze begins, m."""
FOG_END = 42.0
"""Distance where haze is complete; nothing farther is drawn, m."""
MIN_PIXELS = 0.5
"""A geom whose thickness projects below this many pixels is not drawn (level of detail)."""


def _static_bounds(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Indices, centres (N, 3), bounding radii (N,) and thickness (N,) of tree geoms, m."""
    idx, centers, radii, thick = [], [], [], []
    for i in range(model.ngeom):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, i) or ""
        if not name.startswith(C.TREE_GEOM_PREFIX):
            continue
        size = model.geom_size[i]
        if model.geom_type[i] == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
            r, t = float(size.max()), 2.0 * float(size.min())
        else:  # capsule: size = (radius, half-length)
            r, t = float(size[1] + size[0]), 2.0 * float(size[0])
        idx.append(i)
        centers.append(model.geom_pos[i].copy())
        radii.append(r)
        thick.append(t)
    return np.array(idx, dtype=int), np.array(centers).reshape(-1, 3), np.array(radii), np.array(thick)


def horizontal_to_vertical_fov(hfov: float, width: int, height: int) -> float:
    """Vertical field of view (rad) giving ``hfov`` (rad) across a ``width`` × ``height`` image."""
    return 2.0 * math.atan(math.tan(hfov / 2.0) * height / width)


class FrontCamera:
    """Renders the drone's front camera at one resolution.

    Args:
        model: compiled orchard model (``scene.build_model``).
        width, height: image size, pixels.
        hfov_deg: horizontal field of view, degrees.
        fog_rgb: haze colour (the sky's horizon colour).
        culling: draw only what the camera can see (on by default; off for reference frames).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        width: int = 128,
        height: int = 128,
        hfov_deg: float = C.CAMERA_HFOV_DEG,
        fog_rgb: tuple[float, float, float] = (0.75, 0.8, 0.88),
        culling: bool = True,
    ) -> None:
        if width < 8 or height < 8:
            raise ValueError(f"camera image must be at least 8×8 pixels, got {width}×{height}")
        self.model = model
        self.width, self.height = width, height
        self.hfov = math.radians(hfov_deg)
        self.vfov = horizontal_to_vertical_fov(self.hfov, width, height)
        self.culling = culling
        self.cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, C.CAMERA_NAME)
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        extent = float(model.stat.extent)
        model.vis.map.fogstart = FOG_START / extent
        model.vis.map.fogend = FOG_END / extent
        model.vis.map.znear = 0.04 / extent
        model.vis.map.zfar = (FOG_END + 5.0) / extent
        model.vis.rgba.fog = np.array([*fog_rgb, 1.0], dtype=np.float32)
        self._renderer = mujoco.Renderer(model, height, width)
        self._option = mujoco.MjvOption()
        self._option.geomgroup[HIDDEN_GROUP] = 0
        self._idx, self._centers, self._radii, self._thick = _static_bounds(model)
        self._group0 = model.geom_group[self._idx].copy()
        self._pixel_angle = self.hfov / width
        self.drawn = 0
        """Tree geoms drawn in the last frame."""

    def visible_mask(self, cam_pos: np.ndarray, cam_mat: np.ndarray) -> np.ndarray:
        """(N,) True for tree geoms that can appear in the frame.

        Args:
            cam_pos: (3,) camera position, world ENU, m.
            cam_mat: (3, 3) camera orientation (columns: camera x, y, z in world; it looks along −z).
        """
        right, up, back = cam_mat[:, 0], cam_mat[:, 1], cam_mat[:, 2]
        v = self._centers - cam_pos  # (N, 3)
        depth = -(v @ back)
        r = self._radii
        tan_h, tan_v = math.tan(self.hfov / 2), math.tan(self.vfov / 2)
        inside = (
            (depth > -r)
            & (depth < FOG_END + r)
            & (np.abs(v @ right) < depth * tan_h + r / math.cos(self.hfov / 2))
            & (np.abs(v @ up) < depth * tan_v + r / math.cos(self.vfov / 2))
        )
        # Level of detail: skip geoms thinner than MIN_PIXELS at their distance.
        near = np.maximum(depth - r, 0.05)
        big_enough = self._thick / near / self._pixel_angle >= MIN_PIXELS
        return inside & big_enough

    def render(self, data: mujoco.MjData) -> np.ndarray:
        """The camera frame for the current state: uint8 (height, width, 3) RGB."""
        m = self.model
        m.cam_fovy[self.cam_id] = math.degrees(self.vfov)
        if self.culling:
            mask = self.visible_mask(data.cam_xpos[self.cam_id], data.cam_xmat[self.cam_id].reshape(3, 3))
            groups = np.where(mask, self._group0, HIDDEN_GROUP)
            m.geom_group[self._idx] = groups
            self.drawn = int(mask.sum())
        else:
            m.geom_group[self._idx] = self._group0
            self.drawn = len(self._idx)
        self._renderer.update_scene(data, camera=self.cam_id, scene_option=self._option)
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_FOG] = 1
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = 1
        return self._renderer.render()

    def close(self) -> None:
        """Free the rendering context."""
        self._renderer.close()
