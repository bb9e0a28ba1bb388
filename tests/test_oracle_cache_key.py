"""The oracle cache key depends on the mesh's content, not on how the file was written."""
import json

import meshio
import numpy as np

from scripts import harness as H


def _problem(tmp_path, name, mesh, **write):
    d = tmp_path / name
    d.mkdir()
    meshio.write(d / "mesh.vtu", mesh, **write)
    physics = {"element_sets": [{"name": "body", "material": "m", "formulation": "hex8_ui"}], "node_sets": {},
               "boundary_conditions": [], "loaded_sets": []}
    (d / "mesh.json").write_text(json.dumps(physics))
    return d


def test_key_is_the_same_for_ascii_and_compressed_binary_and_changes_with_a_node(tmp_path):
    pts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)
    mesh = meshio.Mesh(pts, [("hexahedron", np.arange(8)[None, :])], cell_data={"tag": [np.array([1])]})
    ascii_key = H.oracle_key(_problem(tmp_path, "a", mesh, binary=False))
    zlib_key = H.oracle_key(_problem(tmp_path, "b", mesh, binary=True, compression="zlib"))
    assert ascii_key == zlib_key
    assert (tmp_path / "a" / "mesh.vtu").read_bytes() != (tmp_path / "b" / "mesh.vtu").read_bytes()
    moved = meshio.Mesh(pts + np.eye(8, 3) * 1e-9, mesh.cells, cell_data=mesh.cell_data)
    assert H.oracle_key(_problem(tmp_path, "c", moved, binary=False)) != ascii_key
    retagged = meshio.Mesh(pts, mesh.cells, cell_data={"tag": [np.array([2])]})
    assert H.oracle_key(_problem(tmp_path, "d", retagged, binary=False)) != ascii_key
