"""`orchardnav bench …`: benchmarks that print one JSON object each."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from orchardnav.cli.flags import ADDRESS, BACKEND, RUNTIME, WORKERS_HELP
from orchardnav.errors import OrchardNavError

app = typer.Typer(help="Benchmarks printing JSON.", no_args_is_help=True)


def emit(result: dict, as_json: bool) -> None:
    """Print a benchmark result: JSON on one line, or `key: value` lines."""
    if as_json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key}: {value}")


@app.command("train")
def train(
    as_json: bool = typer.Option(False, "--json", help="Print one JSON line."),
    device: str = typer.Option("auto", "--device", help="auto, cpu or cuda."),
    image_size: int = typer.Option(128, "--image-size", help="VAE input side, px."),
    vae_batch: int = typer.Option(32, "--vae-batch", help="Images per VAE step."),
    policy_batch: int = typer.Option(128, "--policy-batch", help="Samples per policy step."),
    vae_steps: int = typer.Option(5, "--vae-steps", help="Timed VAE steps."),
    policy_steps: int = typer.Option(50, "--policy-steps", help="Timed policy steps."),
    loader_frames: int = typer.Option(512, help="Frames in the loader's recorded dataset."),
    loader_images: int = typer.Option(2048, help="Augmented frames timed through the loader."),
    profile: str | None = typer.Option(None, help="Time this imitation-loop profile's VAE (sizes and "
                                       "batch), e.g. quick; default: the paper's at --image-size."),
) -> None:
    """Training throughput: VAE images/s (float32 and the path training takes, their ratio),
    encoder images/s, policy samples/s, the loader feeding the VAE, peak memory."""
    from orchardnav.bench.train import bench_train

    vae_model = None
    if profile is not None:
        from orchardnav.imitation.profile import get_profile

        vae = get_profile(profile).vae
        vae_model, vae_batch = vae.model, vae.trainer.batch_size
    emit(bench_train(device=device, image_size=image_size, vae_batch=vae_batch,
                     policy_batch=policy_batch, vae_steps=vae_steps,
                     policy_steps=policy_steps, loader_frames=loader_frames,
                     loader_images=loader_images, vae_model=vae_model), as_json)


@app.command("memory")
def memory(
    as_json: bool = typer.Option(False, "--json", help="Print one JSON line."),
    frames: str = typer.Option("2000,8000", help="Dataset sizes, frames (comma-separated)."),
    image_size: int = typer.Option(128, "--image-size", help="Training frame side, px."),
    batch_size: int = typer.Option(128, help="Loader batch size."),
) -> None:
    """Training memory against dataset size: one epoch of the VAE's loader over each size,
    anonymous (held) and file-backed (page cache) memory, MiB."""
    from orchardnav.bench.train import bench_train_memory
    from orchardnav.cli.flags import ints

    emit(bench_train_memory(tuple(ints(frames, "--frames")), image_size, batch_size), as_json)


@app.command("estimate")
def estimate(
    train: Path = typer.Option(..., "--train", help="`bench train --json` output measured on the machine."),
    rollout: Path = typer.Option(..., "--rollout", help="`bench rollout --json` output measured on it, "
                                 "at the profile's camera size."),
    profile: str = typer.Option("paper", help="Imitation-loop profile: paper, quick or tiny."),
    intervention_rate: float = typer.Option(0.2, help="Share of agent ticks the pilot flies (policy data)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON line."),
) -> None:
    """How long one imitation loop of a profile would take on the machine those rates came from."""
    from orchardnav.bench.estimate import MeasuredRates, estimate_loop
    from orchardnav.imitation.profile import get_profile

    loop = get_profile(profile)
    timed = read_json_line(train, "--train")
    model = loop.vae.model
    if (timed.get("image_size"), timed.get("vae_channels")) != (model.image_size, list(model.channels)):
        raise OrchardNavError(
            f"--train {train}: timed a VAE of {timed.get('image_size')} px, channels "
            f"{timed.get('vae_channels')}; profile {profile!r} fits {model.image_size} px, channels "
            f"{list(model.channels)}: measure it with `orchardnav bench train --profile {profile} --json`")
    rates = MeasuredRates.from_bench(timed, read_json_line(rollout, "--rollout"))
    emit(estimate_loop(loop, rates, intervention_rate), as_json)


def read_json_line(path: Path, flag: str) -> dict:
    """The last line of a benchmark's output, a JSON object; a missing or broken file, or JSON
    of another shape, is one error naming the file."""
    try:
        doc = json.loads(path.read_text().strip().splitlines()[-1])
    except (OSError, ValueError, IndexError) as exc:
        raise OrchardNavError(f"{flag} {path}: not a benchmark's JSON output ({exc})") from exc
    if not isinstance(doc, dict):
        raise OrchardNavError(f"{flag} {path}: expected a JSON object (a benchmark's --json line), "
                              f"got a {type(doc).__name__}")
    return doc


@app.command("data")
def data(
    as_json: bool = typer.Option(False, "--json", help="Print one JSON line."),
    record_ticks: int = typer.Option(300, help="640×480 ticks recorded in each of two episodes."),
    loader_samples: int = typer.Option(6144, help="Training samples timed through each loader."),
    batch_size: int = typer.Option(128, help="Loader batch size."),
    size: int = typer.Option(128, help="Training frame side, px."),
) -> None:
    """Flight dataset: recorder ticks/s at 640×480, training-loader samples/s at 128×128."""
    from orchardnav.bench.data import bench_data

    emit(bench_data(record_ticks=record_ticks, loader_samples=loader_samples, batch_size=batch_size,
                    size=size), as_json)


@app.command("sim")
def sim(
    as_json: bool = typer.Option(False, "--json", help="Print one JSON line."),
    preset: str = typer.Option("mixed", help="Orchard preset."),
    ticks: int = typer.Option(600, help="Timed control ticks at 128×128."),
    ticks_large: int = typer.Option(200, help="Timed control ticks at 640×480."),
) -> None:
    """Simulator speed: frames/s with the expert flying (physics, control and camera included)."""
    from orchardnav.bench.sim import bench_sim

    emit(bench_sim(preset=preset, ticks=ticks, ticks_large=ticks_large), as_json)


@app.command("rollout")
def rollout(
    as_json: bool = typer.Option(False, "--json", help="Print one JSON line."),
    workers: int | None = typer.Option(None, help=WORKERS_HELP),
    backend: str = BACKEND.default,
    address: str | None = ADDRESS.default,
    flights: int = typer.Option(8, help="Short flights (6 m rows) to fly."),
    image_size: int = typer.Option(32, help="Camera side, px (tiny profile: 32, quick: 96)."),
    record: bool = typer.Option(True, help="Record every tick into the flights' datasets, as the loop does."),
    seed: int = typer.Option(0, help="Seeds the flights."),
    controller: Path | None = typer.Option(
        None, help="A trained controller's run folder flies, the pilot watching (default: the pilot flies)."),
    runtime: str = RUNTIME.default,
) -> None:
    """Roll-out throughput: ticks/s and flights/s of short simulated flights on a backend."""
    from orchardnav.bench.rollout import bench_rollout

    emit(bench_rollout(workers=workers, backend=backend, flights=flights, address=address, record=record,
                       image_size=image_size, seed=seed, controller=controller, runtime=runtime), as_json)


@app.command("latency")
def latency(
    as_json: bool = typer.Option(False, "--json", help="Print one JSON line."),
    run: list[str] = typer.Option([], "--run", help="NAME=RUN: time this run folder as vae, dronet or "
                                  "ross2013 (repeatable); default: all three at the paper's sizes."),
    frame: str = typer.Option("480x640", "--frame-size", help="Camera frame HEIGHTxWIDTH, px."),
    iterations: int = typer.Option(200, help="Timed frames per entry."),
    warmup: int = typer.Option(20, help="Untimed frames first."),
    int8: bool = typer.Option(True, help="Also quantise to int8 and time it."),
    monitor: Path | None = typer.Option(None, help="A risk monitor's run folder (monitor fit's OUT/monitor) "
                                                   "to time; default: one at the paper's sizes."),
) -> None:
    """Processing time per frame: each controller on torch, onnxruntime fp32 and int8, 1 and 2 threads,
    and the risk monitor's in torch."""
    from orchardnav.bench.latency import bench_latency
    from orchardnav.cli.flags import frame_size, named_paths

    emit(bench_latency(named_paths(run, "--run"), frame_size(frame), iterations, warmup, int8=int8,
                       monitor=monitor), as_json)
