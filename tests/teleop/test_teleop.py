"""`orchardnav.teleop` and `sim fly`, headless (SDL's dummy video driver): scripted keys and a virtual
joystick fly rows, and their recordings are labelled and train like any other."""

from __future__ import annotations

import ctypes
import glob
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from orchardnav.cli.main import app
from orchardnav.controller import ConstantController
from orchardnav.data.reader import FlightDataset
from orchardnav.data.recorder import Recorder
from orchardnav.data.schema import EpisodeMeta
from orchardnav.errors import OrchardNavError
from orchardnav.keys import AGENT, PILOT
from orchardnav.pilot.human import GamepadMap, HumanPilot
from orchardnav.sim.config import SimConfig
from orchardnav.sim.env import OrchardRowEnv
from orchardnav.teleop import devices, window
from orchardnav.teleop.session import REACTION_S, TickClock, fly_row
from orchardnav.world.conditions import FlightConditions

pg = devices.require_pygame()
runner = CliRunner()
pytestmark = pytest.mark.filterwarnings("ignore:no validation set")
SIM = SimConfig(image_width=32, image_height=32)
DT = SIM.ctrl_dt
CONDITIONS = FlightConditions(row=1, row_length=6.0)


@pytest.fixture()
def win(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    w = window.Window()
    yield w
    pg.joystick.quit()
    w.close()


@pytest.fixture(scope="module")
def env():
    e = OrchardRowEnv(sim_config=SIM, conditions=CONDITIONS)
    yield e
    e.close()


def keys_at(script: dict[int, list[tuple[int, int]]]):
    """A `fly_row` ``before_frame`` hook posting (event type, key) events on given frames."""
    def post(frame: int) -> None:
        for kind, key in script.get(frame, []):
            pg.event.post(pg.event.Event(kind, key=key))
    return post


def segments(labels) -> list[tuple[str, int, int]]:
    """Runs of equal labels as (label, start, stop)."""
    out, start = [], 0
    for i in range(1, len(labels) + 1):
        if i == len(labels) or labels[i] != labels[start]:
            out.append((labels[start], start, i))
            start = i
    return out


def meta() -> EpisodeMeta:
    return EpisodeMeta.simulated(CONDITIONS, controller="constant", tags=("teleop", "pilot:keyboard"))


@pytest.fixture(scope="module")
def keyboard_recording(env, tmp_path_factory):
    """A keyboard flight over a constant policy: take-over at frame 20, LEFT held 25–45, hand back at 50."""
    ds = tmp_path_factory.mktemp("teleop") / "ds"
    script = {20: [(pg.KEYDOWN, pg.K_SPACE)], 25: [(pg.KEYDOWN, pg.K_LEFT)], 45: [(pg.KEYUP, pg.K_LEFT)],
              50: [(pg.KEYDOWN, pg.K_SPACE)]}
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SDL_VIDEODRIVER", "dummy")
        w = window.Window()
        try:
            with Recorder(ds, codec="png") as rec:
                summary = fly_row(env, w, devices.KeyboardReader(DT), HumanPilot(shared=True),
                                  ConstantController(0.0), seed=3, recorder=rec, meta=meta(), realtime=False,
                                  max_ticks=70, before_frame=keys_at(script))
            w.save(ds.parent / "window.png")
        finally:
            w.close()
    return ds, summary


def test_a_scripted_takeover_and_handback_label_the_recording(keyboard_recording):
    ds, summary = keyboard_recording
    data = FlightDataset(ds)
    (ep,) = data.episodes
    df = data.episode_ticks(ep.id)
    assert segments(list(df["controlled_by"])) == [(AGENT, 0, 20), (PILOT, 20, 50), (AGENT, 50, 70)]
    pilot = df["controlled_by"] == PILOT
    assert df["pilot_command"][~pilot].isna().all()  # unknown while the policy flies
    assert np.allclose(df["pilot_command"][pilot], df["command"][pilot])
    assert (df["command"][~pilot] == 0.0).all() and df["command"][25:45].gt(0).all()
    reaction = df[REACTION_S]
    assert reaction.notna().sum() == 1 and reaction[25] == pytest.approx(5 * DT)
    assert ep.extra["takeovers"] == 1 and ep.extra["reaction_mean_s"] == pytest.approx(5 * DT, abs=1e-3)
    assert ep.extra["outcome"] == "stopped" and ep.extra["distance_m"] > 0
    assert ep.meta.tags == ("teleop", "pilot:keyboard")
    assert summary["ticks"] == 70 and summary["pilot_ticks"] == 30 and summary["takeovers"] == 1
    assert np.allclose(np.diff(df["timestamp"]), DT)
    assert (ds.parent / "window.png").stat().st_size > 10_000


def test_a_sitting_carries_the_row_geometry_a_watching_pilot_is_fitted_to(keyboard_recording):
    from orchardnav.eval.pilot_fit import fit_pilot_to_dataset
    from orchardnav.pilot.fit import ROW_COLUMNS

    ds, _ = keyboard_recording
    data = FlightDataset(ds)
    df = data.episode_ticks(data.episodes[0].id)
    assert set(ROW_COLUMNS) <= set(df.columns) and np.isfinite(df["left_margin"]).all()
    fit = fit_pilot_to_dataset(ds)  # one take-over, so the fit is a coarse one, but it runs
    assert fit.takeovers == 1 and fit.threshold_scale > 0


@pytest.mark.parametrize("key, sign", [(pg.K_LEFT, +1), (pg.K_d, -1)], ids=["left-arrow", "d"])
def test_a_held_key_ramps_the_yaw_and_the_drone_turns_that_way(win, env, tmp_path, key, sign):
    yaws = []

    def hook(frame: int) -> None:
        if frame == 0:
            pg.event.post(pg.event.Event(pg.KEYDOWN, key=key))
        yaws.append(float(env.sim.drone_state().rpy[2]))

    with Recorder(tmp_path / "ds", codec="raw") as rec:
        summary = fly_row(env, win, devices.KeyboardReader(DT, rate_per_s=2.5), HumanPilot(shared=False),
                          seed=1, recorder=rec, meta=meta(), realtime=False, max_ticks=45, before_frame=hook)
    df = FlightDataset(tmp_path / "ds").episode_ticks(0)
    step = 2.5 * DT
    assert np.allclose(df["command"][:12], sign * step * np.arange(1, 13))  # ramps at its rate …
    assert (df["command"][12:] == sign).all()  # … to full deflection
    assert (df["controlled_by"] == PILOT).all() and summary["takeovers"] == 0
    turned = yaws[-1] - yaws[0]
    assert sign * turned > math.radians(20)  # + turns left (yaw grows), − right


def test_pause_stops_the_clock(win, env):
    script = {10: [(pg.KEYDOWN, pg.K_p)], 40: [(pg.KEYDOWN, pg.K_p)]}
    times = []

    def hook(frame: int) -> None:
        keys_at(script)(frame)
        times.append(env.sim.time)

    summary = fly_row(env, win, devices.KeyboardReader(DT), HumanPilot(shared=False), seed=0, realtime=False,
                      max_ticks=30, before_frame=hook)
    assert summary["paused_frames"] == 30 and summary["frames"] == 60 and summary["ticks"] == 30
    assert summary["time_s"] == pytest.approx(30 * DT)
    assert times[11] == times[39] == pytest.approx(10 * DT)  # no sim time passes while paused


@pytest.mark.parametrize("event, outcome", [((pg.KEYDOWN, pg.K_r), "restarted"),
                                            ((pg.KEYDOWN, pg.K_ESCAPE), "quit"), ((pg.QUIT, None), "quit")],
                         ids=["R", "Esc", "window-closed"])
def test_restart_and_end_close_the_episode(win, env, tmp_path, event, outcome):
    kind, key = event

    def hook(frame: int) -> None:
        if frame == 8:
            pg.event.post(pg.event.Event(kind, key=key) if key is not None else pg.event.Event(kind))

    with Recorder(tmp_path / "ds", codec="raw") as rec:
        summary = fly_row(env, win, devices.KeyboardReader(DT), HumanPilot(shared=False), seed=0,
                          recorder=rec, meta=meta(), realtime=False, before_frame=hook)
    (ep,) = FlightDataset(tmp_path / "ds").episodes
    assert summary["outcome"] == ep.extra["outcome"] == outcome and ep.complete and ep.n_ticks == 8


def test_the_tick_clock_keeps_the_wall_schedule_and_reports_falling_behind():
    wall = [0.0]
    slept = []

    def sleep(s):
        slept.append(s)
        wall[0] += s

    clock = TickClock(0.1, clock=lambda: wall[0], sleep=sleep, max_lag_s=0.25)
    for _ in range(10):  # on time: each tick takes 0.04 s, the clock sleeps the rest
        wall[0] += 0.04
        clock.ticked()
        assert not clock.late()
        clock.wait()
    assert slept[-1] == pytest.approx(0.06) and clock.factor == pytest.approx(1.0)
    slept.clear()
    for _ in range(30):  # each tick takes 0.15 s: late, no sleeping, the schedule restarts past the lag
        wall[0] += 0.15
        clock.ticked()
        assert clock.late()
        clock.wait()
    assert not slept and clock.factor == pytest.approx(0.1 / 0.15)
    clock.pause()
    wall[0] += 100.0  # paused time is nobody's
    clock.resume()
    assert clock.overall == pytest.approx(4.0 / (1.0 + 4.5))
    assert TickClock(0.1, realtime=False).factor is None


# -- a virtual joystick -------------------------------------------------------------------------


def sdl_library() -> ctypes.CDLL:
    """The SDL2 library pygame-ce loaded (its bundled copy), as the same instance pygame uses."""
    libs = Path(pg.__file__).resolve().parents[1] / "pygame_ce.libs"
    found = sorted(glob.glob(str(libs / "libSDL2-*.so*")))
    if not found:
        pytest.skip(f"no bundled SDL2 in {libs} (the virtual joystick needs pygame-ce's wheel)")
    if os.path.exists("/proc/self/maps"):
        with open("/proc/self/maps") as maps:
            loaded = {line.split()[-1] for line in maps if "libSDL2-" in line}
        if loaded and not loaded & {str(Path(p).resolve()) for p in found}:
            pytest.skip(f"pygame loaded another SDL2 ({sorted(loaded)})")
    sdl = ctypes.CDLL(found[0])
    sdl.SDL_JoystickAttachVirtual.argtypes = [ctypes.c_int] * 4
    sdl.SDL_JoystickOpen.argtypes = [ctypes.c_int]
    sdl.SDL_JoystickOpen.restype = ctypes.c_void_p
    sdl.SDL_JoystickSetVirtualAxis.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_int16]
    sdl.SDL_JoystickSetVirtualButton.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_uint8]
    sdl.SDL_JoystickDetachVirtual.argtypes = [ctypes.c_int]
    sdl.SDL_GetError.restype = ctypes.c_char_p
    return sdl


