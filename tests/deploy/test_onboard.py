"""`orchardnav fly` against `sim serve`'s vehicle over loopback MAVLink, end to end and in real time.

The vehicle runs in a thread of the test (so faults can be injected and its state read); `fly`
runs as the command a user types, in its own process.
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import torch
from deploy_helpers import small_vae_run
from typer.testing import CliRunner

from orchardnav.cli.main import app
from orchardnav.data.reader import FlightDataset
from orchardnav.deploy.vehicle import SimVehicle
from orchardnav.errors import OrchardNavError
from orchardnav.keys import AGENT, PILOT
from orchardnav.pilot.shared_control import PilotConfig
from orchardnav.sim.config import SimConfig
from orchardnav.world.conditions import FlightConditions

TICK = 1.0 / 30.0


def _free_port(kind=socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Served:
    """A `SimVehicle` serving in a thread, its log lines stamped with ``time.monotonic``.

    The vehicle is made, flown and closed in that thread: its renderer's GL context is the thread's.
    """

    def __init__(self, conditions: FlightConditions, pilot: PilotConfig | None, block: bool = False) -> None:
        self.port, self.cam_port = _free_port(), _free_port(socket.SOCK_STREAM)
        self.lines: list[tuple[float, str]] = []
        self._stop = threading.Event()
        ready = threading.Event()

        def serve() -> None:
            self.vehicle = SimVehicle(f"udpout:127.0.0.1:{self.port}", conditions,
                                      SimConfig(image_width=48, image_height=48), pilot, seed=0,
                                      camera_out=f"orchardnav://127.0.0.1:{self.cam_port}",
                                      log=lambda line: self.lines.append((time.monotonic(), line)),
                                      block=block)
            ready.set()
            try:
                self.vehicle.serve(self._stop.is_set)
            finally:
                self.vehicle.close()

        self.thread = threading.Thread(target=serve, daemon=True)
        self.thread.start()
        assert ready.wait(30), "the vehicle did not start"

    def fly(self, run, *extra: str) -> subprocess.Popen:
        cmd = [sys.executable, "-m", "orchardnav.cli.main", "fly", "--connect", f"udpin://127.0.0.1:{self.port}",
               "--camera", f"orchardnav://127.0.0.1:{self.cam_port}", "--controller", str(run), *extra]
        env = {**os.environ, "OMP_NUM_THREADS": "1"}
        return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)

    def wait(self, predicate, timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate():
                return
            time.sleep(0.02)
        raise AssertionError(f"{what} within {timeout_s} s; vehicle log: {self.lines[-15:]}")

    def close(self) -> None:
        self._stop.set()
        self.thread.join(10)


@pytest.fixture()
def run(tmp_path):
    return small_vae_run(tmp_path / "controller")


def _summary(output: str) -> dict:
    lines = [ln for ln in output.splitlines() if ln.startswith("{")]
    assert lines, output
    return json.loads(lines[-1])


def test_a_shared_control_flight_over_mavlink_is_recorded_and_trains_a_policy(run, tmp_path):
    served = Served(FlightConditions(row_length=14.0), PilotConfig())
    data = tmp_path / "flight"
    try:
        proc = served.fly(run, "--arm", "--record", str(data), "--max-time", "60")
        out, _ = proc.communicate(timeout=90)
    finally:
        served.close()
    assert proc.returncode == 0, out
    summary = _summary(out)
    v = served.vehicle.state
    # the pilot took over and handed back over MAVLink (mode switches), and the loop saw both
    assert v.takeovers >= 1 and v.handbacks >= 1, served.lines
    assert summary["takeovers"] >= 1 and summary["handbacks"] >= 1, out
    assert summary["outcome"] == "disarmed", out  # landed at the end of the row
    assert served.vehicle.sim.data.qpos[0] > served.vehicle.sim.end_x

    ds = FlightDataset(data)
    (info,) = ds.episodes
    ticks = ds.episode_ticks(info.id)
    assert len(ticks) == summary["recorded"] > 100
    assert set(ticks["controlled_by"]) == {AGENT, PILOT}
    pilot = ticks[ticks["controlled_by"] == PILOT]
    assert np.isfinite(pilot["pilot_command"]).all()
    assert np.isfinite(ticks["agent_command"]).all()
    assert ds.image(info.id, 0).shape == (48, 48, 3)
    assert info.meta.source == "mavlink"

    # the recorded flight is training data as it is
    runner = CliRunner()
    tiny = ["--device", "cpu", "--no-progress", "--epochs", "1", "--batch-size", "8"]
    res = runner.invoke(app, ["train", "vae", "--data", str(data), "--out", str(tmp_path / "vae"), *tiny,
                              "--image-size", "32", "--latent-dim", "8", "--max-steps-per-epoch", "2"])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["train", "policy", "--vae", str(tmp_path / "vae"), "--data", str(data),
                              "--out", str(tmp_path / "policy"), *tiny])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "policy" / "model.safetensors").exists()


def test_watchdogs_and_stops_over_mavlink(run):
    """Camera stall → hold within 100 ms; heartbeat gone → no setpoints, and none after it came
    back while PX4's offboard-loss failsafe is pending (PX4 ≥ 1.14 would return to OFFBOARD by
    itself on the first one); the pilot's choice of mode clears it; Ctrl-C → handed back; fly
    killed → the vehicle holds within COM_OF_LOSS_T, and a restarted fly stays silent too."""
    served = Served(FlightConditions(row_length=30.0, speed=1.0), None)
    v = served.vehicle
    try:
        proc = served.fly(run, "--arm", "--speed", "0")
        served.wait(lambda: v.state.mode == "OFFBOARD", 45, "OFFBOARD")
        time.sleep(0.5)

        # camera stall: the first hold setpoint comes within 100 ms (+ a tick each way)
        v.faults.camera_stalled = True
        stalled = time.monotonic()
        served.wait(lambda: any(t > stalled + 0.05 and vx == vy == yr == 0.0 for t, vx, vy, yr in
                                list(v.setpoint_log)), 2, "a hold setpoint")
        first_hold = min(t for t, vx, vy, yr in list(v.setpoint_log) if t > stalled and vx == vy == yr == 0.0)
        assert first_hold - stalled <= 0.1 + 3 * TICK
        v.faults.camera_stalled = False
        served.wait(lambda: list(v.setpoint_log)[-1][3] != 0.0, 3, "steering again after the stall")

        # heartbeat gone: setpoints stop within 1 s of the last one (sent ≤ 1 s before `gone`)
        v.faults.heartbeat_stopped = True
        gone = time.monotonic()
        time.sleep(2.0)
        last = list(v.setpoint_log)[-1][0]
        assert last - gone <= 1.0 + 3 * TICK + 0.1
        served.wait(lambda: v.state.mode == "POSCTL" and v.state.failsafe, 2, "PX4's fallback")
        v.faults.heartbeat_stopped = False
        back = time.monotonic()
        time.sleep(2.0)  # the link is back, the failsafe pending: still silent, still POSCTL
        assert list(v.setpoint_log)[-1][0] < back and v.state.mode == "POSCTL"
        v.request_mode("POSCTL", time.monotonic())  # the pilot chooses a mode: cleared
        served.wait(lambda: list(v.setpoint_log)[-1][0] > back + 2.0, 5, "streaming again")
        assert v.state.mode == "POSCTL"

        # Ctrl-C: a clean stop that hands back (POSCTL before COM_OF_LOSS_T could do it)
        v.request_mode("OFFBOARD", time.monotonic())
        assert v.state.mode == "OFFBOARD"
        time.sleep(1.5)  # a heartbeat tells fly so
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=20)
        assert proc.returncode == 0, out
        assert "handed back" in out and _summary(out)["outcome"] == "stopped"
        assert "failsafe pending" in out and "the policy flies" in out
        assert v.state.mode == "POSCTL"
        assert not any("Offboard lost" in line for t, line in served.lines if t > back + 2.0)

        # fly restarted mid-air: it streams but never asks for OFFBOARD; the pilot hands over
        proc = served.fly(run, "--speed", "0")
        served.wait(lambda: len(v.setpoint_log) and list(v.setpoint_log)[-1][0] > time.monotonic() - 0.2,
                    45, "streaming from the new fly")
        time.sleep(2.5)
        assert v.state.mode == "POSCTL"
        v.request_mode("OFFBOARD", time.monotonic())
        time.sleep(0.5)
        proc.kill()
        killed = time.monotonic()
        proc.communicate(timeout=10)
        served.wait(lambda: v.state.mode == "POSCTL", 3, "POSCTL after the kill")
        lost = next(t for t, line in served.lines if t > killed and "Offboard lost" in line)
        assert lost - killed <= v.params["COM_OF_LOSS_T"] + 3 * TICK
        time.sleep(1.5)
        speed = float(np.hypot(*v.sim.drone_state().vel_world[:2]))
        assert speed < 0.2 and not math.isnan(speed)

        # and restarted once more with the failsafe pending: not one setpoint, so PX4 cannot
        # return to OFFBOARD by itself
        proc = served.fly(run, "--speed", "0", "--max-time", "4")
        out, _ = proc.communicate(timeout=40)
        assert proc.returncode == 0, out
        assert v.state.mode == "POSCTL" and _summary(out)["silent_ticks"] > 60, out
        assert not [t for t, *_ in list(v.setpoint_log) if t > killed + 1.0]
    finally:
        if proc.poll() is None:
            proc.kill()
        served.close()


def _fly_until(served: Served, until, run, *args: str) -> str:
    """``fly`` against ``served`` with ``args`` until ``until()`` returns, then Ctrl-C; its output
    (it must exit 0). The vehicle is closed whatever happens."""
    proc = None
    try:
        proc = served.fly(run, *args)
        until()
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=20)
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
        served.close()
    assert proc.returncode == 0, out
    return out


def _alarming_monitor(run, out):
    """A risk monitor of ``run``'s controller that alarms on every frame."""
    from orchardnav.models.monitor import RiskMonitor, save_monitor
    from orchardnav.models.registry import load_controller
    from orchardnav.models.vae import VAE

    ctrl = load_controller(run)
    vae = VAE(ctrl.cfg.vae)
    vae.encoder.load_state_dict(ctrl.encoder.state_dict())
    mon = RiskMonitor.from_parts(vae, ctrl.policy, torch.zeros(4, ctrl.cfg.vae.latent_dim), knn=1)
    return save_monitor(mon.with_alarm("command", -1.0), out)


