"""Every ``orchardnav …`` command the README and docs/*.md print in a code block, as printed.

Each one parses against the real command line (the sub-command exists, every option is one of
its own and its value has the right type), and the cheap ones run, in a temporary folder with
the inputs they name prepared. A command too long for a test (a ``quick`` or ``paper`` loop, a
whole reproduction, a real drone) is only parsed, and `PARSED_ONLY` says why; a new command in
the docs must be either run here (`RUN`) or listed there.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import NamedTuple

import pytest
import typer

from orchardnav.cli.main import CommandLineError, app, run

ROOT = Path(__file__).parents[2]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^\s*(```|~~~)")
COMMAND = re.compile(r"^(?:\$ )?(?:[A-Z_]+=\S+ )*(?:orchardnav|\S*torchrun .*-m orchardnav) (?P<args>.*)$")
ASSIGNMENT = re.compile(r'^(?P<name>[A-Z_][A-Z0-9_]*)="(?P<value>[^"]*)"', re.S)


class Example(NamedTuple):
    where: str
    """``docs/file.md:line``."""
    text: str
    """The command as printed, continuations joined, its ``# …`` comment and ``&`` left off."""
    args: list[str]
    """What comes after ``orchardnav``, the block's shell variables put in."""


def examples() -> list[Example]:
    """Every command in a code block of `DOCS`."""
    found = []
    for doc in DOCS:
        lines = doc.read_text().splitlines()
        in_block, variables, i = False, {}, 0
        while i < len(lines):
            line, start = lines[i].strip(), i + 1
            if FENCE.match(line):
                in_block, variables = not in_block, {}
            elif in_block:
                while line.endswith("\\") and i + 1 < len(lines):
                    i += 1
                    line = line[:-1].rstrip() + " " + lines[i].strip()
                while line.count('"') % 2 and i + 1 < len(lines):  # a quoted value over lines
                    i += 1
                    line += " " + lines[i].strip()
                if m := ASSIGNMENT.match(line):
                    variables[m["name"]] = m["value"]
                elif m := COMMAND.match(line):
                    text = "orchardnav " + " ".join(_words(m["args"]))
                    args = _words(_expand(m["args"], variables))
                    found.append(Example(f"{doc.relative_to(ROOT)}:{start}", text, args))
            i += 1
    return found


def _expand(line: str, variables: dict[str, str]) -> str:
    """``line`` with the ``$NAME`` of its block's ``NAME="…"`` lines put in."""
    return re.sub(r"\$([A-Z_]+)", lambda v: variables.get(v[1], v[0]), line)


def _words(line: str) -> list[str]:
    """A command line's words, its ``# …`` comment and a ``&`` (run in the background) left off."""
    return [w for w in shlex.split(line, comments=True) if w != "&"]


EXAMPLES = examples()


def parse(args: list[str]) -> None:
    """Parse ``orchardnav ARGS`` against the real command, without running it."""
    command = typer.main.get_command(app)
    names = ["orchardnav"]
    rest = list(args)
    while rest and rest[0] in getattr(command, "commands", {}):
        names.append(rest[0])
        command = command.commands[rest.pop(0)]  # type: ignore[attr-defined]
    assert not hasattr(command, "commands"), f"{' '.join(names)} is a group: name one of its commands"
    command.make_context(" ".join(names), rest, resilient_parsing=False)


def test_every_example_parses() -> None:
    bad = []
    for ex in EXAMPLES:
        try:
            parse(ex.args)
        except CommandLineError as exc:
            bad.append(f"{ex.where}: {ex.text}\n    {' '.join(exc.format_message().split())}")
        except AssertionError as exc:
            bad.append(f"{ex.where}: {ex.text}\n    {exc}")
    assert not bad, "doc commands that do not parse:\n" + "\n".join(bad)


