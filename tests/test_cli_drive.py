"""`highway-loop drive`: a lap with its statistics, and clear errors for bad arguments."""

import subprocess
import sys

import pytest

from training.cli import main


def test_drive_one_lap_prints_the_measured_statistics(capsys):
    assert main(["drive", "--agent", "idm", "--traffic", "light", "--seed", "0"]) == 0
    out = capsys.readouterr().out
    rows = dict(line.split("  ", 1) for line in out.strip().splitlines())
    rows = {k.strip(): v.strip() for k, v in rows.items()}
    assert rows["laps completed"] == "1 of 1"
    assert rows["incidents (all kinds)"] == "0" and rows["collisions"] == "0"
    speed = float(rows["mean speed"].split()[0])
    assert 40.0 < speed < 50.0


@pytest.mark.parametrize("args, message", [
    (["drive", "--traffic", "hevy"], "unknown preset 'hevy'"),
    (["drive", "--agent", "teleport"], "invalid choice: 'teleport'"),
    (["drive", "--laps", "0"], "must be >= 1"),
    (["drive", "--seed", "x"], "expected a whole number"),
    (["drive", "--video", "lap.avi"], "must end in .gif or .mp4"),
    (["drive", "--map", "/no/such/file.csv"], "does not exist"),
])
def test_bad_arguments_exit_non_zero_with_a_message(args, message):
    proc = subprocess.run([sys.executable, "-m", "training.cli", *args], capture_output=True, text=True)
    assert proc.returncode == 2
    assert message in proc.stderr
    assert "Traceback" not in proc.stderr