def test_the_risk_monitor_warns_the_ground_station_while_it_alarms(run, tmp_path):
    served = Served(FlightConditions(row_length=30.0), None)
    v = served.vehicle
    monitor = _alarming_monitor(run, tmp_path / "monitor")

    def until() -> None:
        served.wait(lambda: v.state.mode == "OFFBOARD", 45, "OFFBOARD")
        served.wait(lambda: len(v.status_received) >= 2, 10, "two warnings")

    out = _fly_until(served, until, run, "--arm", "--monitor", str(monitor), "--record", str(tmp_path / "ds"))
    warned = [(t, text) for t, severity, text in v.status_received if text.startswith("orchardnav: risk")]
    assert len(warned) >= 2 and _summary(out)["warnings"] >= len(warned)
    # warned again every warn_every_s while the alarm stays on
    assert all(b[0] - a[0] >= 2.0 - 3 * TICK for a, b in zip(warned, warned[1:], strict=False))
    ds = FlightDataset(tmp_path / "ds")
    ticks = ds.episode_ticks(ds.episodes[0].id)
    assert np.isfinite(ticks["risk_score"]).all() and len(ticks) > 10


def test_above_the_second_threshold_the_drone_holds_and_the_ground_station_is_told(run, tmp_path):
    served = Served(FlightConditions(row_length=30.0), None)
    v = served.vehicle
    monitor = _alarming_monitor(run, tmp_path / "monitor")
    where = []

    def until() -> None:
        served.wait(lambda: v.state.mode == "OFFBOARD", 45, "OFFBOARD")
        where.append(float(v.sim.data.qpos[0]))
        served.wait(lambda: any("holding" in text for _, _, text in v.status_received), 10, "the hold")
        time.sleep(3.0)

    out = _fly_until(served, until, run, "--arm", "--monitor", str(monitor), "--hold-risk", "-1")
    x0 = where[0]
    summary = _summary(out)
    assert summary["risk_holds"] == 1 and summary["hold_ticks"] > 60  # held from the first frame on
    assert abs(float(v.sim.data.qpos[0]) - x0) < 1.0  # it did not fly on
    held = [(severity, text) for _, severity, text in v.status_received if "holding" in text]
    assert held and held[0][0] == 2  # MAV_SEVERITY_CRITICAL


