from typer.testing import CliRunner

from orchardnav.cli.main import app
from orchardnav.world import OrchardSpec, make_orchard


def test_world_make_and_map(tmp_path):
    out, png = tmp_path / "o.json", tmp_path / "m.png"
    res = CliRunner().invoke(
        app, ["world", "make", str(out), "--preset", "walnut", "--seed", "3", "--map", str(png)]
    )
    assert res.exit_code == 0, res.output
    assert OrchardSpec.load(out) == make_orchard(preset="walnut", seed=3)
    gap_line = next(line for line in res.output.splitlines() if line.startswith("narrowest gap"))
    narrowest, per_row = gap_line.split(": ", 1)[1].split("; rows 0–7: ")
    assert narrowest.startswith("1.6") and narrowest.endswith(")")
    assert len(per_row.split()) == 8 + 1 and all(float(g) >= 1.6 for g in per_row.split()[:-1])
    assert png.stat().st_size > 10_000
    res = CliRunner().invoke(app, ["world", "map", str(out), str(tmp_path / "again.png")])
    assert res.exit_code == 0 and (tmp_path / "again.png").is_file()


def test_bad_preset_is_one_line_exit_2(tmp_path):
    import subprocess
    import sys

    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "orchardnav.cli.main",
            "world",
            "make",
            str(tmp_path / "o.json"),
            "--preset",
            "apple",
        ],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [
        "orchardnav: error: --preset: preset 'apple' unknown; expected one of ['almond', 'mixed', 'walnut']"
    ]
    assert not (tmp_path / "o.json").exists()
