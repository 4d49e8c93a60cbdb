"""`FlightConditions`: one dataclass for everything a flight varies, checked at the edge."""

import pytest

from orchardnav.config import from_dict, to_dict
from orchardnav.errors import OrchardNavError
from orchardnav.world import WEATHERS, FlightConditions, make_orchard


def test_defaults_are_the_papers_flight():
    c = FlightConditions()
    assert (c.preset, c.speed, c.height) == ("mixed", 0.6, 1.8)
    assert "windy" in WEATHERS


@pytest.mark.parametrize("bad", [{"speed": 0.0}, {"speed": 3.5}, {"height": 1.5}, {"height": 2.1},
                                 {"row": -1}, {"row": 1.5}])
def test_bad_setpoints_name_the_field(bad):
    (name,) = bad
    with pytest.raises(ValueError, match=name):
        FlightConditions(**bad)


@pytest.mark.parametrize("bad", [{"preset": "apple"}, {"season": "monsoon"}, {"weather": "foggy"},
                                 {"missing_rate": 1.0}, {"row_length": 2.0}])
def test_bad_orchard_fields_are_project_errors(bad):
    (name,) = bad
    with pytest.raises(OrchardNavError, match=name):
        FlightConditions(**bad)


def test_replace_refuses_unknown_fields_and_round_trips_yaml_data():
    c = FlightConditions(preset="almond", row=4, weather="windy", speed=1.0)
    assert c.replace(row=5).row == 5
    with pytest.raises(ValueError, match="colour"):
        c.replace(colour="red")
    assert from_dict(FlightConditions, to_dict(c)) == c


def test_the_orchard_it_names_is_the_one_built():
    c = FlightConditions(preset="walnut", season="winter", orchard_seed=3, row_length=12.0)
    spec = make_orchard(c.orchard_options())
    assert (spec.preset, spec.season, spec.seed) == ("walnut", "winter", 3)
    assert spec == make_orchard(preset="walnut", season="winter", seed=3, row_length=12.0)