@pytest.mark.parametrize(("args", "match"), [
    (["--connect", "localhost"], "is not one of"),
    (["--speed", "1e9"], "speed must be in 0–3 m/s"),
    (["--min-height", "0"], "min_height must be"),
    (["--camera", "/no/such/video.mp4"], "/no/such/video.mp4"),
    (["--controller", "{tmp}"], "not a training run"),
    (["--autopilot", "betaflight"], "unknown autopilot"),
])
def test_bad_input_is_one_line(run, tmp_path, args, match):
    base = {"--connect": "udpin://127.0.0.1:1", "--camera": "orchardnav://127.0.0.1:1",
            "--controller": str(run), "--autopilot": "px4", "--speed": "0.6", "--min-height": "1.0"}
    base[args[0]] = args[1].replace("{tmp}", str(tmp_path))
    res = CliRunner().invoke(app, ["fly", *[x for kv in base.items() for x in kv]])
    assert res.exit_code != 0
    assert isinstance(res.exception, OrchardNavError) and match in str(res.exception), res.output


def test_a_camera_that_never_delivers_and_an_onnx_file_of_another_size_are_refused(run, vae_export):
    _, onnx, _ = vae_export  # for 48×64 frames
    served = Served(FlightConditions(row_length=10.0), None)
    try:
        silent = f"orchardnav://127.0.0.1:{_free_port(socket.SOCK_STREAM)}"
        cmd = [sys.executable, "-m", "orchardnav.cli.main", "fly", "--connect", f"udpin://127.0.0.1:{served.port}",
               "--camera", silent, "--controller", str(run)]
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
        assert res.returncode != 0 and "delivered no frame" in res.stderr.splitlines()[-1], res.stderr
        proc = served.fly(onnx)  # the vehicle's camera is 48×48
        out, _ = proc.communicate(timeout=60)
        assert proc.returncode != 0 and "--frame-size" in out.splitlines()[-1], out
    finally:
        served.close()


