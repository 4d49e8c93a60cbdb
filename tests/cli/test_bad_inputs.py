"""Bad user input, one row a case: every command refuses it in one line and leaves no trace.

Each row prepares its inputs in a fresh folder, then runs the command line there, in this
process, through `orchardnav.cli.main.run` (what ``python -m orchardnav.cli.main`` runs; a few
rows go through a real subprocess too, `test_the_installed_command_says_the_same`). The call must
exit with code 2, print exactly one line on stderr that names the thing at fault (the path, flag
or field), raise nothing (no traceback), and leave the folder's file tree (names, sizes,
modification times) as it was. A row's inputs (run folders, datasets, config files) are made inside
that folder, so the check covers them too: a refusal writes nothing into an input either.
"""

from __future__ import annotations

import csv
import os
import shlex
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pytest
from PIL import Image

from orchardnav.config import to_dict
from orchardnav.data.recorder import Recorder
from orchardnav.data.schema import EpisodeMeta
from orchardnav.keys import AGENT, PILOT, STATE_DIM
from orchardnav.models.checkpoint import RunConfig, write_run_config
from orchardnav.models.vae import VAEConfig
from orchardnav.tick import Tick

NEPTUNE_COLUMNS = [
    "time", "odom_rel_height", "roll_rad", "pitch_rad", "body_linear_x", "body_linear_y",
    "body_angular_z", "control_cmd", "ai_mode",
]


# -- inputs ------------------------------------------------------------------------------------


def dataset(path: Path, pilot: tuple[bool, ...] = (True, True), ticks: int = 6) -> None:
    """A dataset of ``len(pilot)`` episodes; an episode's ticks are all the pilot's or all the
    agent's."""
    rng = np.random.default_rng(0)
    with Recorder(path, codec="raw") as rec:
        for by_pilot in pilot:
            rec.begin_episode(EpisodeMeta(source="sim"))
            for t in range(ticks):
                rec.append(Tick(timestamp=t / 30, image=rng.integers(0, 255, (24, 32, 3), np.uint8),
                                state=np.zeros(STATE_DIM, np.float32), command=0.1,
                                controlled_by=PILOT if by_pilot else AGENT, pilot_command=0.1))
            rec.end_episode()


