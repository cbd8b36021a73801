"""BOP-format sets: the twin writes them, `avstudio perceive eval --bop` scores them."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

import twin
from twin.perception import PerceptionError
from twin.perception.bop import iter_images, read_models, split_dir
from twin.perception.cli import perceive_app
from twin.perception.estimator import ClassicalEstimator
from twin.perception.evaluate import EvalConfig, evaluate_bop, render_depth, visib_fract
from twin.perception.io import Intrinsics, load_depth
from twin.perception.metrics import mssd
from twin.perception.models import get_model
from twin.perception.synthetic import write_twin_set


@pytest.fixture(scope="module")
def bop_set(tmp_path_factory):
    env = twin.BinPickingEnv(fill_cache_dir=None, pool_size=2, parts="shifting_rod:3,flange_disc:2")
    return write_twin_set(tmp_path_factory.mktemp("bop") / "twinset", [env], 2)


def test_the_twin_writes_a_readable_bop_set(bop_set):
    models = read_models(bop_set)
    assert {m.name for m in models.values()} == {"shifting_rod", "flange_disc"}
    disc = next(m for m in models.values() if m.name == "flange_disc")
    assert len(disc.symmetries) > 30  # continuous about its axis, sampled
    images = list(iter_images(split_dir(bop_set)))
    assert [i.scene_id for i in images] == [0, 1]
    image = images[0]
    assert image.gt and image.depth_scale_m == pytest.approx(0.0001)
    info = json.loads((bop_set / "test" / "000000" / "scene_gt_info.json").read_text())["0"]
    # visibility from the depth image agrees with the twin's own count of pixels
    intr = Intrinsics(image.K[0, 0], image.K[1, 1], image.K[0, 2], image.K[1, 2])
    depth, _ = load_depth(image.depth_path, depth_scale=image.depth_scale_m, intrinsics=intr)
    for inst, truth in zip(image.gt, info, strict=True):
        model = get_model(models[inst.obj_id].path, models[inst.obj_id].name, units="mm")
        v = visib_fract(render_depth(model, inst.pose, image.K, depth.shape), depth, 0.015)
        assert v == pytest.approx(truth["visib_fract"], abs=0.25)


def test_eval_scores_the_twin_set(bop_set):
    report = evaluate_bop(bop_set, ClassicalEstimator(), config=EvalConfig(min_visib=0.5))
    assert report["scenes"] == 2 and report["images"] == 2 and report["visible"] >= 4
    assert report["recall"] >= 0.6 and report["precision"] >= 0.6
    assert report["rotation_strict_recall"] <= report["recall"]
    assert report["add_s_mm_median"] < 3.0 and report["time_s"]["max"] > 0
    assert set(report["per_class"]) <= {"shifting_rod", "flange_disc"}


def test_cli_eval_prints_json_and_refuses_a_folder_without_scenes(bop_set, tmp_path):
    runner = CliRunner()
    out = runner.invoke(perceive_app, ["eval", "--bop", str(bop_set), "--limit", "1", "--json"])
    assert out.exit_code == 0, out.output
    report = json.loads(out.stdout)
    assert report["images"] == 1 and 0.0 <= report["recall"] <= 1.0
    out = runner.invoke(perceive_app, ["eval", "--bop", str(tmp_path)])
    assert out.exit_code == 2 and "holds no BOP scenes" in out.output


def test_mssd_catches_a_quarter_turn_that_add_s_lets_pass(tmp_path):
    import trimesh

    from twin.perception.linalg import rot_about
    from twin.perception.metrics import add_s

    path = tmp_path / "box.ply"
    trimesh.creation.box(extents=(100, 40, 42)).export(path)  # nearly square cross-section
    model = get_model(path, "box", units="mm")
    turned = np.eye(4)
    turned[:3, :3] = rot_about([1.0, 0.0, 0.0], np.pi / 2)
    assert add_s(model, turned, np.eye(4)) < 0.1 * model.diameter
    assert mssd(model, turned, np.eye(4)) > 0.1 * model.diameter
    half = np.eye(4)
    half[:3, :3] = rot_about([1.0, 0.0, 0.0], np.pi)
    assert mssd(model, half, np.eye(4)) < 0.002  # a real symmetry (centre from samples)


def test_bad_bop_input_is_refused(tmp_path):
    with pytest.raises(PerceptionError, match="not found"):
        split_dir(tmp_path / "none")
    scene = tmp_path / "test" / "000000"
    scene.mkdir(parents=True)
    (scene / "scene_camera.json").write_text("{")
    with pytest.raises(PerceptionError, match="not valid JSON"):
        list(iter_images(split_dir(tmp_path)))
    with pytest.raises(PerceptionError, match="no models folder"):
        read_models(tmp_path / "test")
