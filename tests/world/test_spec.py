import json

import pytest

from orchardnav.errors import OrchardNavError
from orchardnav.world import PRESETS, OrchardSpec, make_orchard, save_map


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_json_round_trip(preset, tmp_path):
    spec = make_orchard(preset=preset, seed=3, season="autumn")
    assert OrchardSpec.from_json(spec.to_json()) == spec
    spec.save(tmp_path / "o.json")
    assert OrchardSpec.load(tmp_path / "o.json") == spec


def test_same_seed_same_orchard_other_seed_differs():
    a, b, c = (make_orchard(preset="mixed", seed=s) for s in (1, 1, 2))
    assert a == b
    assert a.trees != c.trees


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_paper_geometry(preset):
    p = PRESETS[preset]
    spec = make_orchard(preset=preset, seed=0)
    assert spec.row_spacing == p.row_spacing and spec.tree_spacing == p.tree_spacing
    assert abs(spec.row_length - p.row_length) <= p.tree_spacing / 2
    assert spec.n_tree_rows >= 8 and spec.n_lanes >= 7
    rows = {t.row for t in spec.trees}
    assert rows == set(range(spec.n_tree_rows))


@pytest.mark.parametrize(("preset", "paper"), [("mixed", 73.15), ("walnut", 152.4), ("almond", 146.3)])
def test_rows_are_the_papers_length(preset, paper):
    spec = make_orchard(preset=preset, seed=0)
    assert abs(spec.row_length - paper) <= 0.1  # whole tree spacings, rounded to 1 cm (20 ft: 6.10 m)
    assert max(t.base[0] for t in spec.trees) == pytest.approx(spec.row_length, abs=0.5)


def test_a_given_row_length_holds_the_whole_spacings_that_fit():
    assert make_orchard(preset="mixed", seed=0, row_length=30.0).row_length == pytest.approx(6 * 4.57)
    assert make_orchard(preset="mixed", seed=0, row_length=8.0).row_length == pytest.approx(4.57)
    assert make_orchard(preset="walnut", seed=0, row_length=12.1).row_length == pytest.approx(2 * 6.10)
    # short of one spacing: one all the same
    assert make_orchard(preset="walnut", seed=0, row_length=5.5).row_length == pytest.approx(6.10)


def test_winter_is_bare_and_spring_dense():
    winter = make_orchard(preset="mixed", seed=0, season="winter")
    spring = make_orchard(preset="mixed", seed=0, season="spring")
    assert all(not any(c.radii[0] > 0.5 for c in t.canopies) for t in winter.trees)

    def area(s):
        return sum(c.radii[0] * c.radii[1] for t in s.trees for c in t.canopies)

    assert area(spring) > area(make_orchard(preset="mixed", seed=0, season="summer"))


def test_rates_control_missing_trees_and_branches():
    full = make_orchard(preset="mixed", seed=0, missing_rate=0.0, protrude_rate=0.0)
    sparse = make_orchard(preset="mixed", seed=0, missing_rate=0.5, protrude_rate=2.0)
    assert len(sparse.trees) < 0.7 * len(full.trees)
    assert not any(b.protruding for t in full.trees for b in t.branches)
    assert sum(b.protruding for t in sparse.trees for b in t.branches) > len(sparse.trees)


def test_cloudy_light_is_soft():
    sunny = make_orchard(preset="mixed", weather="sunny").lighting
    cloudy = make_orchard(preset="mixed", weather="cloudy").lighting
    assert cloudy.cloudy and not sunny.cloudy
    assert sum(cloudy.ambient_rgb) > sum(sunny.ambient_rgb)
    assert sum(cloudy.sun_rgb) < sum(sunny.sun_rgb)


@pytest.mark.parametrize(
    "bad",
    [
        {"preset": "apple"},
        {"season": "monsoon"},
        {"time_of_day": "night"},
        {"missing_rate": 1.5},
        {"weather": "rain"},
    ],
)
def test_bad_options_are_named(bad):
    with pytest.raises(OrchardNavError, match=str(next(iter(bad.values())))):
        make_orchard(**bad)


def test_bad_json_is_a_clear_error(tmp_path):
    p = tmp_path / "o.json"
    p.write_text("{not json")
    with pytest.raises(OrchardNavError, match="not valid JSON"):
        OrchardSpec.load(p)
    p.write_text(json.dumps({"preset": "mixed"}))
    with pytest.raises(OrchardNavError):
        OrchardSpec.load(p)
    with pytest.raises(OrchardNavError, match="not found"):
        OrchardSpec.load(tmp_path / "missing.json")


def test_map_png(tmp_path):
    spec = make_orchard(preset="almond", seed=0)
    out = save_map(spec, tmp_path / "map.png", lanes=[2])
    assert out.stat().st_size > 10_000