PARSED_ONLY = {
    "orchardnav dagger --workdir runs/q --profile quick": "the quick profile: about 16 min",
    "orchardnav dagger --workdir runs/p --profile paper --workers 16": "the paper's scale, a GPU machine",
    "orchardnav dagger --workdir runs/paper --profile paper --backend ray --address ray://HEAD:10001":
        "a Ray cluster",
    "orchardnav dagger --workdir runs/my-sitting --profile quick --pilot human": "a person in a window",
    "orchardnav dagger --workdir runs/my-sitting --profile quick --pilot human:gamepad":
        "a person, a gamepad",
    "orchardnav reproduce --workdir runs/rq --profile quick --seeds 3": "a whole reproduction: hours",
    "orchardnav eval calibrate --out runs/calibration --rows 0,2,4,5,7 --seed 0":
        "the instrument's calibration: 240 flights, about 30 min (a tiny one runs in tests/eval)",
    "orchardnav eval calibrate --out runs/calibration-1.0 --rows 0,2,4,5,7 --seed 0 --speed 1.0":
        "the instrument's calibration at 1.0 m/s: 240 flights (a tiny one runs in tests/eval)",
    "orchardnav eval calibrate --out runs/calibration-0.8 --rows 0,2,4,5,7 --seed 0 --speed 0.8":
        "the instrument's calibration at 0.8 m/s: 240 flights (a tiny one runs in tests/eval)",
    "orchardnav train baseline ross2013 --data runs/ds --out runs/ross2013": "a full fit: minutes",
    "orchardnav train baseline dronet --data runs/ds --out runs/dronet": "a full fit: minutes",
    "orchardnav train baseline dronet-pretrained --weights PATH/model_weights.h5 --out runs/dronet-pre":
        "the authors' DroNet weights, not shipped",
    "orchardnav train baseline dronet-pretrained --weights PATH/model_weights.h5 --finetune --data runs/ds "
    "--out runs/dronet-ft": "the authors' DroNet weights, not shipped",
    "orchardnav train vae --data runs/ds --out runs/vae": "the paper's VAE, full epochs: minutes",
    "orchardnav train policy --vae runs/vae --data runs/ds --out runs/policy": "a full fit: minutes",
    "orchardnav train vae --data runs/ds --out runs/vae --resume": "a full fit: minutes",
    "orchardnav train vae --data runs/me/ds --out runs/me/vae": "the paper's VAE, full epochs: minutes",
    "orchardnav train policy --vae runs/me/vae --data runs/me/ds --out runs/me/policy": "a full fit: minutes",
    "orchardnav export runs/demo/iter_3/policy policy.onnx --frame-size 96x96 --int8 --calibration "
    "runs/demo/dataset --check-flights 4": "int8 calibration and 8 closed-loop flights: minutes",
    "orchardnav bench latency --json": "200 frames per backend and thread count at the paper's sizes",
    "orchardnav bench latency --run vae=runs/demo/iter_3/policy --run dronet=RUN --json":
        "RUN: a DroNet run folder to bring",
    "orchardnav fly --connect serial:///dev/ttyTHS0:921600 --camera /dev/video0 --controller "
    "runs/policy.onnx --record runs/flights --rc-channel 7": "a real drone",
    "orchardnav fly --connect udpin://127.0.0.1:14540 --camera orchardnav://127.0.0.1:5600 --controller "
    "runs/policy --arm --record runs/sim-flights": "flies sim serve's vehicle until stopped (tests/deploy)",
    "orchardnav fly --signing-key ~/.config/orchardnav/link.key --camera orchardnav://127.0.0.1:5600 "
    "--controller runs/policy --arm": "flies sim serve's vehicle until stopped (tests/deploy)",
    "orchardnav fly --camera orchardnav://127.0.0.1:5600 --controller RUN --arm --mission block.json "
    "--row-end DET --block-origin 0,0 --block-heading 0": "a whole block over MAVLink (tests/deploy)",
    "orchardnav signing make ~/.config/orchardnav/link.key": "writes into the user's home",
    "orchardnav sim serve --signing-key ~/.config/orchardnav/link.key --camera-out orchardnav://127.0.0.1:5600":
        "the user's key file",
    "orchardnav sim serve --preset walnut --row 0 --camera-out orchardnav://127.0.0.1:5600 --block":
        "serves until stopped; the row 6 example runs",
    "orchardnav eval gaps --controllers mlp=runs/mlp/iter_3/policy,memory=runs/memory/iter_3/policy --out "
    "runs/gaps --rows 0,1,6,7 --flights 4 --missing-rate 0.25": "32 flights of 20 m",
    "orchardnav mission fly --controller runs/demo/iter_3/policy --row-end runs/demo-row-end/detector --out "
    "runs/demo-mission --preset walnut": "a whole block of 20 m lanes",
    "orchardnav monitor fit --workdir runs/demo --out runs/demo-monitor":
        "needs a loop with ≥ 2 recorded flights; the tiny loop flies 1",
    "orchardnav monitor assist --monitor runs/demo-monitor/monitor --controller runs/demo/iter_3/policy "
    "--out runs/demo-assist --rows 6,7 --flights 4": "16 flights of 20 m",
    "orchardnav sim fly --row 3 --season autumn --record runs/me/ds": "a person in a window",
    "orchardnav sim fly --controller runs/demo/iter_3/policy --row 6 --record runs/me/ds":
        "a person in a window",
    "orchardnav sim fly --pilot gamepad --calibrate": "a gamepad",
    "orchardnav sim fly --pilot gamepad --controller runs/demo/iter_3/policy": "a gamepad",
    "orchardnav sim fly --pilot sim --controller runs/demo/iter_3/policy": "a window, 20 m rows",
}
"""Commands only parsed, each with why it is not run here."""
PARSED_ONLY_PREFIXES = {
    "orchardnav monitor assist $A ": "a quick reproduction's monitor and policy; 8–16 flights of 20 m",
    "orchardnav train vae $C ": "a timing of the paper's VAE, alone and under torchrun (docs/scaling.md)",
    "orchardnav train vae --data /shared/ds --out /shared/runs/vae": "torchrun on two nodes",
}
"""Families of commands only parsed (a block's commands over a shared ``$VARIABLE``)."""

