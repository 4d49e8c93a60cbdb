import math

import numpy as np
import pytest

from orchardnav.sim import DisturbanceConfig, OrchardSim, SimConfig
from orchardnav.sim.camera import FrontCamera
from orchardnav.world import make_orchard


@pytest.fixture(scope="module")
def winter_sim():
    spec = make_orchard(preset="mixed", seed=2, season="winter", missing_rate=0.0, protrude_rate=0.0)
    sim = OrchardSim(spec, SimConfig(disturbances=DisturbanceConfig.off()))
    sim.reset(3, np.random.default_rng(0), lateral_jitter=0.0, yaw_jitter=0.0)
    yield sim
    sim.close()


def test_frame_is_not_blank(winter_sim):
    img = winter_sim.render()
    assert img.shape == (128, 128, 3) and img.dtype == np.uint8
    assert img.std() > 10
    # Sky above, ground below.
    assert img[:20].mean(axis=(0, 1))[2] > img[-20:].mean(axis=(0, 1))[2]


def test_trunk_appears_where_the_spec_puts_it(winter_sim):
    sim = winter_sim
    cam = sim.camera()
    tree = next(t for t in sim.spec.trees if t.row == 3 and t.index == 1)
    before = cam.render(sim.data).astype(int)
    ids = [
        i
        for i in range(sim.model.ngeom)
        if (sim.model.geom(i).name or "").startswith(f"tree{sim.spec.trees.index(tree)}_")
    ]
    rgba = sim.model.geom_rgba[ids].copy()
    sim.model.geom_rgba[ids, 3] = 0.0
    after = cam.render(sim.data).astype(int)
    sim.model.geom_rgba[ids] = rgba
    diff = np.abs(before - after).sum(axis=2)
    assert diff.max() > 30
    cols = np.nonzero(diff.sum(axis=0))[0]
    cam_pos = sim.data.cam_xpos[cam.cam_id]
    focal = (cam.width / 2) / math.tan(cam.hfov / 2)
    u = cam.width / 2 - focal * (tree.base[1] - cam_pos[1]) / (tree.base[0] - cam_pos[0])
    assert cols.min() - 2 <= u <= cols.max() + 2


def test_culling_loses_nothing():
    spec = make_orchard(preset="almond", seed=1)
    sim = OrchardSim(spec, SimConfig())
    sim.reset(2, np.random.default_rng(0))
    for _ in range(60):
        sim.step(0.2)
    culled = sim.camera().render(sim.data)
    full = FrontCamera(sim.model, 128, 128, fog_rgb=spec.lighting.sky_horizon_rgb, culling=False)
    reference = full.render(sim.data)
    assert sim.camera().drawn < full.drawn / 2
    assert np.array_equal(culled, reference)
    full.close()
    sim.close()


def test_same_state_same_frame(winter_sim):
    a = winter_sim.render()
    b = winter_sim.render()
    assert np.array_equal(a, b)


def test_large_frame_has_70_degree_horizontal_fov(winter_sim):
    img = winter_sim.render(640, 480)
    assert img.shape == (480, 640, 3)
    cam = winter_sim.camera(640, 480)
    assert math.degrees(cam.hfov) == pytest.approx(70.0)
    assert math.degrees(cam.vfov) == pytest.approx(55.4, abs=0.1)