@pytest.fixture()
def joystick(win):
    """(pygame joystick, set_axis(i, v), set_button(i, down)) of an SDL virtual game controller."""
    sdl = sdl_library()
    pg.joystick.init()
    index = sdl.SDL_JoystickAttachVirtual(1, 6, 8, 0)  # SDL_JOYSTICK_TYPE_GAMECONTROLLER, axes, buttons, hats
    if index < 0:
        pytest.skip(f"SDL_JoystickAttachVirtual failed: {sdl.SDL_GetError().decode()}")
    handle = sdl.SDL_JoystickOpen(index)
    pg.event.pump()
    assert pg.joystick.get_count() >= 1  # pygame sees it: the same SDL
    js = devices.open_joystick(index)
    assert js.get_numaxes() == 6 and js.get_numbuttons() == 8

    def axis(i, v):  # v in [-1, 1] → SDL's int16
        raw = round(v * (32768 if v < 0 else 32767))
        sdl.SDL_JoystickSetVirtualAxis(handle, i, max(-32768, min(32767, raw)))

    def button(i, down):
        sdl.SDL_JoystickSetVirtualButton(handle, i, int(down))

    yield js, axis, button
    sdl.SDL_JoystickDetachVirtual(index)


def test_a_virtual_gamepad_takes_over_steers_and_hands_back(win, env, joystick, tmp_path):
    js, axis, button = joystick
    script = {5: lambda: button(0, True), 6: lambda: button(0, False), 10: lambda: axis(0, -1.0),
              20: lambda: axis(0, 0.0), 30: lambda: button(0, True), 31: lambda: button(0, False)}
    reader = devices.GamepadReader(js, GamepadMap(takeover_button=0, pause_button=1), DT)
    with Recorder(tmp_path / "ds", codec="raw") as rec:
        summary = fly_row(env, win, reader, HumanPilot(shared=True), ConstantController(-0.2), seed=2,
                          recorder=rec, meta=meta(), realtime=False, max_ticks=40,
                          before_frame=lambda f: script.get(f, lambda: None)())
    df = FlightDataset(tmp_path / "ds").episode_ticks(0)
    assert segments(list(df["controlled_by"])) == [(AGENT, 0, 5), (PILOT, 5, 30), (AGENT, 30, 40)]
    assert np.allclose(df["command"][10:20], 1.0)  # stick full left: + (left), through the map's invert
    assert (df["command"][20:30] == 0.0).all() and (df["command"][30:] == -0.2).all()
    assert df[REACTION_S].notna().sum() == 1 and df[REACTION_S][10] == pytest.approx(5 * DT)
    assert summary["takeovers"] == 1 and reader.takeover_label == "SPACE / button 0"


