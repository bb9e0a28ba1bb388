"""Mesh files written by the tools our users have, generated here (no binary fixtures): gmsh's own
MSH 4.1 (ASCII and binary), meshio's VTU (zlib binary, its default; ASCII; LZMA) and MSH (2.2 and
4.1, ASCII and binary) and VTK's vtkXMLUnstructuredGridWriter with its defaults (appended,
zlib). Each is loaded by `tled check` and exported again by `tled mesh`; the export must have the
reference's nodes, the cells of each tagged volume in order, and the node set, where the reference
is gmsh's mesh as meshio reads it. The solver's own results (binary, zlib, ASCII) read in meshio
and VTK to the same arrays. The VTK tests skip, saying why, only where python3-vtk9 is not installed
(scripts/setup.sh installs it, and scripts/test.sh refuses to run without it).
"""
import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from scripts import harness as H

gmsh = pytest.importorskip("gmsh", reason="gmsh's Python module (Debian python3-gmsh) is not installed")
meshio = pytest.importorskip("meshio", reason="meshio (Debian python3-meshio) is not installed")


def import_vtk():
    return pytest.importorskip("vtk", reason="VTK's Python module (Debian python3-vtk9) is not installed")


@pytest.fixture(scope="module")
def ref(tmp_path_factory):
    """A 0.1 × 0.1 × 0.2 box of two tetrahedral volumes (physical 1 "soft", 2 "stiff"), its bottom
    face the physical surface "fixed", written by gmsh as MSH 4.1 ASCII and binary."""
    d = tmp_path_factory.mktemp("interop")
    gmsh.initialize(["-v", "0"])
    try:
        gmsh.model.add("box")
        gmsh.model.occ.addBox(0, 0, 0, 0.1, 0.1, 0.1)
        gmsh.model.occ.addBox(0, 0, 0.1, 0.1, 0.1, 0.1)
        gmsh.model.occ.fragment([(3, 1)], [(3, 2)])
        gmsh.model.occ.synchronize()
        gmsh.option.setNumber("Mesh.MeshSizeMax", 0.05)
        gmsh.model.addPhysicalGroup(3, [1], 1)
        gmsh.model.setPhysicalName(3, 1, "soft")  # no name= in Debian's gmsh 4.8
        gmsh.model.addPhysicalGroup(3, [2], 2)
        gmsh.model.setPhysicalName(3, 2, "stiff")  # no name= in Debian's gmsh 4.8
        bottom = [t for (dim, t) in gmsh.model.getEntities(2)
                  if abs(gmsh.model.occ.getCenterOfMass(2, t)[2]) < 1e-12]
        gmsh.model.addPhysicalGroup(2, bottom, 3)
        gmsh.model.setPhysicalName(2, 3, "fixed")  # no name= in Debian's gmsh 4.8
        gmsh.model.mesh.generate(3)
        gmsh.option.setNumber("Mesh.MshFileVersion", 4.1)
        gmsh.write(str(d / "gmsh41.msh"))
        gmsh.option.setNumber("Mesh.Binary", 1)
        gmsh.write(str(d / "gmsh41_bin.msh"))
    finally:
        gmsh.finalize()
    m = meshio.read(d / "gmsh41.msh")
    tags = np.concatenate([t for (b, t) in zip(m.cells, m.cell_data["gmsh:physical"]) if b.type == "tetra"])
    tets = np.concatenate([b.data for b in m.cells if b.type == "tetra"])
    fixed_tag = m.field_data["fixed"][0]
    tri = [b.data[t == fixed_tag] for (b, t) in zip(m.cells, m.cell_data["gmsh:physical"]) if b.type == "triangle"]
    fixed = np.unique(np.concatenate(tri))
    return {"dir": d, "mesh": m, "points": m.points, "tets": tets, "tags": tags, "fixed": fixed}


