"""Fixtures the deploy tests share."""

from __future__ import annotations

import pytest
from deploy_helpers import small_vae_run

from orchardnav.models.onnx_export import export_onnx


@pytest.fixture(scope="session")
def vae_export(tmp_path_factory):
    """(run folder, its .onnx export for 48×64 frames, the export's report): made once."""
    run = small_vae_run(tmp_path_factory.mktemp("vae"))
    out = run.parent / "vae.onnx"
    return run, out, export_onnx(run, out, frame_hw=(48, 64))
