"""Round trips and format details of the mesh readers and writers (plugins.io)."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from meshmark.plugins.io import MeshFormatError, read_mesh, synthetic_shape, write_mesh
from meshmark.plugins.io.stl import merge_identical_corners

try:
    from conftest import shared_model
except ImportError:  # tests/ imported as a package
    from tests.conftest import shared_model

EXACT = [("obj", None), ("off", None), ("ply", True), ("ply", False)]
STL = [("stl", True), ("stl", False)]


@pytest.fixture(scope="module")
def shape():
    return synthetic_shape(level=3, seed=7)


def _roundtrip(tmp_path, V, F, ext, binary, name="m"):
    p = tmp_path / f"{name}.{ext}"
    write_mesh(p, V, F, binary=binary)
    return read_mesh(p)


@pytest.mark.parametrize("ext,binary", EXACT)
def test_exact_round_trip_synthetic(tmp_path, shape, ext, binary):
    V, F = shape
    V2, F2, info = _roundtrip(tmp_path, V, F, ext, binary)
    assert V2.dtype == np.float64 and F2.dtype == np.int64
    assert V2.tobytes() == V.tobytes()  # bit-identical
    assert np.array_equal(F2, F)
    assert info["format"] == ext
    assert info["vertices"] == V.shape[0] and info["faces"] == F.shape[0]


@pytest.mark.parametrize("ext,binary", EXACT)
def test_exact_round_trip_awkward_floats(tmp_path, ext, binary):
    V = np.array([[0.1, -0.0, 1e-310], [1.7976931348623157e308, -2.5e-300, 1 / 3], [np.pi, -np.e, 123456789.0]])
    F = np.array([[0, 1, 2], [0, 2, 1]])
    V2, F2, _ = _roundtrip(tmp_path, V, F, ext, binary)
    assert V2.tobytes() == V.tobytes()
    assert np.array_equal(F2, F)


def test_ply_encodings_reported(tmp_path, shape):
    V, F = shape
    assert _roundtrip(tmp_path, V, F, "ply", None, "a")[2]["encoding"] == "binary_little_endian"
    assert _roundtrip(tmp_path, V, F, "ply", False, "b")[2]["encoding"] == "ascii"
    assert _roundtrip(tmp_path, V, F, "stl", None, "c")[2]["encoding"] == "binary"
    assert _roundtrip(tmp_path, V, F, "stl", False, "d")[2]["encoding"] == "ascii"


@pytest.mark.parametrize("ext,binary", STL)
def test_stl_round_trip(tmp_path, shape, ext, binary):
    V, F = shape
    V2, F2, info = _roundtrip(tmp_path, V, F, ext, binary)
    # STL keeps no vertex list: compare corner positions; all vertices are used, so none is lost
    assert F2.shape == F.shape and V2.shape == V.shape
    if binary:
        # float32: each coordinate within half an ulp of float32 (relative 2**-24)
        np.testing.assert_allclose(V2[F2], V[F], rtol=6e-8, atol=0)
        assert not np.array_equal(V2[F2], V[F])  # the tolerance is really used
    else:
        assert np.array_equal(V2[F2], V[F])  # ASCII STL keeps the float64 repr
    assert info["triangles"] == F.shape[0]
    assert info["merged_corners"] == 3 * F.shape[0] - V.shape[0]


def test_stl_merges_bit_identical_in_first_appearance_order():
    P = np.array([[2, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, 1], [0, 1, 0], [5, 5, 5], [0, 0, -0.0]], float)
    V, F = merge_identical_corners(P[:6])
    assert np.array_equal(V, [[2, 0, 0], [0, 1, 0], [0, 0, 1], [5, 5, 5]])
    assert np.array_equal(F, [[0, 1, 2], [2, 1, 3]])
    # 0.0 and -0.0 have different bits: not merged
    V, _ = merge_identical_corners(np.array([[0, 0, 0.0], [0, 0, -0.0], [1, 0, 0]]))
    assert V.shape[0] == 3


def _binary_stl_bytes(tris, header=b"solid fake header"):
    out = [header.ljust(80, b"\0"), struct.pack("<I", len(tris))]
    for t in tris:
        out.append(struct.pack("<12fH", 0, 0, 0, *np.ravel(t), 0))
    return b"".join(out)


def test_stl_binary_detected_by_size_even_when_starting_with_solid(tmp_path):
    tris = [[[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 0, 0], [0, 1, 0], [0, 0, 1]]]
    p = tmp_path / "solid.stl"
    p.write_bytes(_binary_stl_bytes(tris))
    V, F, info = read_mesh(p)
    assert info["encoding"] == "binary"
    assert np.array_equal(V, [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    assert np.array_equal(F, [[0, 1, 2], [0, 2, 3]])


def test_stl_ascii(tmp_path):
    p = tmp_path / "a.STL"
    p.write_text(
        "solid t\n facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n   vertex 1 0 0\n   vertex 0 1 0\n"
        "  endloop\n endfacet\n facet normal 0 0 1\n  outer loop\n   vertex 1 0 0\n   vertex 1 1 0\n"
        "   vertex 0 1 0\n  endloop\n endfacet\nendsolid t\n"
    )
    V, F, info = read_mesh(p)
    assert info["encoding"] == "ascii"
    assert np.array_equal(V, [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])
    assert np.array_equal(F, [[0, 1, 2], [1, 3, 2]])


def test_obj_corner_forms_negative_indices_and_ignored_lines(tmp_path):
    p = tmp_path / "forms.OBJ"
    p.write_text(
        "# comment\nmtllib x.mtl\no thing\nv 0 0 0\nv 1 0 0 1.0\nv 1 1 0 0.5 0.5 0.5\nv 0 1 0\n"
        "vt 0 0\nvn 0 0 1\ng group\ns off\nusemtl red\n"
        "f 1/1 2/1/1 3//1\n"
        "f -4 -2 -1\n"
        "\tf  1   3\t4  \r\n"
        "curv 0 1\nweird stuff\n"
    )
    V, F, info = read_mesh(p)
    assert np.array_equal(V, [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    assert np.array_equal(F, [[0, 1, 2], [0, 2, 3], [0, 2, 3]])
    assert info["warnings"] == ["ignored 2 lines of unknown kind ('curv' x1, 'weird' x1; first at line 16)"]


def test_obj_negative_index_is_relative_to_vertices_so_far(tmp_path):
    p = tmp_path / "rel.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\nv 0 0 1\nf -4 -3 -1\nf 1 3 -1\n")
    V, F, _ = read_mesh(p)
    assert np.array_equal(F, [[0, 1, 2], [0, 1, 3], [0, 2, 3]])


def test_obj_polygons_fan_triangulated(tmp_path):
    p = tmp_path / "quad.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv -1 0.5 0\nf 1 2 3 4\nf 1 4 5\nf 5 4 3 2 1\n")
    V, F, info = read_mesh(p)
    assert np.array_equal(F, [[0, 1, 2], [0, 2, 3], [0, 3, 4], [4, 3, 2], [4, 2, 1], [4, 1, 0]])
    assert "triangulated 2 polygons" in info["warnings"]
    assert info["polygons"] == 2


def test_obj_vertices_only_warns(tmp_path):
    p = tmp_path / "pts.obj"
    p.write_text("v 0 0 0\nv 1 2 3\n")
    V, F, info = read_mesh(p)
    assert V.shape == (2, 3) and F.shape == (0, 3)
    assert "no faces ('f' lines)" in info["warnings"]


def _ply_header(fmt, nv, nf, vprops, fprop="property list uchar int vertex_indices", extra=""):
    return (f"ply\nformat {fmt} 1.0\ncomment test\n{extra}element vertex {nv}\n" + "".join(
        f"property {t} {n}\n" for t, n in vprops) + f"element face {nf}\n{fprop}\nend_header\n").encode()


def test_ply_binary_big_endian_extra_properties_other_elements(tmp_path):
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float32)
    F = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])
    vprops = [("uchar", "red"), ("float", "x"), ("float", "y"), ("double", "confidence"), ("float", "z"),
              ("short", "flags")]
    vdt = np.dtype([("red", "u1"), ("x", ">f4"), ("y", ">f4"), ("c", ">f8"), ("z", ">f4"), ("flags", ">i2")])
    vrec = np.zeros(4, dtype=vdt)
    vrec["x"], vrec["y"], vrec["z"] = V.T
    vrec["c"] = 0.5
    fdt = np.dtype([("n", "u1"), ("i", ">u4", (3,)), ("quality", ">f4")])
    frec = np.zeros(4, dtype=fdt)
    frec["n"], frec["i"], frec["quality"] = 3, F, 2.0
    header = (b"ply\nformat binary_big_endian 1.0\nelement material 2\nproperty list uchar uchar name\n"
              b"element vertex 4\n" + b"".join(f"property {t} {n}\n".encode() for t, n in vprops) +
              b"element face 4\nproperty list uchar uint vertex_indices\nproperty float quality\n"
              b"element edge 1\nproperty int a\nproperty int b\nend_header\n")
    material = b"\x02ab\x03cde"
    edge = np.array([(0, 1)], dtype=[("a", ">i4"), ("b", ">i4")]).tobytes()
    p = tmp_path / "be.ply"
    p.write_bytes(header + material + vrec.tobytes() + frec.tobytes() + edge)
    V2, F2, info = read_mesh(p)
    assert info["encoding"] == "binary_big_endian"
    assert np.array_equal(V2, V.astype(np.float64))
    assert np.array_equal(F2, F)
    assert info["skipped_vertex_properties"] == ["red", "confidence", "flags"]
    assert any("material" in w and "edge" in w for w in info["warnings"])


def test_ply_binary_mixed_polygons_vertex_index_name(tmp_path):
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0]], dtype="<f8")
    header = _ply_header("binary_little_endian", 5, 2, [("double", "x"), ("double", "y"), ("double", "z")],
                         "property list int short vertex_index")
    faces = struct.pack("<i4h", 4, 0, 1, 2, 3) + struct.pack("<i3h", 3, 1, 4, 2)
    p = tmp_path / "mixed.ply"
    p.write_bytes(header + V.tobytes() + faces)
    V2, F2, info = read_mesh(p)
    assert np.array_equal(V2, V)
    assert np.array_equal(F2, [[0, 1, 2], [0, 2, 3], [1, 4, 2]])
    assert "triangulated 1 polygons" in info["warnings"]


def test_ply_ascii_extra_properties_and_polygons(tmp_path):
    header = _ply_header("ascii", 4, 2, [("float", "x"), ("float", "y"), ("float", "z"), ("uchar", "red")])
    body = b"0 0 0 255\n1 0 0 0\n1 1 0 10\n0 1 0 1\n4 0 1 2 3\n3 0 2 1\n"
    p = tmp_path / "a.ply"
    p.write_bytes(header + body)
    V, F, info = read_mesh(p)
    assert np.array_equal(V, [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    assert np.array_equal(F, [[0, 1, 2], [0, 2, 3], [0, 2, 1]])
    assert info["encoding"] == "ascii"


def test_off_comments_variants_polygons(tmp_path):
    p = tmp_path / "c.off"
    p.write_text(
        "# leading comment\nOFF\n\n4 2 0 # counts\n0 0 0\n1 0 0\n1 1 0 # a vertex\n0 1 0\n"
        "4 0 1 2 3 255 0 0\n3 0 2 1\n"
    )
    V, F, info = read_mesh(p)
    assert np.array_equal(V, [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    assert np.array_equal(F, [[0, 1, 2], [0, 2, 3], [0, 2, 1]])
    assert "triangulated 1 polygons" in info["warnings"]
    q = tmp_path / "coff.off"
    q.write_text("COFF 3 1 0\n0 0 0 255 0 0 255\n1 0 0 0 255 0 255\n0 1 0 0 0 255 255\n3 0 1 2\n")
    V, F, info = read_mesh(q)
    assert np.array_equal(V, [[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    assert any("COFF" in w for w in info["warnings"])
    r = tmp_path / "nohead.off"
    r.write_text("3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 2 1 0\n")
    assert np.array_equal(read_mesh(r)[1], [[2, 1, 0]])


# ---------------------------------------------------------------- real meshes


@pytest.mark.models
@pytest.mark.parametrize("name", ["spot.obj", "bunny-libigl.obj", "horse.obj"])
def test_shared_models_read_and_round_trip(tmp_path, name):
    path = shared_model(name)
    V, F, info = read_mesh(path)
    # reference: a 10-line independent reader
    rows = path.read_text().split("\n")
    Vr = np.array([[float(t) for t in r.split()[1:4]] for r in rows if r.startswith("v ")])
    Fr = np.array([[int(t) - 1 for t in r.split()[1:4]] for r in rows if r.startswith("f ")])
    assert V.tobytes() == Vr.tobytes() and np.array_equal(F, Fr)
    assert info["warnings"] == []
    for ext, binary in EXACT:
        V2, F2, _ = _roundtrip(tmp_path, V, F, ext, binary, f"{path.stem}-{binary}")
        assert V2.tobytes() == V.tobytes() and np.array_equal(F2, F), (ext, binary)
    V2, F2, _ = _roundtrip(tmp_path, V, F, "stl", True, path.stem)
    np.testing.assert_allclose(V2[F2], V[F], rtol=6e-8, atol=0)


@pytest.mark.models
@pytest.mark.parametrize(
    "name,nv,nf",
    [("stanford-bunny.obj", 35947, 69451), ("armadillo-odedstein.obj", 14587, 29170),
     ("cow-libigl.obj", 2762, 5520), ("bad/teapot.obj", 3644, 6320), ("bad/suzanne.obj", 507, 968)],
)
def test_shared_models_counts_kept(name, nv, nf):
    # unreferenced and duplicate vertices are kept: I/O does not repair
    V, F, info = read_mesh(shared_model(name))
    assert V.shape == (nv, 3) and F.shape == (nf, 3)
    assert info["vertices"] == nv and info["faces"] == nf


# ---------------------------------------------------------------- property test


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@st.composite
def meshes(draw):
    n = draw(st.integers(3, 12))
    V = np.array(draw(st.lists(st.tuples(finite, finite, finite), min_size=n, max_size=n)), dtype=np.float64)
    m = draw(st.integers(1, 10))
    F = np.array(draw(st.lists(st.tuples(*[st.integers(0, n - 1)] * 3), min_size=m, max_size=m)), dtype=np.int64)
    return V, F


@pytest.mark.parametrize("ext,binary", EXACT)
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(mesh=meshes())
def test_property_round_trip_exact(tmp_path, ext, binary, mesh):
    V, F = mesh
    p = tmp_path / f"h.{ext}"
    write_mesh(p, V, F, binary=binary, force=True)
    V2, F2, _ = read_mesh(p)
    assert V2.tobytes() == V.tobytes() and np.array_equal(F2, F)


small = st.floats(-(2.0**100), 2.0**100, allow_nan=False, width=32)


@pytest.mark.parametrize("binary", [True, False])
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_property_round_trip_stl(tmp_path, binary, data):
    n = data.draw(st.integers(3, 12))
    V = np.array(data.draw(st.lists(st.tuples(small, small, small), min_size=n, max_size=n)), dtype=np.float64)
    m = data.draw(st.integers(1, 10))
    F = np.array(data.draw(st.lists(st.tuples(*[st.integers(0, n - 1)] * 3), min_size=m, max_size=m)))
    p = tmp_path / "h.stl"
    write_mesh(p, V, F, binary=binary, force=True)
    V2, F2, _ = read_mesh(p)
    # float32 values are exact in both encodings: exactly the merged corners, in first-appearance order
    Ve, Fe = merge_identical_corners(V[F].reshape(-1, 3))
    assert V2.tobytes() == Ve.tobytes() and np.array_equal(F2, Fe)
    assert np.array_equal(V2[F2], V[F])


def test_write_rejects_binary_for_text_formats(tmp_path, tetrahedron):
    V, F = tetrahedron
    with pytest.raises(ValueError, match="OBJ is a text format"):
        write_mesh(tmp_path / "t.obj", V, F, binary=True)
    with pytest.raises(MeshFormatError, match=r"\.obj, \.off, \.ply, \.stl"):
        write_mesh(tmp_path / "t.xyz", V, F)
    with pytest.raises(ValueError, match="F indexes vertices outside"):
        write_mesh(tmp_path / "t.ply", V, F + 1)
