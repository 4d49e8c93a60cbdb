"""What a roll-out flies: a trained controller in torch, or its exported graph on onnxruntime.

At batch 1 on a CPU the exported graph (`orchardnav.models.onnx_export`) computes the same
command as torch (within `FP32_TOLERANCE`, checked at export) in a fraction of the time: the
VAE controller's tick at 96 px drops from 2.4 to 0.45 ms, DroNet's from 3.2 to 0.40 ms on the
2-core machine of `docs/scaling.md`. So with ``auto`` (the default) every flight flies the graph
wherever onnxruntime is installed (the ``deploy`` extra), and torch elsewhere.

The graph is exported once, by the process that plans the flights, for the camera's size into
the flights' own output folder (``<out>/graphs/<run>-<hash>-flight-<H>x<W>.onnx``; a run folder
is an input and is never written), and exported again when the run's weights are newer than
it. Ross 2013 (numpy features) has no graph and flies as its run folder does.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import warnings
from collections.abc import Iterable
from pathlib import Path

from orchardnav.errors import OrchardNavError
from orchardnav.models.builtin import is_builtin
from orchardnav.models.checkpoint import WEIGHTS_FILE
from orchardnav.models.onnx_runtime import is_onnx_file

RUNTIMES = ("auto", "torch", "onnxruntime")
"""``auto``: onnxruntime where it is installed and the controller exports, else torch;
``torch``: the run folder as trained; ``onnxruntime``: the exported graph, or an error."""
CHECK_FRAMES = 4
"""Random frames a flight graph is checked on against torch when it is exported."""
DEPLOY_EXTRA = "pip install 'orchardnav[deploy]'"
"""What installs onnxruntime and the exporter."""


def check_runtime(runtime: str) -> str:
    """``runtime`` if it is one of `RUNTIMES`, else a clear error."""
    if runtime not in RUNTIMES:
        raise OrchardNavError(f"runtime must be one of {', '.join(RUNTIMES)}, got {runtime!r}")
    return runtime


def onnxruntime_installed() -> bool:
    """True where onnxruntime and the exporter (onnx, onnxscript) import."""
    return all(importlib.util.find_spec(m) is not None for m in ("onnxruntime", "onnx", "onnxscript"))


GRAPHS_DIR = "graphs"
"""The folder of a batch's output (`eval.rollout.run_flights`) that holds its flight graphs."""


def flight_graph(run_dir: str | Path, frame_hw: tuple[int, int], graphs: str | Path) -> Path:
    """Where the graph of ``run_dir`` that a flight at camera size ``frame_hw`` (height, width
    px) flies is kept in the folder ``graphs``: named by the run folder's name and a hash of its
    path, so two runs of the same name keep a graph each."""
    h, w = frame_hw
    run = Path(run_dir).resolve()
    tag = hashlib.sha1(str(run).encode()).hexdigest()[:8]
    return Path(graphs) / f"{run.name}-{tag}-flight-{h}x{w}.onnx"


def _fresh(graph: Path, run_dir: Path) -> bool:
    weights = run_dir / WEIGHTS_FILE
    return (graph.is_file() and weights.is_file()
            and os.stat(graph).st_mtime_ns >= os.stat(weights).st_mtime_ns)


def flown_as(runs: Iterable[str], runtime: str, frame_hw: tuple[int, int],
             graphs: str | Path) -> dict[str, str]:
    """The path each controller flies as: its exported graph, or itself.

    Args:
        runs: controllers' run folders (or ``.onnx`` files, which fly as they are).
        runtime: one of `RUNTIMES`.
        frame_hw: the camera's (height, width), px: the graph takes frames of that size.
        graphs: the folder the graphs are kept in (made when one is exported): the flights'
            output, never an input.

    Returns:
        ``{run: path}``: ``flight_graph(run, frame_hw, graphs)``, exported here if missing or
        older than the run's weights, for a VAE controller or DroNet run under ``auto`` (with
        onnxruntime installed) or ``onnxruntime``; else ``run``.
    """
    check_runtime(runtime)
    out = {run: run for run in runs}
    flown_itself = [run for run in out if is_onnx_file(run) or is_builtin(run)]
    to_export = [run for run in out if run not in flown_itself] if runtime != "torch" else []
    if not to_export:
        return out
    if not onnxruntime_installed():
        if runtime == "onnxruntime":
            raise OrchardNavError(
                f"runtime onnxruntime needs onnxruntime, onnx and onnxscript: {DEPLOY_EXTRA}")
        return out
    from orchardnav.models.onnx_export import export_onnx, exportable, random_ticks
    from orchardnav.models.registry import load_controller

    for run in to_export:
        graph = flight_graph(run, frame_hw, graphs)
        if _fresh(graph, Path(run)):
            out[run] = str(graph)
            continue
        controller = load_controller(run)
        if not exportable(controller):
            continue  # ross2013: numpy, no graph
        try:
            graph.parent.mkdir(parents=True, exist_ok=True)
            export_onnx(run, graph, frame_hw=frame_hw, check=random_ticks(CHECK_FRAMES, frame_hw),
                        controller=controller)
        except (OrchardNavError, OSError) as exc:  # OSError: a folder we may not write in
            if runtime == "onnxruntime":
                raise OrchardNavError(f"{run}: cannot export its flight graph ({exc})") from exc
            warnings.warn(f"{run}: flying in torch, the export failed ({exc})", stacklevel=2)
            continue
        out[run] = str(graph)
    return out
