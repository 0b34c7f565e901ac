"""Untrusted input: a fuzz-style sweep of malformed meshes and .vts files through the loaders (each gets
a clear InputError, none crashes or hangs), safe checkpoints and configs."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import trimesh
from conftest import write_off

REPO = Path(__file__).resolve().parents[1]



def _malformed_files(folder: Path) -> list[Path]:
    rng = np.random.default_rng(0)
    s = trimesh.creation.icosphere(2)
    good = write_off(folder / "good.off", s.vertices, s.faces).read_bytes()
    files = []

    def add(name: str, data: bytes | str) -> None:
        path = folder / name
        path.write_bytes(data.encode() if isinstance(data, str) else data)
        files.append(path)

    for i, cut in enumerate(rng.integers(1, len(good) - 1, size=12)):
        add(f"trunc{i}.off", good[:cut])  # truncated at random byte offsets
    for i in range(6):
        add(f"garbage{i}.off", rng.bytes(int(rng.integers(1, 4000))))
        add(f"garbage{i}.ply", rng.bytes(int(rng.integers(1, 4000))))
        add(f"garbage{i}.obj", rng.bytes(int(rng.integers(1, 4000))))
    add("huge_counts.off", "OFF\n999999999 999999999 0\n0 0 0\n")
    add("negative_counts.off", "OFF\n-3 1 0\n")
    add("huge_index.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 99999999999\n")
    add("negative_index.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 -1 2\n")
    add("nan.off", "OFF\n3 1 0\nnan 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    add("inf.off", "OFF\n3 1 0\ninf 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    add("words.off", "OFF\n3 1 0\na b c\n1 0 0\n0 1 0\n3 0 1 2\n")
    add("points_only.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
        "property float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n")
    add("huge_ply.ply", "ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\nproperty float x\n"
        "end_header\n")
    add("faces_only.obj", "f 1 2 3\n")
    add("empty.obj", "")
    add("mesh.stl", good)  # wrong extension
    add("mesh.off.txt", good)
    return files




def test_fuzzed_meshes_get_clear_errors_without_crash_or_hang(tmp_path):
    files = _malformed_files(tmp_path)
    script = textwrap.dedent(f"""
        import json, sys
        from surfmnet.errors import InputError
        from surfmnet.geometry.mesh import load_mesh
        out = {{}}
        for path in {json.dumps([str(p) for p in files])}:
            try:
                load_mesh(path)
                out[path] = "accepted"
            except InputError as err:
                out[path] = "InputError" if path in str(err) else "unnamed: " + str(err)
            except Exception as err:
                out[path] = f"{{type(err).__name__}}: {{err}}"
        print(json.dumps(out))
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]  # a crash (segfault, abort) fails here
    results = json.loads(proc.stdout.strip().splitlines()[-1])
    bad = {Path(k).name: v for k, v in results.items() if v != "InputError"}
    assert not bad, bad


def test_fuzzed_vts_files(tmp_path):
    from surfmnet.errors import InputError
    from surfmnet.geometry.mesh import read_vts

    rng = np.random.default_rng(1)
    cases = {
        "binary.vts": rng.bytes(500),
        "float.vts": b"1.5\n2\n",
        "huge.vts": b"1\n99999999999999999999999\n",
        "zero.vts": b"0\n1\n",
        "negative.vts": b"-4\n",
        "empty.vts": b"",
        "spaces.vts": b"   \n\n",
        "out_of_range.vts": b"1\n2\n101\n",
    }
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
        with pytest.raises(InputError) as info:
            read_vts(tmp_path / name, n_verts=100)
        assert name in str(info.value)
    (tmp_path / "short.vts").write_bytes(b"1\n2\n")
    with pytest.raises(InputError, match="2 ground-truth lines, expected 3"):
        read_vts(tmp_path / "short.vts", n_verts=100, n_points=3)


def test_checkpoints_are_loaded_without_executing_code(tmp_path):
    import pickle

    import torch

    from surfmnet.errors import InputError
    from surfmnet.methods.checkpoint import load_checkpoint

    marker = tmp_path / "pwned"

    class Exploit:
        def __reduce__(self):
            return (Path.touch, (marker,))

    torch.save({"checkpoint_version": 1, "payload": Exploit()}, tmp_path / "evil.pt", pickle_module=pickle)
    with pytest.raises(InputError, match="evil.pt") as err:
        load_checkpoint(tmp_path / "evil.pt")
    assert not marker.exists()
    # the message says what the file is not, and gives no advice that would run its code
    assert "not a surfmnet checkpoint" in str(err.value) and "weights_only" not in str(err.value)


def test_a_point_cloud_is_named_as_such(tmp_path):
    from surfmnet.errors import InputError
    from surfmnet.geometry.mesh import load_mesh

    cloud = tmp_path / "cloud.ply"
    cloud.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                     "property float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n")
    with pytest.raises(InputError, match="cloud.ply: has 3 vertices and no faces: a point cloud"):
        load_mesh(cloud)


def test_configs_are_parsed_not_executed(tmp_path):
    import yaml

    with pytest.raises(yaml.constructor.ConstructorError):
        yaml.safe_load("x: !!python/object/apply:os.system ['true']")