RUN = (
    "orchardnav dagger --workdir runs/t --profile tiny",  # first: its workdir is the others' input
    "orchardnav world make block.json --preset walnut",
    "orchardnav data info runs/me/ds",
    "orchardnav mission row-end --workdir runs/demo --out runs/demo-row-end",
    "orchardnav export runs/demo/iter_3/policy policy.onnx --frame-size 480x640 --check runs/demo/dataset",
)
"""Commands run as printed, in this order, in one folder (`test_the_cheap_examples_run_as_printed`)."""
SERVE = ("orchardnav sim serve --mavlink udpout:127.0.0.1:14540 --camera-out orchardnav://127.0.0.1:5600 "
         "--row 6")
"""Serves until stopped: run for a few seconds, then stopped as a person would (Ctrl-C)."""


def _parsed_only(text: str) -> str | None:
    return PARSED_ONLY.get(text) or next(
        (why for prefix, why in PARSED_ONLY_PREFIXES.items() if text.startswith(prefix)), None)


def test_every_example_is_run_or_listed() -> None:
    texts = {ex.text for ex in EXAMPLES}
    unlisted = [f"{ex.where}: {ex.text}" for ex in EXAMPLES
                if ex.text not in RUN and ex.text != SERVE and _parsed_only(ex.text) is None]
    assert not unlisted, "doc commands neither run nor listed in PARSED_ONLY:\n" + "\n".join(unlisted)
    gone = [t for t in (*RUN, SERVE, *PARSED_ONLY) if t not in texts]
    assert not gone, f"run here but no longer in the docs: {gone}"


def _prepare(folder: Path) -> None:
    """The inputs the docs name, from the tiny loop the first example made (``runs/t``): the
    quick loop's ``runs/demo`` with its last policy as ``iter_3``, a dataset ``runs/me/ds``."""
    loop = folder / "runs" / "t"
    shutil.copytree(loop, folder / "runs" / "demo", symlinks=True)
    shutil.copytree(loop / "iter_1", folder / "runs" / "demo" / "iter_3", symlinks=True)
    (folder / "runs" / "me").mkdir()
    shutil.copytree(loop / "dataset", folder / "runs" / "me" / "ds", symlinks=True)


@pytest.mark.filterwarnings("ignore:no validation set")
def test_the_cheap_examples_run_as_printed(tmp_path: Path, monkeypatch, capsys) -> None:
    pytest.importorskip("onnxruntime")
    by_text = {ex.text: ex for ex in EXAMPLES}
    monkeypatch.chdir(tmp_path)
    for i, text in enumerate(RUN):
        ex = by_text[text]
        code = run(ex.args)
        said = capsys.readouterr()
        assert code == 0, f"{ex.where}: {text}\n{said.out}\n{said.err}"
        if i == 0:
            _prepare(tmp_path)
    assert (tmp_path / "block.json").is_file() and (tmp_path / "policy.onnx").is_file()
    assert (tmp_path / "runs" / "demo-row-end" / "row_end.json").is_file()


def test_the_sim_serve_example_serves_until_stopped(tmp_path: Path) -> None:
    ex = next(ex for ex in EXAMPLES if ex.text == SERVE)
    proc = subprocess.Popen([sys.executable, "-m", "orchardnav.cli.main", *ex.args], cwd=tmp_path, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 60
        first = proc.stdout.readline()  # type: ignore[union-attr]  # "serving …", once it serves
        assert "serving" in first, f"{ex.where}: {first}{proc.stderr.read()}"  # type: ignore[union-attr]
        time.sleep(min(2.0, max(0.0, deadline - time.monotonic())))
        assert proc.poll() is None, f"{ex.where}: ended by itself: {proc.stderr.read()}"  # type: ignore[union-attr]
    finally:
        os.killpg(proc.pid, signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, f"{ex.where}: {err}"
    assert '"mode"' in out and "Traceback" not in err