def test_calibration_with_a_virtual_gamepad(win, joystick, tmp_path):
    js, axis, button = joystick
    # centred + button 2; full left + 2; full right + 2; pause on 3; restart: 2 (none)
    script = {1: lambda: button(2, True), 2: lambda: button(2, False), 3: lambda: axis(0, -1.0),
              4: lambda: button(2, True), 5: lambda: button(2, False), 6: lambda: axis(0, 1.0),
              7: lambda: button(2, True), 8: lambda: (button(2, False), axis(0, 0.0)),
              9: lambda: button(3, True), 10: lambda: button(3, False), 11: lambda: button(2, True),
              12: lambda: button(2, False)}
    said = []
    m = devices.calibrate(js, win, said.append, frame_dt=0.0,
                          on_frame=lambda f: script.get(f, lambda: None)())
    assert (m.yaw_axis, m.invert) == (0, True)
    assert (m.takeover_button, m.pause_button, m.restart_button) == (2, 3, None)
    assert m.axis_min == pytest.approx(-1.0) and m.axis_max == pytest.approx(1.0, abs=1e-4)
    assert GamepadMap.load(m.save(tmp_path / "g.yaml")) == m
    assert len(said) == 6 and "LEFT" in said[2]


def test_a_gamepad_map_that_does_not_fit_the_joystick(win, joystick):
    js, _, _ = joystick
    with pytest.raises(OrchardNavError, match="yaw_axis 9"):
        devices.GamepadReader(js, GamepadMap(yaw_axis=9), DT)


