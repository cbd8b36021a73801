"""`avstudio perceive --studio URL` against a real `avstudio serve`: the same parts as the local
CLI, the same table, errors as one line with the house exit codes, and no estimator imports
(open3d, MuJoCo, torch) in the CLI process."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
import trimesh

from demos_store.bus import free_endpoint
from tests.closed_loop_support import REPO, TOKEN, StudioProcess, _env, free_port
from tests.polling import scaled
from twin.perception.bop import iter_images, read_models, split_dir
from twin.perception.synthetic import write_packed_set


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """(studio, scan args, model names, visible boxes): a studio with the set's box meshes in
    its models folder, and the depth + colour PNGs of one frame of packed boxes."""
    root = tmp_path_factory.mktemp("studio_cli")
    bop = write_packed_set(root / "set", 1, seed=5)
    image = next(iter_images(split_dir(bop)))
    studio = StudioProcess(root / "studio", free_endpoint())
    models_dir = studio.data_dir / "models"
    models_dir.mkdir(exist_ok=True)
    local_models, names = [], []
    for m in read_models(bop).values():
        trimesh.load(m.path, force="mesh").export(models_dir / f"{m.name}.ply")
        local_models.append(f"{m.name}={models_dir / m.name}.ply:mm")
        names.append(m.name)
    k = image.K
    scan = [
        "--depth", str(image.depth_path), "--color", str(image.rgb_path),
        "--depth-scale", str(image.depth_scale_m),
        "--intrinsics", f"{k[0, 0]},{k[1, 1]},{k[0, 2]},{k[1, 2]}",
    ]  # fmt: skip
    try:
        yield studio, scan, names, local_models, len(image.gt)
    finally:
        studio.stop()


def _cli(*args: str, importtime: bool = False) -> subprocess.CompletedProcess:
    flags = ["-X", "importtime"] if importtime else []
    return subprocess.run(
        [sys.executable, *flags, "-m", "server.cli", "perceive", *args],
        cwd=REPO, env=_env(), capture_output=True, text=True, timeout=scaled(600),
    )  # fmt: skip


def _remote_models(names: list[str]) -> list[str]:
    return [a for n in names for a in ("--model", f"{n}={n}.ply:mm")]


def test_studio_mode_prints_what_the_local_cli_prints(served, tmp_path):
    studio, scan, names, local_models, n_boxes = served
    remote = _cli(
        *scan, *_remote_models(names), "--studio", studio.url, "--token", TOKEN, "--json",
        importtime=True,
    )  # fmt: skip
    assert remote.returncode == 0, remote.stderr[-2000:]
    imported = {line.split("|")[-1].strip() for line in remote.stderr.splitlines()}
    assert not {"open3d", "mujoco", "torch", "trimesh", "scipy"} & imported  # stdlib HTTP only
    local = _cli(*scan, *[a for m in local_models for a in ("--model", m)], "--json")
    assert local.returncode == 0, local.stderr[-2000:]
    got, want = json.loads(remote.stdout), json.loads(local.stdout)
    assert set(got) == set(want) == {"n_points", "timings_s", "parts"}
    assert got["n_points"] == want["n_points"]
    assert got["parts"] == want["parts"]  # the same estimator, the same parts, to the digit
    assert len(got["parts"]) >= 0.8 * n_boxes

    # the table, with the token from <data-dir>/token (what avstudio serve writes)
    (tmp_path / "token").write_text(TOKEN + "\n")
    table = _cli(*scan, *_remote_models(names), "--studio", studio.url, "--data-dir", str(tmp_path))
    assert table.returncode == 0, table.stderr[-2000:]
    assert f"{len(got['parts'])} parts (" in table.stdout
    assert any(n in table.stdout for n in names)


def test_studio_mode_fails_in_one_line_with_the_house_exit_codes(served, tmp_path):
    studio, scan, names, _, _ = served
    models = _remote_models(names)
    wrong = _cli(*scan, *models, "--studio", studio.url, "--token", "nope")
    assert wrong.returncode == 2 and "wrong token" in wrong.stderr
    scale = scan[scan.index("--depth-scale") + 1]
    bad = [a if a != scale else "0.001" for a in scan]
    refused = _cli(*bad, *models, "--studio", studio.url, "--token", TOKEN)
    assert refused.returncode == 2 and "depth scale" in refused.stderr
    assert refused.stderr.count("\n") == 1 and refused.stderr.startswith("error: ")
    no_token = _cli(*scan, "--studio", studio.url, "--data-dir", str(tmp_path / "none"))
    assert no_token.returncode == 2 and "token" in no_token.stderr
    nobody = _cli(*scan, "--studio", f"http://127.0.0.1:{free_port()}", "--token", TOKEN)
    assert nobody.returncode == 1 and "no studio answered" in nobody.stderr
    assert studio.get("/api/scenes") == []  # perceive stores nothing
