"""RGB-D segmentation splits packed boxes of one height; one estimate per box."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from twin.perception.bop import iter_images, read_models, split_dir
from twin.perception.cli import perceive_app
from twin.perception.estimator import ClassicalEstimator
from twin.perception.evaluate import EvalConfig, evaluate_bop
from twin.perception.rgbd import RgbdEstimator, segment_image
from twin.perception.synthetic import write_packed_set


@pytest.fixture(scope="module")
def packed_set(tmp_path_factory):
    return write_packed_set(tmp_path_factory.mktemp("packed") / "set", 1, seed=7)


def test_packed_boxes_are_found_once_each(packed_set):
    report = evaluate_bop(
        packed_set,
        ClassicalEstimator(bin="auto"),
        color_estimator=RgbdEstimator(),
        config=EvalConfig(),
    )
    assert report["visible"] >= 12
    assert report["recall"] >= 0.75 and report["precision"] >= 0.75
    assert report["add_s_mm_median"] < 3.0


def test_segments_follow_colour_edges_between_coplanar_tops():
    depth = np.full((60, 80), 0.7)
    color = np.zeros((60, 80, 3), np.uint8)
    color[:, :40] = (200, 50, 50)
    color[:, 40:] = (50, 50, 200)  # two touching tops of one height, two colours
    u, v = np.meshgrid(np.arange(80), np.arange(60))
    pts = np.stack([(u - 40) / 570 * depth, (v - 30) / 570 * depth, depth], -1)
    segs, _ = segment_image(pts, np.ones((60, 80), bool), color)
    assert len(segs) == 2 and abs(len(segs[0]) - len(segs[1])) < 200


def test_cli_takes_a_colour_image_aligned_with_the_depth(packed_set, tmp_path):
    image = next(iter_images(split_dir(packed_set)))
    models = read_models(packed_set)
    k = image.K
    intr = f"{k[0, 0]},{k[1, 1]},{k[0, 2]},{k[1, 2]}"
    args = ["--depth", str(image.depth_path), "--depth-scale", str(image.depth_scale_m)]
    args += ["--intrinsics", intr, "--color", str(image.rgb_path), "--json"]
    for m in models.values():
        args += ["--model", f"{m.name}={m.path}:mm"]
    out = CliRunner().invoke(perceive_app, args)
    assert out.exit_code == 0, out.output
    parts = json.loads(out.stdout)["parts"]
    assert len(parts) >= 0.8 * len(image.gt)
    wrong = tmp_path / "small.png"
    from PIL import Image

    Image.fromarray(np.zeros((10, 10, 3), np.uint8)).save(wrong)
    args[args.index("--color") + 1] = str(wrong)
    out = CliRunner().invoke(perceive_app, args)
    assert out.exit_code == 2 and "aligned" in out.output