def test_a_mission_over_mavlink_flies_a_lane_turns_by_position_setpoints_and_flies_the_next(tmp_path):
    from orchardnav.models.row_end import RowEndConfig, RowEndDetector, save_row_end
    from orchardnav.models.vae import VAEConfig
    from orchardnav.world.generate import make_orchard

    conditions = FlightConditions(row=1, row_length=6.0)
    make_orchard(conditions.orchard_options()).save(tmp_path / "block.json")
    straight = small_vae_run(tmp_path / "straight", gain=0.0)  # the policy's command is 0: straight on
    never = RowEndDetector(RowEndConfig(VAEConfig(image_size=32, latent_dim=8, channels=(4, 4, 8, 8, 8)),
                                        hidden=(4,)))
    with torch.no_grad():
        never.head[-1].weight.zero_()
        never.head[-1].bias.fill_(-20.0)  # the camera never sees the end: the geofence ends each lane
    save_row_end(never, tmp_path / "detector")
    served = Served(conditions, None, block=True)
    v = served.vehicle
    try:
        proc = served.fly(straight, "--arm", "--mission", str(tmp_path / "block.json"), "--row-end",
                          str(tmp_path / "detector"), "--lanes", "1,2", "--speed", "1.0", "--max-time", "150")
        out, _ = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
        served.close()
    assert proc.returncode == 0, out
    summary = _summary(out)
    assert summary["outcome"] == "mission complete" and summary["lanes_done"] == 2, out
    assert summary["turn_ticks"] > 30 and not v.state.crashed
    assert "lane 1 ended by the geofence" in out and "the policy flies lane 2" in out
    assert any("lane 2, flown -x" in line for _, line in served.lines)
    x, y = float(v.sim.data.qpos[0]), float(v.sim.data.qpos[1])
    half = v.sim.spec.row_spacing / 2  # lane 2 flown back past its first tree (straight on: no pilot steers)
    assert x < 0.0 and abs(y - v.sim.spec.lane_center_y(2)) < half


def test_max_time_bounds_the_wait_for_the_first_heartbeat(run):
    port = _free_port()
    cmd = [sys.executable, "-m", "orchardnav.cli.main", "fly", "--connect", f"udpin://127.0.0.1:{port}",
           "--camera", "orchardnav://127.0.0.1:1", "--controller", str(run), "--max-time", "1"]
    t0 = time.monotonic()
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "no HEARTBEAT in 1 s" in res.stderr.strip().splitlines()[-1], res.stderr
    assert time.monotonic() - t0 < 30  # the import is most of it; the default wait is 10 s


