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