def write_variants(ref):
    """Every file of the docstring, from the reference mesh; name -> path."""
    d, m = ref["dir"], ref["mesh"]
    out = {"gmsh41": d / "gmsh41.msh", "gmsh41_bin": d / "gmsh41_bin.msh"}
    # meshio's MSH 2.2 binary is left out: the 2.2 reader (kept, mshio reads only 4.1) is ASCII-only.
    for name, fmt, binary in [("meshio22", "gmsh22", False),
                              ("meshio41", "gmsh", False), ("meshio41_bin", "gmsh", True)]:
        p = d / f"{name}.msh"
        meshio.write(p, m, file_format=fmt, binary=binary)
        out[name] = p
    v = vtk_input(ref)
    for name, kw in [("meshio_zlib", {}), ("meshio_ascii", {"binary": False}),
                     ("meshio_lzma", {"compression": "lzma"})]:
        p = d / f"{name}.vtu"
        meshio.write(p, v, **kw)
        out[name] = p
    return out


def vtk_input(ref):
    """The reference as written to VTU (cell tags, the node set as `set_fixed`)."""
    m = ref["mesh"]
    set_fixed = np.zeros(len(m.points), dtype=np.uint8)
    set_fixed[ref["fixed"]] = 1
    return meshio.Mesh(m.points, m.cells, cell_data={"gmsh:physical": m.cell_data["gmsh:physical"]},
                       point_data={"set_fixed": set_fixed})


def vtk_write(m, path):
    """`m` through vtkXMLUnstructuredGridWriter with its defaults (appended base64, zlib)."""
    vtk = import_vtk()
    from vtk.util import numpy_support as ns

    g = vtk.vtkUnstructuredGrid()
    pts = vtk.vtkPoints()
    pts.SetData(ns.numpy_to_vtk(np.ascontiguousarray(m.points, dtype=float), deep=True))
    g.SetPoints(pts)
    tags = []
    for b, t in zip(m.cells, m.cell_data["gmsh:physical"]):
        kind = {"tetra": vtk.VTK_TETRA, "triangle": vtk.VTK_TRIANGLE, "line": vtk.VTK_LINE,
                "vertex": vtk.VTK_VERTEX}[b.type]
        for c, tag in zip(b.data, t):
            g.InsertNextCell(kind, len(c), [int(i) for i in c])
            tags.append(tag)
    a = ns.numpy_to_vtk(np.asarray(tags, dtype=np.int32), deep=True)
    a.SetName("gmsh:physical")
    g.GetCellData().AddArray(a)
    s = ns.numpy_to_vtk(m.point_data["set_fixed"], deep=True)
    s.SetName("set_fixed")
    g.GetPointData().AddArray(s)
    w = vtk.vtkXMLUnstructuredGridWriter()
    w.SetFileName(str(path))
    w.SetInputData(g)
    assert w.Write() == 1
    return path


CASE = """
[mesh]
type = "file"
path = "{mesh}"

[materials.tissue]
model = "neo_hookean"
youngs_modulus = 3000.0
poisson_ratio = 0.45
density = 1000.0

[[element_sets]]
name = "soft"
material = "tissue"
formulation = "tet4"
cells = {{ tags = [1] }}

[[element_sets]]
name = "stiff"
material = "tissue"
formulation = "tet4"
cells = {{ tags = [2] }}

[node_sets.fixed]
mesh_set = "fixed"

[boundary.fix]
type = "fixed"
set = "fixed"

[solver]
type = "tled"
end_time = 0.1
"""


def check_loads_to_the_reference(ref, tmp_path, files):
    """Each file through `tled check` and `tled mesh`: the export has the reference's mesh."""
    for name, path in files.items():
        case = tmp_path / f"{name}.toml"
        case.write_text(CASE.format(mesh=path))
        p = H.tled_cmd("check", str(case))
        assert p.returncode == 0, f"{name}: {p.stderr}"
        out = tmp_path / f"{name}_out.vtu"
        p = H.tled_cmd("mesh", str(case), "--out", str(out))
        assert p.returncode == 0, f"{name}: {p.stderr}"
        m = meshio.read(out)
        np.testing.assert_allclose(m.points, ref["points"], rtol=1e-10, atol=1e-14, err_msg=name)
        tets = np.concatenate([b.data for b in m.cells if b.type == "tetra"])
        block = np.concatenate([t for (b, t) in zip(m.cells, m.cell_data["block"]) if b.type == "tetra"])
        want = np.concatenate([ref["tets"][ref["tags"] == 1], ref["tets"][ref["tags"] == 2]])
        np.testing.assert_array_equal(tets, want, err_msg=name)
        np.testing.assert_array_equal(block, np.repeat([0, 1], [(ref["tags"] == 1).sum(), (ref["tags"] == 2).sum()]))
        np.testing.assert_array_equal(np.flatnonzero(m.point_data["set_fixed"]), ref["fixed"], err_msg=name)


