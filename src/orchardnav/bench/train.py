"""Training throughput: VAE images/s and policy samples/s, the loader feeding them, peak memory.

The step rates measure the real training step (`Trainer.step` on the task's losses: forward,
backward, Adam update) on synthetic tensors after warm-up steps: the compute ceiling. The loader
rate is the data path those steps read through, timed on its own: frames from the resized-frame
cache of a recorded dataset, batched and augmented as the VAE's training batches are.
"""

from __future__ import annotations

import resource
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch
from torch.utils.data import DataLoader

from orchardnav.data.augment import AugmentConfig, augment_batch
from orchardnav.data.reader import FlightDataset
from orchardnav.data.recorder import Recorder
from orchardnav.data.schema import EpisodeMeta
from orchardnav.data.torch import ImageFrames, Sample
from orchardnav.keys import PILOT, STATE_DIM
from orchardnav.models.policy import LatentPolicy, PolicyConfig
from orchardnav.models.vae import VAE, VAEConfig, to_model_range
from orchardnav.models.vae_controller import VAEController
from orchardnav.tick import Tick
from orchardnav.train.policy import PolicyTask, PolicyTrainConfig
from orchardnav.train.trainer import Trainer, TrainerConfig, cpu_has_native_bf16
from orchardnav.train.vae import VAETask, VAETrainConfig


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _time_steps(trainer: Any, make_batch: Any, steps: int, warmup: int) -> float:
    task = trainer.task
    task.set_mode(True)
    for i in range(warmup + steps):
        if i == warmup:
            _sync(trainer.device)
            t0 = time.perf_counter()
        batch = task.prepare_batch(make_batch(), True, trainer.rng)
        with trainer.autocast():
            losses = task.losses(batch, True, trainer.rng)
        trainer.step(losses)
    _sync(trainer.device)
    return time.perf_counter() - t0


def peak_rss_mib() -> dict[str, float]:
    """Peak resident memory so far, MiB: this process, and its largest finished child."""
    kib = 1024.0  # ru_maxrss is in KiB on Linux
    return {
        "peak_rss_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / kib, 1),
        "peak_rss_children_mib": round(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / kib, 1),
    }


def _encode_rate(vae: VAE, images: torch.Tensor, steps: int, warmup: int, channels_last: bool) -> float:
    """Encoder forward passes (the latents of a policy fit), images/s."""
    vae.eval()
    x = to_model_range(images.to(next(vae.parameters()).device).float() / 255.0)
    if channels_last:
        x = x.contiguous(memory_format=torch.channels_last)
    with torch.inference_mode():
        for i in range(warmup + steps):
            if i == warmup:
                _sync(x.device)
                t0 = time.perf_counter()
            vae.encoder(x)
        _sync(x.device)
    return images.shape[0] * steps / (time.perf_counter() - t0)


def record_frames(root: Path, n: int, size: int, seed: int) -> FlightDataset:
    """A recorded dataset of ``n`` synthetic ``size``×``size`` frames (one episode, PNG)."""
    from orchardnav.bench.data import synthetic_frames

    frames = synthetic_frames(min(n, 64), size, size, seed)
    state = torch.zeros(STATE_DIM).numpy()
    with Recorder(root, codec="png") as rec:
        rec.begin_episode(EpisodeMeta(source="bench", seed=seed))
        for i in range(n):
            rec.append(Tick(timestamp=i / 30.0, image=frames[i % len(frames)], state=state, command=0.0,
                            controlled_by=PILOT, pilot_command=0.0))
        rec.end_episode()
    return FlightDataset(root)


def loader_rate(frames: ImageFrames, batch_size: int, workers: int, device: torch.device, seed: int,
                max_images: int) -> float:
    """VAE training batches through a DataLoader, augmented as `VAETask.prepare_batch` does, images/s."""
    loader = DataLoader(frames, batch_size=batch_size, shuffle=True, num_workers=workers, drop_last=True,
                        generator=torch.Generator().manual_seed(seed))
    gen = torch.Generator(device=device).manual_seed(seed)
    cfg = AugmentConfig()
    done, t0 = 0, time.perf_counter()
    while done < max_images:
        for batch in loader:
            augment_batch(batch.to(device), None, None, cfg, gen)
            done += batch.shape[0]
            if done >= max_images:
                break
    _sync(device)
    return done / (time.perf_counter() - t0)