def flight(folder: Path, n: int = 3, rows: list[list[str]] | None = None,
           sizes: list[tuple[int, int]] | None = None) -> None:
    """A flight in the authors' layout (``color/*.png`` + ``states.csv``)."""
    (folder / "color").mkdir(parents=True)
    sizes = sizes or [(32, 24)] * n
    for i, (w, h) in enumerate(sizes):
        Image.fromarray(np.full((h, w, 3), 40 * i, np.uint8)).save(folder / "color" / f"{i:07d}.png")
    if rows is None:
        rows = [[str(100 + i / 15), "1.8", "0", "0", "0.6", "0", "0", "0.2", "False"] for i in range(n)]
    with open(folder / "states.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(NEPTUNE_COLUMNS)
        w.writerows(rows)


def broken_vae_run(folder: Path) -> None:
    """A `train vae` run folder whose weights file is not safetensors."""
    folder.mkdir()
    vae = VAEConfig(image_size=32, latent_dim=8, channels=(4, 8, 8, 8, 8))
    write_run_config(folder, RunConfig("vae", to_dict(vae), {}))
    (folder / "model.safetensors").write_bytes(b"not safetensors " * 8)


def controller_run(folder: Path, model: str = "vae_controller") -> None:
    """A small run folder of the VAE controller or ross2013, fresh weights."""
    from orchardnav.models.checkpoint import save_weights
    from orchardnav.models.policy import PolicyConfig
    from orchardnav.models.ross2013 import Ross2013Model
    from orchardnav.models.vae_controller import VAEController, VAEControllerConfig

    folder.mkdir()
    if model == "ross2013":
        net = Ross2013Model()
        cfg = net.cfg
    else:
        cfg = VAEControllerConfig(VAEConfig(image_size=32, latent_dim=8, channels=(4, 4, 8, 8, 8)),
                                  PolicyConfig(latent_dim=8, hidden=(16, 16)))
        net = VAEController(cfg)
    save_weights(net, folder / "model.safetensors", model)
    write_run_config(folder, RunConfig(model, to_dict(cfg)))


def held_out_pilot(path: Path) -> None:
    """Two episodes, the pilot's ticks only in the one the default hold-out (10 %, seed 0) takes."""
    val = int(np.random.default_rng(0).permutation(2)[0])
    dataset(path, pilot=(val == 0, val == 1))


def text(name: str, body: str) -> Callable[[Path], None]:
    return lambda d: (d / name).write_text(body)


def make_dir(name: str) -> Callable[[Path], None]:
    return lambda d: (d / name).mkdir()


def both(*steps: Callable[[Path], None]) -> Callable[[Path], None]:
    def run(d: Path) -> None:
        for step in steps:
            step(d)

    return run


class Case(NamedTuple):
    args: list[str]
    names: tuple[str, ...]
    """Every one must appear in the error line (the path, flag or field at fault)."""
    setup: Callable[[Path], None]
    timeout_s: float


def case(cmd: str, names: tuple[str, ...], setup: Callable[[Path], None] | None = None,
         timeout_s: float = 120.0, xfail: str | None = None) -> Any:
    """One row: ``cmd`` is the command line after ``orchardnav`` (split with shlex; a ``# …``
    tail only names the case)."""
    row = Case(shlex.split(cmd, comments=True), names, setup or (lambda d: None), timeout_s)
    marks = [pytest.mark.xfail(reason=xfail, strict=True)] if xfail else []
    return pytest.param(row, marks=marks, id=cmd)


DS = lambda d: dataset(d / "ds")  # noqa: E731
EMPTY = lambda d: Recorder(d / "empty").close()  # noqa: E731
GOOD_ROW = ["100.0", "1.8", "0", "0", "0.6", "0", "0", "0.2", "False"]
TRUNCATED = [GOOD_ROW, ["100.1", "1.8", "0"], ["100.2", *GOOD_ROW[1:]]]
NAN = [GOOD_ROW, ["100.1", "nan", *GOOD_ROW[2:]], ["100.2", *GOOD_ROW[1:]]]
FLIGHT = lambda d: flight(d / "src" / "f1")  # noqa: E731
TRAIN = "--device cpu --no-progress"
VAE = f"train vae --data ds --out run {TRAIN}"
IMPORT = "data import neptune src dst --no-progress"
EXPERT = ("sim expert --row-length 6 --image-width 32 --image-height 32 --max-time-s 5 "
          "--presets walnut")
DAGGER = "dagger --profile tiny"
REPRODUCE = "reproduce --workdir w --profile tiny --controllers vae"
RUN = lambda d: controller_run(d / "run")  # noqa: E731

CASES = [
    # world
    case("world make o", ("o", "directory"), make_dir("o")),
    case("world make o.json", ("o.json", "--force"), text("o.json", "{}")),
    case("world make o.json --map m.png", ("m.png", "--force"), text("m.png", "png")),
    case("world make o.json --map nowhere/m.png", ("nowhere",)),
    case("world make o.json --preset apple", ("--preset", "apple")),
    case("world make o.json --season monsoon", ("--season", "monsoon")),
    case("world make o.json --weather foggy", ("--weather", "foggy")),
    case("world map nope.json m.png", ("nope.json",)),
    case("world map bad.json m.png", ("bad.json", "JSON"), text("bad.json", "{nope")),
    case("world map spec.json m.png", ("m.png", "--force"),
         both(text("spec.json", "{}"), text("m.png", "png"))),
    # data
    case("data info f.txt", ("f.txt", "not a dataset directory"), text("f.txt", "hi")),
    case("data info nope", ("nope",)),
    case("data info d", ("d", "not a flight dataset"), make_dir("d")),
    case("data export-frames ds out.png --width 0", ("--width",), DS),
    case("data export-frames ds out.png", ("out.png", "--force"), both(DS, text("out.png", "png"))),
    case("data export-frames ds out.png --episode 9", ("episode 9",), DS),
    case("data export-frames ds out.gif", ("out.gif",), DS),
    case("data merge ds ds2", ("ds2", "--append"), both(DS, lambda d: dataset(d / "ds2"))),
    case("data merge nope dst", ("nope",)),
    case(f"{IMPORT} # truncated CSV", ("states.csv", "line 3"),
         lambda d: flight(d / "src" / "f1", rows=TRUNCATED)),
    case(f"{IMPORT} # NaN in states.csv", ("states.csv", "line 3", "odom_rel_height"),
         lambda d: flight(d / "src" / "f1", rows=NAN)),
    case(f"{IMPORT} # a wrong image size", ("0000001.png",),
         lambda d: flight(d / "src" / "f1", sizes=[(32, 24), (64, 48), (32, 24)])),
    case("data import neptune nope dst", ("nope",)),
    case("data import neptune src ds --no-progress", ("ds", "--append"), both(FLIGHT, DS)),
    case("data import rosbag nope.bag dst", ("nope.bag",)),
    # train
    case(f"train vae --data empty --out run {TRAIN}", ("empty",), EMPTY),
    case(f"train vae --data nope --out run {TRAIN}", ("nope",)),
    case(f"{VAE} --config C.yaml # a value of the wrong type", ("C.yaml", "trainer.epochs", "'ten'"),
         both(DS, text("C.yaml", 'trainer: {epochs: "ten"}\n'))),
    case(f"{VAE} --config C.yaml # an unknown key", ("C.yaml", "epochz"),
         both(DS, text("C.yaml", "trainer: {epochz: 3}\n"))),
    case(f"{VAE} --config C.yaml # not YAML", ("C.yaml", "YAML"), both(DS, text("C.yaml", "trainer: [\n"))),
    case(f"train vae --data ds --out f.txt {TRAIN}", ("f.txt",), both(DS, text("f.txt", "hi"))),
    case(f"{VAE} --resume", ("run", "resume"), DS),
    case(f"{VAE} --epochs 0", ("--epochs",), DS),
    case(f"{VAE} --episodes 7", ("episode 7",), DS),
    case(f"train policy --vae vae --data ds --out run {TRAIN} # a broken checkpoint",
         ("model.safetensors",), both(DS, lambda d: broken_vae_run(d / "vae"))),
    case(f"train policy --vae vae --data ds --out run {TRAIN} # not a run", ("vae",),
         both(DS, make_dir("vae"))),
    case(f"train baseline dronet --data ds --out run {TRAIN} # the hold-out takes every demonstration",
         ("ds", "--val-fraction 0"), lambda d: held_out_pilot(d / "ds")),
    case(f"train baseline dronet --data ds --out run {TRAIN} # no pilot ticks",
         ("ds", "pilot demonstrations"), lambda d: dataset(d / "ds", pilot=(False, False))),
    case("train baseline ross2013 --data ds --out run --resume", ("resume",), DS),
    # sim
    case(f"{EXPERT} --frames 0", ("--frames",), timeout_s=30),
    case(f"{EXPERT} --speed -1", ("--speed",), timeout_s=30),
    case(f"{EXPERT},apple", ("apple",), timeout_s=30),
    case(f"{EXPERT} --out f.txt", ("f.txt",), text("f.txt", "hi"), timeout_s=30),
    case("sim expert --row 999 --out d", ("--row 999", "rows 0 to 7")),
    case("sim expert --presets walnut --row 8 --out d", ("--row 8", "walnut")),
    # mission
    case("mission fly --controller run --out o # no --row-end", ("--row-end", "mission fly --help"), RUN),
    # eval
    case("eval ttest nope.json m.json", ("nope.json",), text("m.json", "{}")),
    case("eval ttest bad.json m.json", ("bad.json",), both(text("bad.json", "{nope"), text("m.json", "{}"))),
    case("eval ttest m.json m.json", ("m.json", "rollouts"), text("m.json", '{"a": 1}')),
    case("eval fly --controller run --out o --address auto", ("--address", "--backend ray"), RUN),
    case("eval fly --controller run --out o --rows 999", ("--rows 999", "rows 0 to 7"), RUN),
    case("eval fly --controller run --out o --preset walnut --rows 3,40", ("--rows 40", "walnut"), RUN),
    case("eval fly --controller run --out o --workers 1000", ("--workers 1000", "at most 2"), RUN),
    case("eval fly --controller run --out o --workers many", ("--workers", "integer"), RUN),
    case("eval fly --controller nope --out o", ("nope",)),
    case("eval fly --controller nope.onnx --out o", ("--controller", "nope.onnx")),
    case("eval seeds --workdir w --profile tiny --backend nope", ("backend", "nope")),
    # dagger (its refusals live in imitation/loop.py)
    case(f"{DAGGER} --workdir w --workers 0", ("workers",), timeout_s=60),
    case(f"{DAGGER} --workdir f.txt", ("f.txt",), text("f.txt", "hi"), timeout_s=60),
    case(f"{DAGGER} --workdir w --camera 50", ("camera side 50", "multiple of 32")),
    case(f"{DAGGER} --workdir w --address auto", ("--address", "--backend ray")),
    case(f"{DAGGER} --workdir w --backend slurm", ("backend", "slurm")),
    case(f"{DAGGER} --workdir w --backend ray --workers 0", ("workers",)),
    # reproduce (its refusals live in report/)
    case(f"{REPRODUCE} --seeds 0", ("--seeds",)),
    case(f"{REPRODUCE},apple", ("apple",)),
    case("reproduce --workdir w --profile tiny --controllers ross2013,dronet", ("vae",)),
    case("reproduce --workdir w --profile huge", ("huge",)),
    case(f"{REPRODUCE} --workers 0", ("workers",)),
    case(f"{REPRODUCE} --address ray://head:10001", ("--address", "--backend ray")),
    case(f"{REPRODUCE},dronet-pretrained --dronet-weights nope.h5", ("nope.h5",)),
    case("reproduce --workdir f.txt --profile tiny --controllers vae", ("f.txt",), text("f.txt", "hi")),
    # export and the latency benchmark
    case("export nope out.onnx", ("nope",)),
    case("export run out.pt", ("out.pt", ".onnx"), RUN),
    case("export run nowhere/out.onnx", ("nowhere",), RUN),
    case("export run out.onnx --frame-size 48", ("--frame-size", "48"), RUN),
    case("export run out.onnx --frame-size 99999x99999", ("--frame-size", "8 to 4096 px"), RUN),
    case("export run out.onnx --frame-size 4x640", ("--frame-size", "8 to 4096 px"), RUN),
    case("export run out.onnx # already there", ("out.onnx", "--force"), both(RUN, text("out.onnx", "old"))),
    case("export run out.onnx --int8", ("--int8", "--calibration"), RUN),
    case("export run out.onnx --check nope", ("--check", "nope"), RUN),
    case("export run out.onnx # ross2013 has no ONNX form", ("ross2013",),
         lambda d: controller_run(d / "run", "ross2013")),
    case("bench estimate --train l.json --rollout l.json # a list, not an object",
         ("--train", "l.json", "JSON object"), text("l.json", "[1, 2]\n")),
    case("bench estimate --train t.json --rollout l.json # the rollout's a list",
         ("--rollout", "l.json", "JSON object"),
         both(text("l.json", "[1, 2]\n"), text("t.json", '{"image_size": 128, "vae_channels": '
                                                          '[32, 64, 128, 256, 512]}\n'))),
    case("bench latency --run apple=run", ("apple",), RUN),
    case("bench latency --run vae=nope", ("--run", "nope")),
    case("bench rollout --flights 0", ("--flights",)),
    case("bench rollout --address auto", ("--address", "--backend ray")),
    case("bench rollout --backend ray --address 127.0.0.1:1", ("--address 127.0.0.1:1",)),
]


# -- the check ---------------------------------------------------------------------------------


def tree(root: Path) -> dict[str, tuple[int, int]]:
    """Every file and folder under ``root``: relative name → (size, mtime ns); folders size -1."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            st = p.lstat()
            out[str(p.relative_to(root))] = (-1 if p.is_dir() else st.st_size, st.st_mtime_ns)
    return out


def check(row: Case, code: int, stdout: str, stderr: str) -> None:
    said = stdout + stderr
    assert "Traceback" not in said, said
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert code == 2, said
    assert len(lines) == 1 and lines[0].startswith("orchardnav: error: "), said
    for name in row.names:
        assert name in lines[0], f"{name!r} not named in: {lines[0]}"


@pytest.mark.parametrize("row", CASES)
def test_bad_input_is_one_line_and_leaves_nothing(row: Case, tmp_path: Path, monkeypatch, capsys) -> None:
    from orchardnav.cli.main import run

    work = tmp_path / "work"
    work.mkdir()
    row.setup(work)
    before = tree(work)
    monkeypatch.chdir(work)
    monkeypatch.setenv("COLUMNS", "200")
    code = run(list(row.args))
    out = capsys.readouterr()
    check(row, code, out.out, out.err)
    assert tree(work) == before


SUBPROCESS_CASES = [next(c for c in CASES if c.id.startswith(cmd))
                    for cmd in ("world make", "data info", "train vae", "eval ttest", "dagger")]
"""The first row of a few commands, also run as a real ``python -m orchardnav.cli.main``."""


@pytest.mark.parametrize("row", SUBPROCESS_CASES)
def test_the_installed_command_says_the_same(row: Case, tmp_path: Path) -> None:
    work = tmp_path / "work"
    work.mkdir()
    row.setup(work)
    before = tree(work)
    env = {**os.environ, "COLUMNS": "200"}
    res = subprocess.run([sys.executable, "-m", "orchardnav.cli.main", *row.args], cwd=work,
                         capture_output=True, text=True, timeout=row.timeout_s, env=env)
    check(row, res.returncode, res.stdout, res.stderr)
    assert tree(work) == before


@pytest.mark.parametrize("cmd", [f"{DAGGER} --workdir w", REPRODUCE, "eval fly --controller run --out o",
                                 "bench rollout"])
def test_backend_ray_without_ray_is_one_line_naming_the_extra(cmd: str, tmp_path: Path, monkeypatch,
                                                              capsys) -> None:
    from orchardnav.cli.main import run

    monkeypatch.setitem(sys.modules, "ray", None)  # as if it were not installed
    monkeypatch.chdir(tmp_path)
    row = Case([*shlex.split(cmd), "--backend", "ray"], ("--backend ray", "pip install 'orchardnav[scale]'"),
               lambda d: None, 60.0)
    code = run(row.args)
    out = capsys.readouterr()
    check(row, code, out.out, out.err)
    assert not list(tmp_path.iterdir())


def test_force_overwrites_what_a_plain_call_refuses(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from orchardnav.cli.main import app
    from orchardnav.world import OrchardSpec, make_orchard

    runner = CliRunner()
    spec, png = tmp_path / "o.json", tmp_path / "m.png"
    spec.write_text("old")
    png.write_bytes(b"old")
    res = runner.invoke(app, ["world", "make", str(spec), "--map", str(png), "--preset", "walnut"])
    assert res.exit_code != 0 and spec.read_text() == "old" and png.read_bytes() == b"old"
    res = runner.invoke(app, ["world", "make", str(spec), "--map", str(png), "--preset", "walnut",
                              "--force"])
    assert res.exit_code == 0, res.output
    assert OrchardSpec.load(spec) == make_orchard(preset="walnut") and png.stat().st_size > 1000
    png.write_bytes(b"old")
    assert runner.invoke(app, ["world", "map", str(spec), str(png)]).exit_code != 0
    assert png.read_bytes() == b"old"
    res = runner.invoke(app, ["world", "map", str(spec), str(png), "--force"])
    assert res.exit_code == 0 and png.read_bytes() != b"old"


def test_export_refuses_to_overwrite_without_force(tmp_path: Path, monkeypatch, capsys) -> None:
    pytest.importorskip("onnxruntime")
    from orchardnav.cli.main import run

    controller_run(tmp_path / "run")
    monkeypatch.chdir(tmp_path)
    args = ["export", "run", "o.onnx", "--frame-size", "32x32"]
    assert run(args) == 0
    first = (tmp_path / "o.onnx").stat().st_mtime_ns
    assert run(args) == 2 and "--force" in capsys.readouterr().err
    assert (tmp_path / "o.onnx").stat().st_mtime_ns == first
    assert run([*args, "--force"]) == 0
    assert (tmp_path / "o.onnx").stat().st_mtime_ns > first
