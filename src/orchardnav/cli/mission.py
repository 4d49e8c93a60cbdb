"""`orchardnav mission …`: whole-block missions, beyond the paper: the row's end recognised
from the camera (`orchardnav.imitation.row_end`)."""

from __future__ import annotations

from pathlib import Path

import typer

app = typer.Typer(help="Whole-block missions: the row's end from the camera, headland turns.",
                  no_args_is_help=True)


@app.command("row-end")
def row_end(
    workdir: Path = typer.Option(..., "--workdir", help="A VAE loop's workdir (orchardnav dagger, or "
                                                        "reproduce's W/seed_S/vae)."),
    out: Path = typer.Option(..., "--out", help="Folder for the detector (OUT/detector) and row_end.json."),
    horizon_m: float = typer.Option(3.0, help="A frame is row end when the last tree is this near, m."),
    stride: int = typer.Option(3, help="Every stride-th tick of each flight is used."),
    confirm_ticks: int = typer.Option(15, help="Ticks in a row over the threshold that raise the flag."),
    seed: int = typer.Option(0, help="Seeds the split of the flights and the fit."),
    progress: bool = typer.Option(True, help="Progress bars (on a terminal)."),
) -> None:
    """Fit a row-end detector (the loop's VAE encoder + a small head) on half of a VAE loop's
    flights, labelled from the simulator's geometry, and judge it on the other half: AUC,
    precision, recall, where the flag rises before the row's end (docs/mission.md)."""
    from orchardnav.imitation.row_end import DETECTOR_DIR, REPORT_FILE, fit_row_end

    report = fit_row_end(workdir, out, horizon_m=horizon_m, stride=stride, confirm_ticks=confirm_ticks,
                         seed=seed, progress=progress)
    h = report["held_out"]
    at = h["flag_at_m_before_end"]
    where = "-" if at["mean"] is None else f"{at['mean']:.1f} ± {at['std']:.1f} m"
    typer.echo(f"held out: AUC {h['auc']:.3f}, precision {h['precision']:.2f}, recall {h['recall']:.2f}; "
               f"flag {where} before the row's end, early on {h['early']} and missed on {h['missed']} of "
               f"{h['flights']} flights (threshold {report['threshold']:.2f})")
    typer.echo(f"detector: {Path(out).resolve() / DETECTOR_DIR}; report: {Path(out).resolve() / REPORT_FILE}")