# -- the command line ---------------------------------------------------------------------------


def invoke(*args: str):
    return runner.invoke(app, ["sim", "fly", *args], env={"COLUMNS": "250"})


def test_sim_fly_has_help():
    res = invoke("--help")
    assert res.exit_code == 0
    for flag in ("--pilot", "--controller", "--record", "--map", "--calibrate", "--seed", "--preset",
                 "--row", "--season", "--image-width"):
        assert flag in res.output, flag


def refused(res, *words: str) -> str:
    assert res.exit_code != 0 and isinstance(res.exception, OrchardNavError), res.output
    text = str(res.exception)
    assert "\n" not in text and all(w in text for w in words), text
    return text


def test_sim_fly_without_a_joystick(monkeypatch, tmp_path):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "config"))  # no default map there
    pg.joystick.init()
    plugged = pg.joystick.get_count()
    pg.joystick.quit()
    if plugged:
        pytest.skip(f"{plugged} joystick(s) plugged in here")
    refused(invoke("--pilot", "gamepad"), "no joystick", "--pilot keyboard")
    assert not (tmp_path / "config").exists()


def test_sim_fly_refuses_bad_input(monkeypatch, tmp_path):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    bad = tmp_path / "bad.yaml"
    bad.write_text("yaw_axis: [0\n")
    refused(invoke("--pilot", "gamepad", "--map", str(bad)), str(bad), "not valid YAML")
    (tmp_path / "notarun").mkdir()
    refused(invoke("--controller", str(tmp_path / "notarun")), "--controller", "not a training run")
    refused(invoke("--controller", str(tmp_path / "nothing")), "--controller", "no such run folder")
    refused(invoke("--map", str(bad)), "--map", "--pilot gamepad")
    refused(invoke("--pilot", "joystick"), "--pilot", "keyboard, gamepad, sim")
    refused(invoke("--pilot", "sim", "--calibrate"), "--calibrate", "--pilot gamepad")


