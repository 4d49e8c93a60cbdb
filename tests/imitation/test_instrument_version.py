"""A loop workdir made with another measuring instrument (pilot, orchards) is refused, not mixed."""

from __future__ import annotations

import pytest
import yaml

from orchardnav.config import INSTRUMENT_VERSION, save_yaml
from orchardnav.errors import OrchardNavError
from orchardnav.imitation.loop import PROFILE_FILE, check_workdir
from orchardnav.imitation.profile import PROFILES


def test_a_workdir_of_an_older_instrument_is_refused_and_left_as_it_was(tmp_path):
    profile = PROFILES["tiny"]()
    assert profile.instrument == INSTRUMENT_VERSION
    save_yaml(profile, tmp_path / PROFILE_FILE)
    assert check_workdir(tmp_path, profile) is False  # the same instrument: continued
    raw = yaml.safe_load((tmp_path / PROFILE_FILE).read_text())
    del raw["instrument"]  # saved before versions were kept
    (tmp_path / PROFILE_FILE).write_text(yaml.safe_dump(raw))
    before = (tmp_path / PROFILE_FILE).read_bytes()
    with pytest.raises(OrchardNavError, match="measuring instrument 1"):
        check_workdir(tmp_path, profile)
    assert (tmp_path / PROFILE_FILE).read_bytes() == before
