"""Tests of surfmnet.workflow.datasets: names cannot traverse paths or collide."""

from __future__ import annotations

from pathlib import Path

import pytest
import trimesh
from conftest import write_off

from surfmnet.workflow.datasets import resolve_dataset

REPO = Path(__file__).resolve().parents[1]





@pytest.mark.parametrize("name", ["../etc", "a/b", ".hidden", "mesh", "cache", "x y", ""])
def test_dataset_names_cannot_traverse_paths_or_collide(tmp_path, name):
    with pytest.raises(ValueError, match="invalid dataset name"):
        resolve_dataset(name, None, tmp_path)


def test_shape_names_are_constrained(tmp_path):
    (tmp_path / "d" / "off").mkdir(parents=True)
    s = trimesh.creation.icosphere(1)
    write_off(tmp_path / "d" / "off" / "bad name.off", s.vertices, s.faces)
    with pytest.raises(ValueError, match="shape names"):
        resolve_dataset("d", None, tmp_path)



def test_models_from_and_remesh_style_and_ordered_pairs(tmp_path):
    from surfmnet.workflow.datasets import resolve_datasets

    folder = tmp_path / "data" / "blobs" / "off"
    folder.mkdir(parents=True)
    for i in range(4):
        trimesh.creation.icosphere(1).export(folder / f"b{i}.off")
    config = {"data_dir": "data", "datasets": {
        "blobs": {"split": {"train": [0, 2], "test": [2, 4]}},
        "blobs_graded": {"path": "data/blobs", "models_from": "blobs", "split": {"test": [2, 4]},
                         "remesh": {"target_vertices": 300, "style": "graded"}}}}
    datasets = resolve_datasets(config, root=tmp_path)
    graded = datasets["blobs_graded"]
    assert graded.models_from == "blobs" and graded.remesh_style == "graded" and graded.remesh_target == 300
    assert graded.ordered_pairs() == [("b2", "b2"), ("b2", "b3"), ("b3", "b2"), ("b3", "b3")]
    assert datasets["blobs"].remesh_style is None and datasets["blobs"].models_from is None
    config["datasets"]["blobs_graded"]["models_from"] = "nowhere"
    with pytest.raises(ValueError, match="models_from 'nowhere'"):
        resolve_datasets(config, root=tmp_path)
    config["datasets"]["blobs_graded"]["models_from"] = "blobs"
    for key in ("preset", "diffusion_preset"):  # ignored on a models_from dataset: refused, not dropped
        with pytest.raises(ValueError, match=f"'blobs_graded': {key} 'cpu' would not be used"):
            resolve_datasets({**config, "datasets": {**config["datasets"], "blobs_graded": {
                **config["datasets"]["blobs_graded"], key: "cpu"}}}, root=tmp_path)


def test_validation_split_is_held_out_from_selection_and_joins_the_final_sub_training(tmp_path):
    entry = {"generator": {"n_shapes": 10}, "ground_truth": "vts",
             "split": {"train": [0, 5], "val": [5, 7], "test": [7, 10]}}
    ds = resolve_dataset("syn", entry, tmp_path)
    assert ds.val == ["shape_005", "shape_006"] and ds.val_pairs() == [("shape_005", "shape_006")]
    assert ds.shapes_for("sub") == [f"shape_{i:03d}" for i in range(7)]  # train + val, in name order
    assert ds.train == [f"shape_{i:03d}" for i in range(5)]  # what the studies train on
    assert not set(ds.val) & set(ds.test)
    assert resolve_dataset("syn", {**entry, "split": {"train": [0, 7], "test": [7, 10]}}, tmp_path).val == []


@pytest.mark.parametrize("split", [{"train": [0, 6], "val": [5, 7], "test": [7, 10]},
                                   {"train": [0, 5], "val": [5, 8], "test": [7, 10]},
                                   {"train": [0, 8], "test": [7, 10]}])
