"""The env's Gymnasium registration and MuJoCo's OpenGL backend choice (`orchardnav.sim.gl`)."""

import os
import subprocess
import sys

import pytest

from orchardnav.sim import gl

_GL_VARS = ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY", "WAYLAND_DISPLAY")


def _run_clean(code: str) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter whose environment names no GL backend and no display."""
    env = {k: v for k, v in os.environ.items() if k not in _GL_VARS}
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)


_FLY = "e.reset(seed=0); e.step(e.action_space.sample()); e.close(); print(os.environ['MUJOCO_GL'])"


def test_make_after_import_orchardnav_headless():
    code = "import os, orchardnav, gymnasium as g; e = g.make('orchardnav/OrchardRow-v0'); " + _FLY
    r = _run_clean(code)
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.split()[-1] in ("egl", "osmesa")


def test_make_without_importing_orchardnav():
    # Gymnasium ≥ 1.0 loads no entry-point plugins: "module:id" imports the module that registers.
    code = "import os, gymnasium as g; e = g.make('orchardnav:orchardnav/OrchardRow-v0'); " + _FLY
    r = _run_clean(code)
    assert r.returncode == 0, r.stdout + r.stderr


def test_registration_is_cheap():
    code = (
        "import sys, gymnasium as g, orchardnav, orchardnav.sim; "
        "from orchardnav.sim import ENV_ID; g.spec(ENV_ID); "
        "print(sorted(m for m in ('mujoco', 'torch', 'OpenGL') if m in sys.modules))"
    )
    r = _run_clean(code)
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.strip() == "[]"


def test_sim_names_import_lazily():
    from orchardnav.sim import ENV_ID, DisturbanceConfig, OrchardSim, SimConfig

    assert ENV_ID == "orchardnav/OrchardRow-v0"
    assert all(isinstance(c, type) for c in (DisturbanceConfig, OrchardSim, SimConfig))
    import orchardnav.sim

    with pytest.raises(AttributeError, match="nope"):
        orchardnav.sim.nope  # noqa: B018


def _egl_works() -> None:
    return None


def _egl_fails() -> str:
    return "no EGL devices"


@pytest.fixture()
def on_linux(monkeypatch):
    monkeypatch.setattr(gl.sys, "platform", "linux")


@pytest.mark.usefixtures("on_linux")
def test_users_backend_kept(monkeypatch):
    monkeypatch.setattr(gl, "probe_egl", _egl_fails)
    env = {"MUJOCO_GL": "egl"}
    choice = gl.configure(env)
    assert choice.backend == "egl" and "set in the environment" in choice.reason
    assert env == {"MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl"}
    env = {"MUJOCO_GL": "osmesa", "PYOPENGL_PLATFORM": "osmesa", "DISPLAY": ":0"}
    assert gl.configure(env).backend == "osmesa"
    assert env["MUJOCO_GL"] == "osmesa"


@pytest.mark.usefixtures("on_linux")
def test_egl_without_display_when_egl_initialises(monkeypatch):
    monkeypatch.setattr(gl, "probe_egl", _egl_works)
    env = {"HOME": "/root"}
    choice = gl.configure(env)
    assert choice.backend == "egl"
    assert env["MUJOCO_GL"] == "egl" and env["PYOPENGL_PLATFORM"] == "egl"


@pytest.mark.usefixtures("on_linux")
def test_osmesa_when_egl_fails(monkeypatch):
    monkeypatch.setattr(gl, "probe_egl", _egl_fails)
    env = {"PYOPENGL_PLATFORM": "osmesa"}
    choice = gl.configure(env)
    assert choice.backend == "osmesa" and "no EGL devices" in choice.reason
    assert env == {"MUJOCO_GL": "osmesa", "PYOPENGL_PLATFORM": "osmesa"}


@pytest.mark.usefixtures("on_linux")
def test_display_leaves_mujocos_default(monkeypatch):
    def probe():
        raise AssertionError("EGL probed although a display is present")

    monkeypatch.setattr(gl, "probe_egl", probe)
    for var in ("DISPLAY", "WAYLAND_DISPLAY"):
        env = {var: ":1"}
        assert gl.configure(env).backend == "glfw"
        assert env == {var: ":1"}


def test_configure_on_a_given_environ_leaves_the_process_choice():
    before = gl.selected()
    gl.configure({"MUJOCO_GL": "osmesa"})
    assert gl.selected() == before
    assert before.backend == os.environ.get("MUJOCO_GL", "glfw")


def test_probe_answers_without_raising():
    result = gl.probe_egl()
    assert result is None or isinstance(result, str)


def test_probing_egl_leaves_the_renderers_of_this_process_rendering():
    from orchardnav.sim.config import SimConfig
    from orchardnav.sim.env import OrchardRowEnv

    env = OrchardRowEnv(SimConfig(image_width=32, image_height=32), row_length=6.0)
    try:
        env.reset(seed=0)
        gl.probe_egl()
        env.close()
        env.reset(seed=0)  # a new camera on the same EGL display
        assert env.render() is None and env._last_image.shape == (32, 32, 3)
    finally:
        env.close()
