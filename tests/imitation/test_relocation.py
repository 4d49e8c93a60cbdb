"""A workdir holds no path of its own location: copied elsewhere, it resumes and flies from there."""

import json
import shutil

import pytest

from orchardnav.eval.evaluate import evaluate
from orchardnav.eval.rollout import RolloutConfig
from orchardnav.imitation import run_dagger, tiny_profile
from orchardnav.models.checkpoint import read_provenance
from orchardnav.sim.config import SimConfig
from orchardnav.world.conditions import FlightConditions

pytestmark = pytest.mark.filterwarnings("ignore:no validation set")

TEXT = {".json", ".yaml", ".yml"}


@pytest.fixture(scope="module")
def moved(tmp_path_factory):
    first = tmp_path_factory.mktemp("first") / "w"
    summary = run_dagger(first, tiny_profile(), workers=1, progress=False)
    copy = tmp_path_factory.mktemp("second") / "w"
    shutil.copytree(first, copy)
    shutil.rmtree(first)  # nothing may still point there
    return first, copy, summary


def test_no_file_names_the_original_location(moved):
    first, copy, _ = moved
    for path in copy.rglob("*"):
        if path.suffix in TEXT:
            assert str(first) not in path.read_text(), path


def test_the_copy_reads_its_own_runs(moved):
    _, copy, summary = moved
    assert run_dagger(copy, tiny_profile(), workers=1, progress=False) == summary
    fit = json.loads((copy / "iter_1" / "fit.json").read_text())
    assert fit["policy"] == "iter_1/policy"
    prov = read_provenance(copy / "iter_1" / "policy")
    assert prov.dataset == str((copy / "dataset").resolve())
    assert prov.parent == str((copy / "iter_0" / "vae").resolve())


def test_the_copy_is_evaluated_from_where_it_is(moved, tmp_path):
    _, copy, _ = moved
    doc = evaluate(copy / "iter_1" / "policy", tmp_path / "eval",
                   FlightConditions(row_length=6.0), rows=(6,), workers=1, progress=False,
                   rollout=RolloutConfig(sim=SimConfig(image_width=32, image_height=32, max_time_s=12.0),
                                         record=False))
    assert doc["rollouts"]["flights"] == 1


def test_an_output_folder_refuses_flights_of_another_controller(moved, tmp_path):
    from orchardnav.errors import OrchardNavError

    _, copy, _ = moved
    rollout = RolloutConfig(sim=SimConfig(image_width=32, image_height=32, max_time_s=12.0), record=False)
    out = tmp_path / "eval"
    evaluate(copy / "iter_1" / "policy", out, FlightConditions(row_length=6.0), rows=(6,), workers=1,
             progress=False, rollout=rollout)
    with pytest.raises(OrchardNavError, match="controller"):
        evaluate(copy / "iter_0" / "policy", out, FlightConditions(row_length=6.0), rows=(6,), workers=1,
                 progress=False, rollout=rollout)
    with pytest.raises(OrchardNavError, match="conditions"):
        evaluate(copy / "iter_1" / "policy", out, FlightConditions(row_length=6.0, speed=0.8), rows=(6,),
                 workers=1, progress=False, rollout=rollout)