def test_overlapping_split_ranges_are_an_error_naming_both(tmp_path, split):
    with pytest.raises(ValueError, match="overlap"):
        resolve_dataset("syn", {"generator": {"n_shapes": 10}, "split": split}, tmp_path)


def test_a_dataset_over_another_folder_with_the_same_preprocessing_reads_its_files(tmp_path):
    from surfmnet.workflow.datasets import preprocessing_homes, resolve_datasets

    for name in ("blobs", "other"):
        folder = tmp_path / "data" / name / "off"
        folder.mkdir(parents=True)
        for i in range(3):
            trimesh.creation.icosphere(1).export(folder / f"b{i}.off")
    (tmp_path / "link").symlink_to(tmp_path / "data" / "blobs")
    preprocess = {"k_eig": 40, "geodesics": {"method": "hybrid", "radius": 0.1}}
    config = {"data_dir": "data", "preprocess": preprocess, "datasets": {
        "blobs": {"ground_truth": "identity", "split": {"train": [0, 2], "test": [2, 3]}},
        "cross": {"path": "link", "ground_truth": "identity", "models_from": "blobs", "split": {"test": [2, 3]}},
        "other": {"ground_truth": "identity", "models_from": "blobs"},                  # another folder
        "finer": {"path": "data/blobs", "ground_truth": "identity", "models_from": "blobs",
                  "preprocess": {"geodesics": {"radius": 0.2}}},
        "remeshed": {"path": "data/blobs", "ground_truth": "identity", "models_from": "blobs",
                     "remesh": {"target_vertices": 300}},
        "no_truth": {"path": "data/blobs", "ground_truth": "none", "models_from": "blobs"}}}
    homes = preprocessing_homes(resolve_datasets(config, root=tmp_path))
    assert homes == {"blobs": "blobs", "cross": "blobs", "other": "other", "finer": "finer",
                     "remeshed": "remeshed", "no_truth": "no_truth"}


def test_decimated_copies_keep_the_splits_drop_the_truth_and_share_files_with_a_registered_twin(tmp_path):
    from surfmnet.workflow.datasets import (
        decimated_copy_name,
        preprocessing_homes,
        resolve_datasets,
        with_decimated_copies,
    )

    folder = tmp_path / "data" / "blobs" / "off"
    folder.mkdir(parents=True)
    for i in range(4):
        trimesh.creation.icosphere(2).export(folder / f"b{i}.off")
    split = {"train": [0, 2], "val": [2, 3], "test": [3, 4]}
    config = {"data_dir": "data", "preprocess": {"k_eig": 40}, "datasets": {
        "blobs": {"ground_truth": "identity", "split": split},
        "blobs_elsewhere": {"path": "data/blobs", "ground_truth": "identity", "models_from": "blobs",
                            "split": {"test": [3, 4]}},
        "blobs_300": {"path": "data/blobs", "ground_truth": "none", "split": split,
                      "remesh": {"target_vertices": 300, "style": "decimated"}}}}
    plain = resolve_datasets(config, root=tmp_path)
    assert with_decimated_copies(plain, []) == plain
    datasets = with_decimated_copies(plain, [300, 150])
    copy = datasets[decimated_copy_name("blobs", 300)]
    assert copy.name == "blobs.decimated300" and copy.shapes == plain["blobs"].shapes
    assert (copy.train, copy.val, copy.test) == (plain["blobs"].train, plain["blobs"].val, plain["blobs"].test)
    assert copy.ground_truth == "none" and (copy.remesh_target, copy.remesh_style) == (300, "decimated")
    assert "blobs.decimated150" in datasets
    assert decimated_copy_name("blobs_elsewhere", 300) not in datasets  # it trains nothing
    # the copy is the registered 300-vertex dataset's preprocessing: its files are read, not made again
    homes = preprocessing_homes(datasets)
    assert homes["blobs.decimated300"] == "blobs_300" and homes["blobs.decimated150"] == "blobs.decimated150"
    with pytest.raises(ValueError, match="blobs.decimated300"):
        with_decimated_copies({**plain, "blobs.decimated300": plain["blobs"]}, [300])