def test_every_file_loads_to_the_same_mesh(ref, tmp_path):
    files = write_variants(ref)
    assert len(files) == 8
    check_loads_to_the_reference(ref, tmp_path, files)


def test_vtk_writer_defaults_load_to_the_same_mesh(ref, tmp_path):
    import_vtk()
    path = vtk_write(vtk_input(ref), tmp_path / "vtk_default.vtu")
    head = path.read_bytes()[:4096]
    assert b"appended" in head and b"vtkZLibDataCompressor" in head  # VTK's defaults, as the test means
    check_loads_to_the_reference(ref, tmp_path, {"vtk_default": path})


@pytest.mark.parametrize("fmt", ["binary", "zlib", "ascii"])
def run_result(ref, tmp_path, fmt):
    """A short TLED run of the reference mesh in `fmt`, a frame every 10 steps; its output dir."""
    case = tmp_path / "case.toml"
    case.write_text(CASE.format(mesh=ref["dir"] / "gmsh41.msh").replace(
        "[solver]", f'[boundary.pull]\ntype = "displacement"\nset = "fixed"\nvalue = [0.0, 0.0, 1e-4]\nduration = 0.05\n'
                    f'[output]\nformat = "{fmt}"\nevery = 10\n\n[solver]').replace(
        '[boundary.fix]\ntype = "fixed"\nset = "fixed"\n', ""))
    p = H.tled_cmd("run", str(case), "--out", str(tmp_path / "out"))
    assert p.returncode == 0, p.stderr
    return tmp_path / "out"


@pytest.mark.parametrize("fmt", ["binary", "zlib", "ascii"])
def test_results_read_in_meshio(ref, tmp_path, fmt):
    run_result(ref, tmp_path, fmt)
    res = meshio.read(tmp_path / "out" / "result.vtu")
    np.testing.assert_array_equal(res.points, ref["points"])
    u = res.point_data["displacement"]
    assert u.shape == (len(ref["points"]), 3)
    np.testing.assert_allclose(u[ref["fixed"]], np.tile([0.0, 0.0, 1e-4], (len(ref["fixed"]), 1)), atol=1e-15)
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert np.max(np.abs(u), axis=0) == pytest.approx(summary["max_abs_displacement"], rel=1e-15)
    # The time series: one file per 10 steps, indexed with its time in result.pvd.
    sets = ET.parse(tmp_path / "out" / "result.pvd").getroot().find("Collection").findall("DataSet")
    assert len(sets) == summary["steps"] // 10
    times = [float(s.get("timestep")) for s in sets]
    np.testing.assert_allclose(times, [10 * (k + 1) * summary["dt"] for k in range(len(sets))], rtol=1e-12)
    for s in sets:
        assert meshio.read(tmp_path / "out" / s.get("file")).point_data["displacement"].shape == u.shape


@pytest.mark.parametrize("fmt", ["binary", "zlib", "ascii"])
def test_results_read_in_vtk(ref, tmp_path, fmt):
    vtk = import_vtk()
    from vtk.util import numpy_support as ns

    out = run_result(ref, tmp_path, fmt)
    u = meshio.read(out / "result.vtu").point_data["displacement"]
    r = vtk.vtkXMLUnstructuredGridReader()
    r.SetFileName(str(out / "result.vtu"))
    r.Update()
    g = r.GetOutput()
    assert g.GetNumberOfPoints() == len(ref["points"])
    np.testing.assert_array_equal(ns.vtk_to_numpy(g.GetPointData().GetArray("displacement")), u)
    np.testing.assert_array_equal(ns.vtk_to_numpy(g.GetPoints().GetData()), ref["points"])
    # ParaView's index of the series: VTK's collection reader finds every frame.
    frames = [s.get("file") for s in ET.parse(out / "result.pvd").getroot().iter("DataSet")]
    assert frames
    for f in frames:
        fr = vtk.vtkXMLUnstructuredGridReader()
        fr.SetFileName(str(out / f))
        fr.Update()
        assert fr.GetOutput().GetNumberOfPoints() == len(ref["points"]), f
