"""``dtem params``: the printed defaults are a valid --params file; bad files get one line."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from dtem.cli import main
from dtem.core import Params, ParamsError


def test_defaults_round_trip_as_a_params_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["params"]) == 0
    printed = capsys.readouterr().out
    assert Params.model_validate(json.loads(printed)) == Params()
    f = tmp_path / "p.json"
    f.write_text(printed)
    assert main(["params", "--params", str(f), "--modality", "laser"]) == 0
    laser = json.loads(capsys.readouterr().out)
    assert laser == Params().modality("laser").model_dump(mode="json")


def test_a_bad_file_gives_one_clear_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    f = tmp_path / "bad.json"
    f.write_text('{"c_a": -1, "bogus": 2}')
    assert main(["params", "--params", str(f)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err
    assert "c_a: Input should be greater than 0" in err and "bogus" in err


def test_a_file_changes_only_what_it_names(tmp_path: Path) -> None:
    """A partial file keeps every default it does not name, inside a modality too
    (it used to replace the whole modality, and every modality it left out)."""
    f = tmp_path / "p.json"
    f.write_text(
        json.dumps(
            {
                "c_a": 4.0,
                "modalities": {
                    "laser": {"recognition": {"confirm": 15, "headings": [0.0]}},
                    "sonar": {"recognition": None},
                    "lidar3d": {"clustering": {"radius": 0.3}},
                },
            }
        )
    )
    got, d = Params.from_file(f), Params()
    assert got.c_a == 4.0 and got.alpha_high == d.alpha_high
    laser, dl = got.modality("laser"), d.modality("laser")
    assert dl.recognition is not None and laser.recognition is not None
    assert laser.recognition == dl.recognition.model_copy(
        update={"confirm": 15, "headings": (0.0,)}
    )
    assert (laser.preprocess, laser.clustering) == (dl.preprocess, dl.clustering)
    assert got.modality("sonar").recognition is None
    assert got.modality("sonar").clustering == d.modality("sonar").clustering
    assert got.modality("laser_right") == d.modality("laser_right")  # not named: as it was
    new = got.modality("lidar3d")  # no defaults of its own: from default_modality
    assert new.clustering.radius == 0.3
    assert new.preprocess == d.default_modality.preprocess
    # a bad value inside a named modality is still one clear error
    f.write_text('{"modalities": {"laser": {"recognition": {"confirm": 0}}}}')
    with pytest.raises(ParamsError, match=r"modalities\.laser\.recognition\.confirm"):
        Params.from_file(f)
    f.write_text('{"modalities": 3}')
    with pytest.raises(ParamsError, match="modalities"):
        Params.from_file(f)
