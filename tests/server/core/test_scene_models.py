"""Upload `model` fields: built-in parts or files inside <data-dir>/models, nothing else."""

from __future__ import annotations

import os
import re

import pytest
import trimesh

from server.core.errors import Invalid
from server.core.scenes import MAX_MODELS, load_models, model_labels, parse_models
from twin.perception import PerceptionError


@pytest.fixture
def models_dir(tmp_path):
    root = tmp_path / "data" / "models"
    (root / "parts").mkdir(parents=True)
    trimesh.creation.box((0.04, 0.02, 0.01)).export(root / "parts" / "block.stl")
    (root / "broken.stl").write_bytes(b"solid nothing here\n")
    return root


def test_built_in_names_and_files_in_the_models_folder_resolve(models_dir):
    parsed = parse_models(
        ["shifting_rod=builtin", "rod=shifting_rod", "block=parts/block.stl"], models_dir
    )
    assert parsed["shifting_rod"] is None and parsed["rod"] == "shifting_rod"
    assert parsed["block"] == (models_dir / "parts" / "block.stl").resolve()
    loaded = load_models(parsed, models_dir)
    assert loaded["block"].name == "block" and loaded["rod"].name == "rod"
    labels = model_labels(loaded, models_dir)
    assert labels == {
        "shifting_rod": "builtin",
        "rod": "builtin",
        "block": "models/parts/block.stl",
    }


def test_paths_outside_the_models_folder_get_the_answer_a_missing_file_gets(models_dir, tmp_path):
    outside = tmp_path / "secret.stl"
    trimesh.creation.box((0.04, 0.02, 0.01)).export(outside)
    os.symlink(outside, models_dir / "link.stl")
    sources = [
        "/etc/hostname.stl",
        "/nonexistent.stl",
        str(outside),
        "../secret.stl",
        "../../secret.stl",
        "parts/../../../secret.stl",
        "link.stl",
        "missing.stl",
        "parts/block.txt",
        "C:\\secret.stl",
    ]
    answers = set()
    for source in sources:
        with pytest.raises(Invalid) as err:
            parse_models([f"x={source}"], models_dir)
        detail = str(err.value)
        assert "<data-dir>/models/" in detail and str(models_dir) not in detail
        answers.add(re.sub(r"'[^']*'", "'…'", detail))
    assert len(answers) == 1, answers


def test_a_missing_models_folder_is_the_same_answer(tmp_path):
    with pytest.raises(Invalid, match="neither a built-in part"):
        parse_models(["x=block.stl"], tmp_path / "nowhere")


@pytest.mark.parametrize(
    "item, match",
    [
        ("nonsense", "must be NAME=builtin"),
        ("=shifting_rod", "must be NAME=builtin"),
        ("a/b=shifting_rod", "must be NAME=builtin"),
        ("x" * 65 + "=shifting_rod", "must be NAME=builtin"),
        ("gear=builtin", "no built-in part is called 'gear'"),
    ],
)
def test_malformed_model_fields_are_refused(models_dir, item, match):
    with pytest.raises(Invalid, match=match):
        parse_models([item], models_dir)


def test_at_most_max_models_fields(models_dir):
    with pytest.raises(Invalid, match=f"at most {MAX_MODELS}"):
        parse_models([f"m{i}=shifting_rod" for i in range(MAX_MODELS + 1)], models_dir)


def test_an_unreadable_model_file_is_named_relative_to_the_models_folder(models_dir):
    parsed = parse_models(["bad=broken.stl"], models_dir)
    with pytest.raises(PerceptionError) as err:
        load_models(parsed, models_dir)
    assert "models/broken.stl" in str(err.value) and str(models_dir) not in str(err.value)