def bench_train(
    device: str = "auto",
    image_size: int = 128,
    vae_batch: int = 32,
    policy_batch: int = 128,
    vae_steps: int = 5,
    policy_steps: int = 50,
    warmup: int = 2,
    threads: int | None = None,
    loader_frames: int = 512,
    loader_images: int = 2048,
    seed: int = 0,
    vae_model: VAEConfig | None = None,
) -> dict[str, Any]:
    """VAE training images/s and policy training samples/s (latent fast path and full path).

    The VAE is timed twice: in float32 with the default memory order, and on the path training
    takes (``amp: auto``, channels_last); ``vae_speedup`` is their ratio. The loader reads
    ``loader_images`` augmented frames from a dataset of ``loader_frames``, in as many worker
    processes as training uses on this device; ``loader_share_of_step`` is the fraction of a
    training step's time the loader would take if it ran in series with it (as it does on a CPU,
    where training loads in the main process).

    Args:
        device: auto, cpu or cuda.
        image_size: VAE input side, px (paper: 128).
        vae_batch: images per VAE step (paper: 128; smaller keeps a CPU run short).
        policy_batch: samples per policy step (paper: 128).
        vae_steps: timed VAE steps.
        policy_steps: timed policy steps (each path).
        warmup: untimed steps first.
        threads: torch CPU threads (default: torch's).
        loader_frames: frames in the loader's dataset.
        loader_images: frames timed through the loader.
        seed: seeds the data, the weights and the loader's order.
        vae_model: the VAE's sizes (default: the paper's at ``image_size``); its
            ``image_size`` then overrides the argument.

    Returns:
        A JSON-safe dict of rates and the settings that produced them.
    """
    import tempfile

    from torch.utils.data import TensorDataset


    if threads:
        torch.set_num_threads(threads)
    tcfg = TrainerConfig(device=device, progress=False, batch_size=vae_batch)
    model = vae_model or VAEConfig(image_size=image_size)
    image_size = model.image_size
    vcfg = VAETrainConfig(model=model, trainer=tcfg)
    images = torch.randint(0, 256, (vae_batch, 3, image_size, image_size), dtype=torch.uint8,
                           generator=torch.Generator().manual_seed(seed))
    dummy = TensorDataset(torch.zeros(1))
    with tempfile.TemporaryDirectory() as tmp:
        rates = {}
        # float32 in the default memory order, then the path training takes (amp, channels_last)
        for name, cfg in (("fp32", replace(tcfg, amp="off", channels_last=False)), ("chosen", tcfg)):
            torch.manual_seed(seed)
            vae = VAE(vcfg.model)
            vt = Trainer(VAETask(vae, vcfg, None), cfg, dummy, None, tmp)
            rates[name] = vae_batch * vae_steps / _time_steps(vt, lambda: images, vae_steps, warmup)

        out: dict[str, Any] = {
            "device": str(vt.device),
            "device_name": torch.cuda.get_device_name(vt.device) if vt.device.type == "cuda"
            else "cpu",
            "amp": str(vt.amp_dtype).replace("torch.", "") if vt.amp_dtype else "off",
            "channels_last": vt.channels_last,
            "cpu_native_bf16": cpu_has_native_bf16(),
            "torch": str(torch.__version__),
            "threads": torch.get_num_threads(),
            "image_size": image_size,
            "vae_channels": list(model.channels),
            "vae_latent_dim": model.latent_dim,
            "vae_batch": vae_batch,
            "vae_images_per_s": round(rates["chosen"], 1),
            "vae_images_per_s_fp32": round(rates["fp32"], 1),
            "vae_speedup": round(rates["chosen"] / rates["fp32"], 2),
            "vae_encode_images_per_s": round(
                _encode_rate(vae, images, vae_steps, warmup, vt.channels_last), 1),
        }
        frames = ImageFrames(record_frames(Path(tmp) / "frames", loader_frames, image_size, seed),
                             size=image_size, progress=False)
        workers = vt.loader_workers()
        rate = loader_rate(frames, vae_batch, workers, vt.device, seed, loader_images)
        out.update({
            "loader_images_per_s": round(rate, 1),
            "loader_workers": workers,
            "loader_share_of_step": round(rates["chosen"] / rate, 3),
        })
        ptc = TrainerConfig(device=device, progress=False, batch_size=policy_batch)
        latent = vae.cfg.latent_dim
        for path in ("latents", "images"):
            pcfg = PolicyTrainConfig(trainer=ptc, precompute_latents=path == "latents")
            ctrl = VAEController.from_parts(vae, LatentPolicy(PolicyConfig(latent_dim=latent)))
            pt = Trainer(PolicyTask(ctrl, pcfg), ptc, dummy, None, tmp)
            b = policy_batch
            if path == "latents":
                lat = (torch.randn(b, 2, latent), torch.zeros(b, 2, latent),
                       torch.randn(b, STATE_DIM), torch.rand(b) * 2 - 1, torch.ones(b))
                batch_fn = lambda lat=lat: lat  # noqa: E731
                steps = policy_steps
            else:
                smp = Sample(
                    torch.randint(0, 256, (b, 3, image_size, image_size), dtype=torch.uint8),
                    torch.randn(b, STATE_DIM), torch.rand(b) * 2 - 1,
                )
                batch_fn = lambda smp=smp: smp  # noqa: E731
                steps = max(2, policy_steps // 10)
            secs = _time_steps(pt, batch_fn, steps, warmup)
            out[f"policy_{path}_samples_per_s"] = round(b * steps / secs, 1)
        out["policy_batch"] = policy_batch
    out.update(peak_rss_mib())
    return out


def _status_mib(field: str) -> float:
    """A ``/proc/self/status`` memory field (``RssAnon``, ``RssFile``), MiB; 0 where it is not
    available (not Linux)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return 0.0


def bench_train_memory(
    frames: tuple[int, ...] = (2000, 8000),
    image_size: int = 128,
    batch_size: int = 128,
    seed: int = 0,
    workdir: str | Path | None = None,
) -> dict[str, Any]:
    """Does an epoch over more frames take more memory? One pass of the VAE's training loader
    (in this process, as on a CPU) over datasets of each size in ``frames``.

    The frames stay on disk in the resized-frame cache and are memory-mapped: the pages an
    epoch reads are file-backed (``RssFile``, page cache the kernel can drop), while what the
    process itself holds is anonymous memory (``RssAnon``). Sampled every 20 ms.

    Returns:
        Per size: the cache's MiB on disk, the anonymous memory before the pass and its peak
        during it, and the file-backed peak, MiB.
    """
    import tempfile
    import threading

    torch.manual_seed(seed)
    out: dict[str, Any] = {"image_size": image_size, "batch_size": batch_size, "sizes": {}}
    with tempfile.TemporaryDirectory(dir=workdir) as tmp:
        for n in frames:
            ds = record_frames(Path(tmp) / f"ds{n}", n, image_size, seed)
            data = ImageFrames(ds, size=image_size, progress=False)
            cache_mib = sum(f.stat().st_size for f in (Path(tmp) / f"ds{n}").rglob("*.u8")) / 2**20
            before = _status_mib("RssAnon")
            peaks = {"RssAnon": before, "RssFile": _status_mib("RssFile")}
            stop = threading.Event()

            def sample(peaks: dict[str, float] = peaks, stop: threading.Event = stop) -> None:
                while not stop.wait(0.02):
                    for key in peaks:
                        peaks[key] = max(peaks[key], _status_mib(key))

            watcher = threading.Thread(target=sample, daemon=True)
            watcher.start()
            epoch = len(data) - len(data) % batch_size
            rate = loader_rate(data, batch_size, 0, torch.device("cpu"), seed, epoch)
            stop.set()
            watcher.join()
            out["sizes"][str(n)] = {
                "cache_mib": round(cache_mib, 1),
                "anon_mib_before": round(before, 1),
                "anon_mib_peak": round(peaks["RssAnon"], 1),
                "file_mib_peak": round(peaks["RssFile"], 1),
                "images_per_s": round(rate, 1),
            }
            del data, ds
    out.update(peak_rss_mib())
    return out