def test_without_pygame_the_error_says_how_to_install_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "pygame", None)  # import pygame → ImportError
    with pytest.raises(OrchardNavError, match=r"pygame-ce: pip install 'orchardnav\[teleop\]'"):
        devices.require_pygame()


def test_no_display_is_refused_before_sdl_starts(monkeypatch):
    monkeypatch.delenv("SDL_VIDEODRIVER", raising=False)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    if not sys.platform.startswith("linux"):
        pytest.skip("a window system is always there off Linux")
    pg.display.quit()
    with pytest.raises(OrchardNavError, match="neither DISPLAY nor WAYLAND_DISPLAY.*SDL_VIDEODRIVER=dummy"):
        window.open_display()
    assert not pg.display.get_init()  # SDL's EGL fallback never started (the camera's EGL lives on)


def test_no_display_says_how_to_run_headless(monkeypatch):
    monkeypatch.delenv("SDL_VIDEODRIVER", raising=False)  # SDL fell back to a window-less driver
    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setattr(pg.display, "init", lambda: None)
    monkeypatch.setattr(pg.display, "get_driver", lambda: "offscreen")
    monkeypatch.setattr(pg.display, "quit", lambda: None)
    with pytest.raises(OrchardNavError, match="no display.*SDL_VIDEODRIVER=dummy"):
        window.open_display()


def test_sdl_falling_back_to_no_window_is_refused_in_one_line():
    env = {k: v for k, v in os.environ.items() if k != "SDL_VIDEODRIVER"}
    if env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"):
        pytest.skip("a display is there: SDL would open a window")
    code = ("from orchardnav.errors import OrchardNavError\n"
            "from orchardnav.teleop.window import open_display\n"
            "try:\n    open_display()\nexcept OrchardNavError as exc:\n    raise SystemExit(str(exc))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60)
    lines = res.stderr.strip().splitlines()  # SDL's own complaints (e.g. libwayland's) held back
    assert res.returncode == 1 and len(lines) == 1, res.stderr
    assert lines[0].startswith("no display: ")
    assert "SDL_VIDEODRIVER=dummy" in lines[0]


def test_sim_fly_with_no_display_is_one_line_exit_2(tmp_path):
    env = {**os.environ, "SDL_VIDEODRIVER": "nosuchdriver"}
    res = subprocess.run([sys.executable, "-m", "orchardnav.cli.main", "sim", "fly", "--record",
                          str(tmp_path / "ds")], capture_output=True, text=True, env=env, timeout=120)
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1, res.stderr
    assert lines[0].startswith("orchardnav: error: no display") and "SDL_VIDEODRIVER=dummy" in lines[0]
    assert not (tmp_path / "ds").exists()


def test_sim_fly_with_the_simulated_pilot_records_a_row(monkeypatch, tmp_path):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    res = invoke("--pilot", "sim", "--flights", "1", "--record", str(tmp_path / "ds"), "--row", "1",
                 "--row-length", "6", "--image-width", "32", "--image-height", "32", "--max-time-s", "1")
    assert res.exit_code == 0, res.output
    (ep,) = FlightDataset(tmp_path / "ds").episodes
    assert ep.meta.tags == ("teleop", "pilot:sim") and ep.meta.controller == "expert"
    assert ep.extra["outcome"] == "timeout" and ep.n_ticks == 30
    # paced in real time, so the factor is measured (its size depends on the machine's load)
    assert 0 < ep.extra["realtime_factor"] <= 1.5 and "recorded 1 episodes" in res.output


def test_the_recording_trains(keyboard_recording, tmp_path):
    ds, _ = keyboard_recording
    tiny = ["--image-size", "32", "--latent-dim", "8", "--epochs", "1", "--batch-size", "8",
            "--device", "cpu", "--no-progress", "--max-steps-per-epoch", "2"]
    res = runner.invoke(app, ["train", "vae", "--data", str(ds), "--out", str(tmp_path / "vae"), *tiny])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["train", "policy", "--vae", str(tmp_path / "vae"), "--data", str(ds), "--out",
                              str(tmp_path / "pol"), "--epochs", "1", "--device", "cpu", "--no-progress",
                              "--batch-size", "8"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "pol" / "model.safetensors").is_file()
