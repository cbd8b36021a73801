import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import trimesh

from tests.polling import scaled

AVSTUDIO = shutil.which("avstudio") or str(Path(sys.executable).parent / "avstudio")


def avstudio(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([AVSTUDIO, *args], capture_output=True, text=True, timeout=scaled(300))


def test_twin_demo_prints_its_figures_as_json():
    out = avstudio("twin", "demo", "--episodes", "4", "--json")
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    assert result["episodes"] == 4
    assert 0.0 <= result["success_rate"] <= 1.0
    assert result["mean_length"] > 0 and result["grasp_duration_s"] > 0


def test_twin_demo_table_for_people():
    out = avstudio("twin", "demo", "--episodes", "2")
    assert out.returncode == 0
    assert "success rate" in out.stdout and "grasp duration" in out.stdout


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--parts", "gear:3"], "unknown part 'gear'"),
        (["--part-file", "bolt=/nonexistent/bolt.stl"], "part file not found"),
        (["--action-mode", "teleport"], "action_mode"),
    ],
)
def test_bad_input_gives_an_error_line_not_a_traceback(args, message):
    out = avstudio("twin", "demo", "--episodes", "1", *args)
    assert out.returncode == 2
    lines = [line for line in out.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], lines
    assert message not in out.stdout  # errors go to stderr


def test_user_part_file_runs_in_the_twin(tmp_path):
    path = tmp_path / "pin.stl"
    trimesh.creation.cylinder(radius=8, height=120).export(path)
    out = avstudio("twin", "check-part", str(path), "--unit", "mm", "--json")
    assert out.returncode == 0, out.stdout
    assert json.loads(out.stdout)["pieces"] == 1
    demo = avstudio(
        "twin",
        "demo",
        "--episodes",
        "2",
        "--json",
        "--parts",
        "shifting_rod:4",
        "--part-file",
        f"pin={path}:mm*3",
    )
    assert demo.returncode == 0, demo.stdout
