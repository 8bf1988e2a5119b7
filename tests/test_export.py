import numpy as np
import pytest
import trimesh

from mocap.errors import InputError
from mocap.export import export_mesh_sequence


@pytest.mark.parametrize("fmt", ["ply", "obj"])
def test_mesh_sequence_round_trip(tmp_path, body, fmt):
    pose = body.rest_pose(2)
    pose[1, 0] = 0.5
    verts = body.vertices(pose).numpy()
    paths = export_mesh_sequence(tmp_path, verts, body.faces.numpy(), fmt, frame_index=[3, 4])
    assert [p.name for p in paths] == [f"frame_000003.{fmt}", f"frame_000004.{fmt}"]
    m = trimesh.load(paths[1], process=False)
    assert np.allclose(m.vertices, verts[1], atol=1e-5)
    assert len(m.faces) == len(body.faces)


def test_bad_inputs(tmp_path):
    with pytest.raises(InputError, match="format"):
        export_mesh_sequence(tmp_path, np.zeros((1, 3, 3)), np.array([[0, 1, 2]]), "fbx")
    with pytest.raises(InputError, match="faces"):
        export_mesh_sequence(tmp_path, np.zeros((1, 3, 3)), np.array([[0, 1, 5]]))