def test_fly_started_before_take_off_holds_the_height_the_pilot_hands_over_at_never_the_ground(run):
    """The HG-DAgger workflow: ``fly`` runs while the pilot arms and takes off. The loop asks for
    OFFBOARD only in the air above --min-height (PX4 would hold a ground-height setpoint in
    OFFBOARD), and the held height is the one at the hand-over. The first request is answered
    TEMPORARILY_REJECTED while the local position is invalid (PX4: offboard needs it): the loop
    says why, asks again, and is granted once the estimate is back."""
    served = Served(FlightConditions(row_length=30.0), None)
    v = served.vehicle

    def until() -> None:
        served.wait(lambda: len(v.setpoint_log) > 30, 45, "setpoints before take-off")
        time.sleep(2.5)  # streamed > 1.5 s on the ground: the loop must not ask for OFFBOARD
        assert v.state.mode == "AUTO.LOITER"
        assert all(abs(sp[1]) < 1e-6 for sp in list(v.setpoint_log))  # holds only
        v.faults.position_invalid = True
        v._command(400, [1.0] + [0.0] * 6, time.monotonic())  # the pilot arms: refused (no position)
        v.faults.position_invalid = False
        assert v._command(400, [1.0] + [0.0] * 6, time.monotonic()) == 0
        assert v.take_off(16.0 + 1.7) == 0  # the pilot takes off to 1.7 m
        served.wait(lambda: v.state.mode == "AUTO.LOITER" and v.state.in_air, 20, "the take-off")
        v.faults.position_invalid = True  # the estimate drops out just as the loop asks
        served.wait(lambda: any("OFFBOARD not available" in line for _, line in served.lines), 10,
                    "a rejected OFFBOARD")
        time.sleep(0.5)
        v.faults.position_invalid = False
        served.wait(lambda: v.state.mode == "OFFBOARD", 10, "OFFBOARD granted on a later try")
        time.sleep(3.0)

    out = _fly_until(served, until, run, "--min-height", "1.2")
    assert "TEMPORARILY_REJECTED" in out and "no local position" in out and "OFFBOARD accepted" in out, out
    held = float(out.split("the policy flies, holding ")[1].split(" m")[0])
    assert held == pytest.approx(1.7, abs=0.15)
    assert float(v.sim.data.qpos[2]) == pytest.approx(1.7, abs=0.2)
    assert _summary(out)["engage"] == "accepted"


def test_with_an_rc_switch_a_stale_rc_channels_records_no_tick(run, tmp_path):
    """With --rc-channel the switch labels every tick, so RC_CHANNELS is asked for (PX4 streams it
    in onboard mode; the loop requests it) and while it is stale no tick is recorded: the policy's
    own flying is never recorded under a label nobody read."""
    served = Served(FlightConditions(row_length=30.0), None)
    v = served.vehicle
    window = []

    def until() -> None:
        served.wait(lambda: v.state.mode == "OFFBOARD", 45, "OFFBOARD")
        time.sleep(1.5)
        v.faults.rc_lost = True
        window.append(time.monotonic())
        time.sleep(2.0)
        window.append(time.monotonic())
        v.faults.rc_lost = False
        time.sleep(1.5)

    out = _fly_until(served, until, run, "--arm", "--rc-channel", "7", "--record", str(tmp_path / "ds"))
    assert "RC_CHANNELS stale" in out
    assert v.intervals[65] == pytest.approx(1 / 30, abs=1e-6)  # requested at the loop's rate
    ds = FlightDataset(tmp_path / "ds")
    stamps = np.asarray(ds.episode_ticks(ds.episodes[0].id)["timestamp"])
    lost, back = window
    assert ((stamps > lost + 0.6) & (stamps < back)).sum() == 0  # 0.5 s RC timeout, + a tick or two
    assert (stamps < lost).sum() > 5 and (stamps > back + 0.2).sum() > 5  # recorded on each side
    assert set(ds.episode_ticks(ds.episodes[0].id)["controlled_by"]) == {AGENT}
