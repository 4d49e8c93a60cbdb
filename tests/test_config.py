"""`orchardnav.config`: YAML ↔ dataclasses; a bad value names its field by its dotted path."""

from __future__ import annotations

import pytest

from orchardnav.config import from_dict, load_yaml
from orchardnav.errors import OrchardNavError
from orchardnav.train.vae import VAETrainConfig


@pytest.mark.parametrize(("data", "message"), [
    ({"trainer": {"epochs": "ten"}}, "trainer.epochs: expected an integer, got 'ten'"),
    ({"trainer": {"epochs": 2.5}}, "trainer.epochs: expected an integer, got 2.5"),
    ({"beta": True}, "beta: expected a number, got True"),
    ({"trainer": 3}, "trainer: expected a mapping, got 3"),
    ({"model": {"channels": 5}}, "model.channels: expected a list, got 5"),
    ({"model": {"channels": [4, "x"]}}, r"model.channels\[1\]: expected an integer, got 'x'"),
    ({"trainer": {"epochz": 1}}, r"trainer: unknown keys \['epochz'\]"),
    ({"trainer": {"epochs": 0}}, "trainer: epochs must be"),
])
def test_a_bad_value_names_its_dotted_path(data, message):
    with pytest.raises(OrchardNavError, match=message):
        from_dict(VAETrainConfig, data)


def test_an_integer_is_a_float_and_the_file_is_named(tmp_path):
    assert from_dict(VAETrainConfig, {"trainer": {"lr": 1}}).trainer.lr == 1.0
    path = tmp_path / "c.yaml"
    path.write_text('trainer: {epochs: "ten"}\n')
    with pytest.raises(OrchardNavError, match=r"c\.yaml: trainer\.epochs"):
        load_yaml(VAETrainConfig, path)
