"""``dtem params``: the printed defaults are a valid --params file; bad files get one line."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from dtem.cli import main
from dtem.core import Params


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
