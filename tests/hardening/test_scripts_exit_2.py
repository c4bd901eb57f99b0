"""The scripts under benchmarks/ end bad input as the CLI does: ``Error: ...`` naming the file, exit
status 2, no traceback (``vdrive_eval.errors.run_main``)."""

import subprocess
import sys
from pathlib import Path

import pytest

from vdrive_eval.errors import InputError, run_main

REPO = Path(__file__).resolve().parents[2]


def test_run_main_maps_input_error_to_2(capsys):
    def bad(argv):
        raise InputError("x.json: record 'a': field 'b': bad")

    assert run_main(bad, []) == 2
    assert capsys.readouterr().err == "Error: x.json: record 'a': field 'b': bad\n"
    assert run_main(lambda argv: None, []) == 0
    assert run_main(lambda argv: 3, []) == 3
    with pytest.raises(ValueError):  # a bug is not bad input: it keeps its traceback
        run_main(lambda argv: int("x"), [])


@pytest.mark.parametrize("script", ["model_vs_baselines.py", "camera_probe.py", "speed_from_pixels.py"])
def test_a_missing_camera_world_is_exit_2(script, tmp_path):
    missing = tmp_path / "no_such_world"
    args = [sys.executable, str(REPO / "benchmarks" / script), "--data", str(missing)]
    if script != "speed_from_pixels.py":
        args += ["--work", str(tmp_path / "work")]
    res = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr
    assert res.stderr.startswith("Error: ") and str(missing) in res.stderr
