"""Files as documents: the same file back, with only the vertex positions changed (issue 13 item 2)."""

from __future__ import annotations

import gzip
import io
import re
import struct
import subprocess
import sys
import zipfile

import numpy as np
import pytest
from conftest import real_model
from meshmark.flow import StageContext
from meshmark.plugins.io import MeshFormatError, read_document, read_mesh, render_document, write_mesh
from meshmark.plugins.io.document import write_document
from meshmark.plugins.io.stages import read_meshes, write
from meshmark.plugins.mesh import Mesh


def _nudge(V, seed=0, scale=1e-3):
    rng = np.random.default_rng(seed)
    return V + scale * rng.standard_normal(V.shape)


def _lines(data: bytes):
    return data.splitlines(keepends=True)


def _doc(tmp_path, name, data: bytes):
    p = tmp_path / name
    p.write_bytes(data)
    return read_document(p)


# ---------------------------------------------------------------- OBJ


@pytest.mark.parametrize("name", ["f-16.obj", "cruiser.obj", "stuffedtoy.obj", "blub.obj"])
def test_real_obj_round_trip_keeps_every_other_line(name):
    path = real_model(name)
    original = path.read_bytes()
    doc = read_document(path)
    assert render_document(doc, doc.V.copy()) == original  # unchanged positions: the same bytes
    V = _nudge(doc.V)
    out = render_document(doc, V)
    a, b = _lines(original), _lines(out)
    assert len(a) == len(b)
    is_v = [ln.lstrip().startswith(b"v ") for ln in a]
    assert [x for x, v in zip(a, is_v) if not v] == [y for y, v in zip(b, is_v) if not v]
    assert sum(x != y for x, y in zip(a, b)) == doc.V.shape[0]
    V2, F2, _ = read_mesh_bytes(out, ".obj")
    assert np.array_equal(V2, V) and np.array_equal(F2, doc.F)


def read_mesh_bytes(data, ext, tmp=None):
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / f"m{ext}"
        p.write_bytes(data)
        return read_mesh(p)


def test_obj_polygons_map_back_to_their_face_lines():
    doc = read_document(real_model("f-16.obj"))
    corners = [len(ln.split()) - 1 for ln in real_model("f-16.obj").read_bytes().splitlines()
               if ln.startswith(b"f ")]
    assert doc.F.shape[0] == sum(c - 2 for c in corners)
    assert np.array_equal(np.bincount(doc.face_polygon), np.array(corners) - 2)
    assert max(corners) > 4  # n-gons are there


def test_obj_layout_colours_comments_crlf_kept(tmp_path):
    text = (b"# exported\r\nmtllib a.mtl\r\no part\r\nv  0 0 0 1 0 0\r\nv\t1.0 0 0 0 1 0 # red\r\n"
            b"v 0 1 0  0 0 1\r\nv 1 1 0 1 1 1\r\nvt 0 0\r\nvn 0 0 1\r\nusemtl m\r\ns 1\r\n"
            b"f 1/1/1 2/1/1 4/1/1 3/1/1\r\n")
    doc = _doc(tmp_path, "q.obj", text)
    assert doc.F.shape == (2, 3) and doc.face_polygon.tolist() == [0, 0]
    V = doc.V.copy()
    V[1, 0] = 1.25
    out = render_document(doc, V)
    assert out == text.replace(b"v\t1.0 0 0 0 1 0 # red", b"v\t1.25 0 0 0 1 0 # red")


def test_obj_recompute_normals_rewrites_vn_only(tmp_path):
    text = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 -1\nf 1//1 2//1 3//1\n"
    doc = _doc(tmp_path, "t.obj", text)
    V = doc.V.copy()
    V[2] = [0, 1, 0.5]
    assert b"vn 0 0 -1" in render_document(doc, V)
    out = render_document(doc, V, recompute_normals=True)
    n = np.array(out.splitlines()[3].split()[1:], dtype=float)
    expected = np.cross(V[1] - V[0], V[2] - V[0])
    assert np.allclose(n, expected / np.linalg.norm(expected))


# ---------------------------------------------------------------- PLY


def test_real_ply_round_trip_only_xyz_change():
    path = real_model("test-torus.ply")
    original = path.read_bytes()
    doc = read_document(path)
    assert render_document(doc, doc.V.copy()) == original
    V = _nudge(doc.V)
    out = render_document(doc, V)
    head = original[: original.index(b"end_header") + 11]
    assert out.startswith(head)
    a, b = _lines(original), _lines(out)
    nh = head.count(b"\n")
    for x, y in zip(a[nh: nh + 576], b[nh: nh + 576]):
        assert x.split()[3:] == y.split()[3:]  # the normals' text is kept
    assert a[nh + 576:] == b[nh + 576:]  # faces
    assert np.array_equal(read_mesh_bytes(out, ".ply")[0], V)


def _binary_ply(order: str) -> tuple[bytes, np.ndarray]:
    enc = "binary_little_endian" if order == "<" else "binary_big_endian"
    header = (f"ply\nformat {enc} 1.0\ncomment made by hand\nobj_info kept\nelement camera 1\nproperty list uchar "
              f"float view\nelement vertex 4\nproperty float x\nproperty uchar red\nproperty double y\n"
              f"property float z\nproperty float nx\nproperty float ny\nproperty float nz\nelement face 2\n"
              f"property list uchar int vertex_indices\nproperty ushort flags\nend_header\n").encode()
    cam = struct.pack(order + "B3f", 3, 1.0, 2.0, 3.0)
    vt = np.dtype([("x", order + "f4"), ("r", "u1"), ("y", order + "f8"), ("z", order + "f4"),
                   ("n", order + "f4", (3,))])
    v = np.zeros(4, vt)
    v["x"], v["y"], v["z"] = [0, 1, 0, 1], [0, 0, 1, 1], [0, 0, 0, 0.5]
    v["r"] = [10, 20, 30, 40]
    v["n"] = [0, 0, 1]
    ft = np.dtype([("n", "u1"), ("i", order + "i4", (3,)), ("f", order + "u2")])
    f = np.zeros(2, ft)
    f["n"], f["i"], f["f"] = 3, [[0, 1, 2], [1, 3, 2]], [7, 9]
    return header + cam + v.tobytes() + f.tobytes(), vt


@pytest.mark.parametrize("order", ["<", ">"])
def test_binary_ply_keeps_types_and_other_bytes(tmp_path, order):
    data, vt = _binary_ply(order)
    doc = _doc(tmp_path, "b.ply", data)
    assert render_document(doc, doc.V.copy()) == data
    V = _nudge(doc.V, scale=0.01)
    out = render_document(doc, V)
    assert len(out) == len(data)
    start = data.index(b"end_header\n") + 11 + 13
    rec = np.frombuffer(out, vt, count=4, offset=start)
    assert np.allclose(rec["x"], V[:, 0], rtol=1e-7) and rec["x"].dtype.itemsize == 4
    assert np.array_equal(rec["y"], V[:, 1])  # double stays double: exact
    assert rec["r"].tolist() == [10, 20, 30, 40] and np.all(rec["n"] == [0, 0, 1])
    diff = np.flatnonzero(np.frombuffer(out, np.uint8) != np.frombuffer(data, np.uint8))
    xyz = set()
    for k in range(4):
        base = start + k * vt.itemsize
        xyz |= set(range(base, base + 4)) | set(range(base + 5, base + 17))
    assert set(diff.tolist()) <= xyz
    out = render_document(doc, V, recompute_normals=True)
    assert not np.all(np.frombuffer(out, vt, count=4, offset=start)["n"] == [0, 0, 1])


def test_ply_triangle_strips_are_read(tmp_path):
    head = (b"ply\nformat ascii 1.0\nelement vertex 5\nproperty float x\nproperty float y\nproperty float z\n"
            b"element tristrips 1\nproperty list int int vertex_indices\nend_header\n")
    body = b"0 0 0\n1 0 0\n0 1 0\n1 1 0\n2 1 0\n8 0 1 2 3 -1 2 3 4\n"
    V, F, info = read_mesh_bytes(head + body, ".ply")
    assert F.tolist() == [[0, 1, 2], [2, 1, 3], [2, 3, 4]]
    binary = head.replace(b"ascii", b"binary_little_endian")
    P = np.array(V, "<f4").tobytes() + struct.pack("<i", 8) + np.array([0, 1, 2, 3, -1, 2, 3, 4], "<i4").tobytes()
    assert read_mesh_bytes(binary + P, ".ply")[1].tolist() == F.tolist()


def test_ply_data_beyond_the_declared_counts_is_reported(tmp_path):
    head = (b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
            b"element face 1\nproperty list uchar int vertex_indices\nend_header\n")
    body = b"0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"
    assert not any("after the last" in w for w in read_mesh_bytes(head + body, ".ply")[2]["warnings"])
    info = read_mesh_bytes(head + body + b"3 2 1 0\n", ".ply")[2]
    assert any("ignored 1 non-empty lines after the last declared element" in w for w in info["warnings"])
    data, _ = _binary_ply("<")
    info = read_mesh_bytes(data + b"\x00" * 6, ".ply")[2]
    assert any("ignored 6 bytes after the last declared element" in w for w in info["warnings"])


# ---------------------------------------------------------------- STL and OFF


def test_binary_stl_keeps_header_attributes_and_normals(tmp_path, octahedron):
    write_mesh(tmp_path / "o.stl", *octahedron)
    data = bytearray((tmp_path / "o.stl").read_bytes())
    data[:80] = b"my own header".ljust(80, b"!")
    rec = np.frombuffer(data, np.dtype([("n", "<f4", 3), ("c", "<f4", (3, 3)), ("a", "<u2")]), offset=84)
    rec["a"] = np.arange(rec.size) + 100
    doc = _doc(tmp_path, "a.stl", bytes(data))
    assert render_document(doc, doc.V.copy()) == bytes(data)
    V = _nudge(doc.V, scale=0.05)
    out = render_document(doc, V)
    new = np.frombuffer(out, rec.dtype, offset=84)
    assert out[:84] == bytes(data[:84]) and np.array_equal(new["a"], rec["a"]) and np.array_equal(new["n"], rec["n"])
    assert np.allclose(new["c"], V[doc.F], rtol=1e-6)
    fixed = np.frombuffer(render_document(doc, V, recompute_normals=True), rec.dtype, offset=84)
    N = np.cross(V[doc.F[:, 1]] - V[doc.F[:, 0]], V[doc.F[:, 2]] - V[doc.F[:, 0]])
    assert np.allclose(fixed["n"], N / np.linalg.norm(N, axis=1, keepdims=True), atol=1e-5)


def test_ascii_stl_keeps_solid_names(tmp_path, tetrahedron):
    write_mesh(tmp_path / "t.stl", *tetrahedron, binary=False)
    data = (tmp_path / "t.stl").read_bytes().replace(b"solid meshmark", b"solid  Part_7").replace(b"\n", b"\r\n")
    doc = _doc(tmp_path, "u.stl", data)
    V = _nudge(doc.V)
    out = render_document(doc, V)
    assert out.startswith(b"solid  Part_7\r\n") and out.endswith(b"endsolid  Part_7\r\n")
    assert [ln for ln in _lines(out) if b"vertex" not in ln] == [ln for ln in _lines(data) if b"vertex" not in ln]
    assert np.array_equal(read_mesh_bytes(out, ".stl")[0], V)


def test_off_faces_over_several_lines_and_colours_kept(tmp_path):
    text = (b"COFF\n# a comment\n4 2 0\n0 0 0 255 0 0 255\n1 0 0 0 255 0 255\n0 1 0 0 0 255 255\n"
            b"1 1 0 9 9 9 255\n3 0 1\n 2\n3 1 3 2 200 10 10\n")
    doc = _doc(tmp_path, "c.off", text)
    assert doc.F.tolist() == [[0, 1, 2], [1, 3, 2]]
    V = _nudge(doc.V)
    out = render_document(doc, V)
    assert [ln.split()[3:] for ln in _lines(out)[3:7]] == [ln.split()[3:] for ln in _lines(text)[3:7]]
    assert _lines(out)[:3] == _lines(text)[:3] and _lines(out)[7:] == _lines(text)[7:]
    assert np.array_equal(read_mesh_bytes(out, ".off")[0], V)


# ---------------------------------------------------------------- gzip, zip, the stages


def test_gzip_and_zip_written_back_in_kind(tmp_path):
    src = real_model("cruiser.obj").read_bytes()
    gz = tmp_path / "c.obj.gz"
    gz.write_bytes(gzip.compress(src, mtime=12345))
    doc = read_document(gz)
    assert doc.container == "gzip" and render_document(doc, doc.V.copy()) == gz.read_bytes()
    V = _nudge(doc.V)
    out = write_document(tmp_path / "out.obj.gz", doc, V)
    assert np.array_equal(read_mesh(out)[0], V)
    assert gzip.decompress(out.read_bytes()) == render_document(doc, V, container=None)
    zp = tmp_path / "c.zip"
    with zipfile.ZipFile(zp, "w") as zf:
        zf.writestr("readme.txt", "hello")
        zf.writestr("model/cruiser.obj", src)
    doc = read_document(zp)
    out = write_document(tmp_path / "out.zip", doc, V)
    with zipfile.ZipFile(out) as zf:
        assert zf.namelist() == ["readme.txt", "model/cruiser.obj"] and zf.read("readme.txt") == b"hello"
    assert np.array_equal(read_mesh(out)[0], V)
    with pytest.raises(MeshFormatError, match=r"\.obj, \.off, \.ply, \.stl, \.glb, \.gltf, \.3mf"):
        (tmp_path / "x.abc").write_bytes(b"x")
        read_mesh(tmp_path / "x.abc")


def test_write_stage_gives_the_input_file_back(tmp_path):
    src = real_model("stuffedtoy.obj")
    ctx = StageContext(node="w", key="stuffedtoy", run_dir=tmp_path)
    mesh = next(read_meshes(paths=[str(src)], context=ctx)).value
    assert mesh.document is not None
    moved = mesh.replace(V=_nudge(mesh.V))
    out = write(moved, path="{name}-m.obj", context=ctx)
    assert out.meta["kept_file"] and out.document is mesh.document
    written = (tmp_path / "stuffedtoy-m.obj").read_bytes()
    assert [ln for ln in _lines(written) if not ln.startswith(b"v ")] == \
        [ln for ln in _lines(src.read_bytes()) if not ln.startswith(b"v ")]
    # another format, or other triangles: a plain mesh
    assert not write(moved, path="{name}-m.ply", context=ctx).meta["kept_file"]
    other = Mesh(moved.V, moved.F[::-1].copy(), name="x", document=mesh.document)
    assert not write(other, path="{name}-o.obj", context=ctx).meta["kept_file"]
    assert any("differ from its input file" in w for w in ctx.messages)


def test_cli_embed_gives_back_every_non_vertex_line(tmp_path):
    src = real_model("blub.obj")
    out = tmp_path / "blub-marked.obj"
    run = subprocess.run([sys.executable, "-m", "meshmark", "embed", str(src), "-o", str(out), "--key", "k",
                          "--message", "ID-1"], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    a, b = _lines(src.read_bytes()), _lines(out.read_bytes())
    assert len(a) == len(b)
    assert [x for x in a if not x.startswith(b"v ")] == [y for y in b if not y.startswith(b"v ")]
    assert sum(x != y for x, y in zip(a, b)) > 0.9 * read_mesh(src)[0].shape[0]


# ---------------------------------------------------------------- glTF / GLB


def _glb_with_transforms_and_draco():
    """A GLB: a UV grid under a translated/rotated/scaled parent, instanced twice; a Draco sphere placed
    by a matrix; a triangle strip."""
    import DracoPy
    import pygltflib as g
    from meshmark.plugins.io import icosphere

    u, v = np.meshgrid(np.linspace(0, 1, 5), np.linspace(0, 1, 5))
    grid = np.stack([u.ravel(), v.ravel(), 0.1 * np.sin(3 * u.ravel())], 1).astype("<f4")
    uv = np.stack([u.ravel(), v.ravel()], 1).astype("<f4")
    normals = np.tile(np.array([0, 0, 1], "<f4"), (25, 1))
    q = (np.arange(4)[:, None] * 5 + np.arange(4)).ravel()
    tris = np.concatenate([np.stack([q, q + 1, q + 6], 1), np.stack([q, q + 6, q + 5], 1)]).astype("<u2")
    SV, SF = icosphere(2)
    draco = DracoPy.encode(SV.astype("<f4"), SF.astype(np.uint32), preserve_order=True, quantization_bits=16,
                           generic_attributes={1: SV.astype("<f4")})
    dpos = next(a["unique_id"] for a in DracoPy.decode(draco).attributes if a["attribute_type"] == 0)
    strip = np.array([[0, 0, 2], [1, 0, 2], [0, 1, 2], [1, 1, 2]], "<f4")
    parts = [tris.tobytes(), grid.tobytes(), uv.tobytes(), normals.tobytes(), draco, strip.tobytes()]
    views, blob = [], b""
    for p in parts:
        views.append(g.BufferView(buffer=0, byteOffset=len(blob), byteLength=len(p)))
        blob += p + b"\x00" * (-len(p) % 4)
    acc = [g.Accessor(bufferView=0, componentType=5123, count=tris.size, type="SCALAR"),
           g.Accessor(bufferView=1, componentType=5126, count=25, type="VEC3", min=grid.min(0).tolist(),
                      max=grid.max(0).tolist()),
           g.Accessor(bufferView=2, componentType=5126, count=25, type="VEC2"),
           g.Accessor(bufferView=3, componentType=5126, count=25, type="VEC3"),
           g.Accessor(componentType=5126, count=len(SV), type="VEC3", min=[-1, -1, -1], max=[1, 1, 1]),
           g.Accessor(componentType=5126, count=len(SV), type="VEC3"),
           g.Accessor(componentType=5125, count=SF.size, type="SCALAR"),
           g.Accessor(bufferView=5, componentType=5126, count=4, type="VEC3", min=[0, 0, 2], max=[1, 1, 2])]
    ext = {"KHR_draco_mesh_compression": {"bufferView": 4, "attributes": {"POSITION": dpos, "NORMAL": 1}}}
    meshes = [g.Mesh(primitives=[g.Primitive(attributes=g.Attributes(POSITION=1, TEXCOORD_0=2, NORMAL=3), indices=0,
                                             material=0)]),
              g.Mesh(primitives=[g.Primitive(attributes=g.Attributes(POSITION=4, NORMAL=5), indices=6, extensions=ext)]),
              g.Mesh(primitives=[g.Primitive(attributes=g.Attributes(POSITION=7), mode=5)])]
    s = np.sqrt(0.5)
    nodes = [g.Node(translation=[1, 2, 3], rotation=[0, 0, s, s], scale=[2, 2, 2], children=[1]),
             g.Node(mesh=0, translation=[0.5, 0, 0]),
             g.Node(mesh=1, matrix=[1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 5, 0, 0, 1]),
             g.Node(mesh=0, translation=[-9, 0, 0]),
             g.Node(mesh=2)]
    gl = g.GLTF2(asset=g.Asset(version="2.0"), scene=0, scenes=[g.Scene(nodes=[0, 2, 3, 4])], nodes=nodes,
                 meshes=meshes, accessors=acc, bufferViews=views, buffers=[g.Buffer(byteLength=len(blob))],
                 materials=[g.Material(name="paint")], extensionsUsed=["KHR_draco_mesh_compression"],
                 extensionsRequired=["KHR_draco_mesh_compression"])
    gl.set_binary_blob(blob)
    world_grid = np.array(grid, float) * 2
    world_grid = world_grid + [1.0, 0, 0]  # the child's translation, scaled by the parent
    world_grid = world_grid @ np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]]).T + [1, 2, 3]  # 90 degrees about z
    return b"".join(gl.save_to_bytes()), world_grid, uv


def _gltf_json_and_blob(data):
    n = struct.unpack_from("<I", data, 12)[0]
    import json

    doc = json.loads(data[20: 20 + n])
    return doc, data[20 + n + 8:]


def test_glb_world_space_instances_and_draco_round_trip(tmp_path):
    data, world_grid, uv = _glb_with_transforms_and_draco()
    doc = _doc(tmp_path, "scene.glb", data)
    assert np.allclose(doc.V[:25], world_grid, atol=1e-6)
    assert any("instanced by 2 nodes" in w for w in doc.info["warnings"])
    assert doc.F.shape[0] == 32 + 320 + 2  # grid, Draco icosphere (level 2), strip
    assert np.allclose(doc.V[25:25 + 162].mean(0), [5, 0, 0], atol=1e-3)
    assert render_document(doc, doc.V.copy()) == data
    V = _nudge(doc.V, scale=2e-3)
    out = render_document(doc, V)
    back = _doc(tmp_path, "back.glb", out)
    assert np.allclose(back.V[:25], V[:25], atol=1e-5)  # float32 positions
    assert np.allclose(back.V[25:], V[25:], atol=1e-4)  # Draco, 16-bit positions
    assert np.array_equal(back.F, doc.F)
    j0, b0 = _gltf_json_and_blob(data)
    j1, b1 = _gltf_json_and_blob(out)
    assert j1["nodes"] == j0["nodes"] and j1["materials"] == j0["materials"] and j1["scenes"] == j0["scenes"]
    uv_view = j1["bufferViews"][j1["accessors"][2]["bufferView"]]
    got_uv = np.frombuffer(b1, "<f4", count=50, offset=uv_view.get("byteOffset", 0)).reshape(25, 2)
    assert np.array_equal(got_uv, uv)
    local = np.frombuffer(b1, "<f4", count=75, offset=j1["bufferViews"][1].get("byteOffset", 0)).reshape(25, 3)
    assert np.allclose(j1["accessors"][1]["min"], local.min(0)) and np.allclose(j1["accessors"][1]["max"], local.max(0))


def test_plain_glb_from_an_obj_reads_back(tmp_path, octahedron):
    out = write_mesh(tmp_path / "o.glb", *octahedron)
    V, F, info = read_mesh(out)
    assert np.allclose(V, octahedron[0]) and np.array_equal(F, octahedron[1]) and info["encoding"] == "glb"


# ---------------------------------------------------------------- 3MF


def _3mf(thumbnail=b"\x89PNG fake"):
    model = ('<?xml version="1.0" encoding="UTF-8"?>\n<model unit="millimeter" xmlns='
             '"http://schemas.microsoft.com/3dmanufacturing/core/2015/02" xmlns:x="urn:extra">\n'
             ' <metadata name="Title">part</metadata>\n <resources>\n  <object id="1" type="model" x:note="keep">\n'
             '   <mesh>\n    <vertices>\n     <vertex x="0" y="0" z="0" />\n     <vertex x="10" y="0" z="0" />\n'
             '     <vertex x="0" y="10" z="0" />\n     <vertex x="0" y="0" z="10" />\n    </vertices>\n'
             '    <triangles>\n     <triangle v1="0" v2="2" v3="1" />\n     <triangle v1="0" v2="1" v3="3" />\n'
             '     <triangle v1="1" v2="2" v3="3" />\n     <triangle v1="0" v2="3" v3="2" />\n    </triangles>\n'
             '   </mesh>\n  </object>\n  <object id="2" type="model">\n   <components>\n'
             '    <component objectid="1" transform="1 0 0 0 1 0 0 0 1 5 0 0" />\n   </components>\n  </object>\n'
             ' </resources>\n <build>\n  <item objectid="2" transform="2 0 0 0 2 0 0 0 2 0 0 1" />\n </build>\n'
             '</model>\n')
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("[Content_Types].xml", "<Types/>")
        zf.writestr("_rels/.rels", '<Relationships xmlns="http://schemas.openxmlformats.org/package/2006/'
                    'relationships"><Relationship Target="/3D/3dmodel.model" Id="r0" Type="http://schemas.'
                    'microsoft.com/3dmanufacturing/2013/01/3dmodel"/></Relationships>')
        zf.writestr("3D/3dmodel.model", model)
        zf.writestr("Metadata/thumbnail.png", thumbnail)
    return out.getvalue()


def test_3mf_build_transforms_and_package_kept(tmp_path):
    data = _3mf()
    doc = _doc(tmp_path, "part.3mf", data)
    local = np.array([[0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10]], float)
    assert np.allclose(doc.V, 2 * (local + [5, 0, 0]) + [0, 0, 1])
    assert render_document(doc, doc.V.copy()) == data
    V = doc.V.copy()
    V[1] += [0.5, -0.25, 0.125]
    out = render_document(doc, V)
    with zipfile.ZipFile(io.BytesIO(out)) as a, zipfile.ZipFile(io.BytesIO(data)) as b:
        assert a.namelist() == b.namelist() and a.read("Metadata/thumbnail.png") == b.read("Metadata/thumbnail.png")
        new, old = a.read("3D/3dmodel.model"), b.read("3D/3dmodel.model")
    assert new == old.replace(b'<vertex x="10" y="0" z="0" />', b'<vertex x="10.25" y="-0.125" z="0.0625" />')
    assert np.allclose(_doc(tmp_path, "back.3mf", out).V, V, atol=1e-12)


def test_plain_3mf_reads_back(tmp_path, tetrahedron):
    out = write_mesh(tmp_path / "t.3mf", *tetrahedron)
    V, F, _ = read_mesh(out)
    assert np.array_equal(V, tetrahedron[0]) and np.array_equal(F, tetrahedron[1])
    assert re.search(rb"<vertex", zipfile.ZipFile(out).read("3D/3dmodel.model"))


def _gltf_json(positions: bytes, component: int, normalized: bool, sparse: bool = False) -> dict:
    acc = {"bufferView": 0, "componentType": component, "count": 3, "type": "VEC3", "normalized": normalized,
           "min": [0, 0, 0], "max": [1, 1, 1]}
    if sparse:
        acc["sparse"] = {"count": 1, "indices": {"bufferView": 0, "componentType": 5125},
                         "values": {"bufferView": 0}}
    return {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}],
            "nodes": [{"mesh": 0, "scale": [2.0, 2.0, 2.0]}],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}], "accessors": [acc],
            "bufferViews": [{"buffer": 0, "byteLength": len(positions)}],
            "buffers": [{"uri": "tri.bin", "byteLength": len(positions)}]}


def test_gltf_external_buffer_and_quantized_positions(tmp_path):
    import json

    q = np.array([[0, 0, 0], [32767, 0, 0], [0, 32767, 0]], "<i2")  # KHR_mesh_quantization: normalized short
    (tmp_path / "tri.bin").write_bytes(q.tobytes())
    (tmp_path / "tri.gltf").write_text(json.dumps(_gltf_json(q.tobytes(), 5122, True), indent=2))
    doc = read_document(tmp_path / "tri.gltf")
    assert np.allclose(doc.V, [[0, 0, 0], [2, 0, 0], [0, 2, 0]])
    V = doc.V.copy()
    V[1, 0] = 1.0  # half way: local 0.5 -> 16384 (rounded into the short)
    out = json.loads(render_document(doc, V))
    stored = np.frombuffer(__import__("base64").b64decode(out["buffers"][0]["uri"].split(",", 1)[1]), "<i2")
    assert stored.reshape(3, 3)[1].tolist() == [16384, 0, 0] and out["accessors"][0]["max"] == [16384, 32767, 0]
    (tmp_path / "sparse.gltf").write_text(json.dumps(_gltf_json(q.tobytes(), 5122, True, sparse=True)))
    with pytest.raises(MeshFormatError, match="sparse accessors are not supported"):
        read_document(tmp_path / "sparse.gltf")


def test_glb_marked_reopened_and_extracted(tmp_path):
    from conftest import shared_model
    from meshmark.plugins import api

    V, F, _ = read_mesh(shared_model("spot.obj"))
    src = write_mesh(tmp_path / "spot.glb", V, F)
    marked = api.embed(src, key="k", message="GLB-ID", output=tmp_path / "spot-marked.glb",
                       record=tmp_path / "spot.mmrec")
    assert marked.report["payload_bits"] > 0
    j0, _ = _gltf_json_and_blob(src.read_bytes())
    j1, _ = _gltf_json_and_blob((tmp_path / "spot-marked.glb").read_bytes())
    assert j1["nodes"] == j0["nodes"] and j1["accessors"][0] == j0["accessors"][0]  # indices untouched
    found = api.extract(tmp_path / "spot-marked.glb", tmp_path / "spot.mmrec", key="k")
    assert found.detected and found.message == "GLB-ID"


@pytest.mark.parametrize("ext", [".glb", ".3mf"])
def test_damaged_glb_and_3mf_give_a_format_error(ext):
    from meshmark.plugins.io.document import parse_document

    seed = _glb_with_transforms_and_draco()[0] if ext == ".glb" else _3mf()
    rng = np.random.default_rng(1)
    for _ in range(150):
        b = bytearray(seed)
        for j in rng.integers(0, len(b), size=rng.integers(1, 6)):
            b[j] = rng.integers(0, 256)
        if rng.random() < 0.3:
            b = b[: rng.integers(0, len(b))]
        try:
            parse_document(bytes(b), ext)
        except MeshFormatError:
            pass


def test_glb_made_from_a_marked_obj_is_extracted(tmp_path):
    from conftest import shared_model
    from meshmark.plugins import api

    marked = api.embed(shared_model("spot.obj"), key="k", message="OBJ-ID", output=tmp_path / "spot-marked.obj",
                       record=tmp_path / "spot.mmrec")
    V, F, _ = read_mesh(tmp_path / "spot-marked.obj")
    glb = write_mesh(tmp_path / "exported.glb", V, F)  # a marked asset exported to glTF
    found = api.extract(glb, tmp_path / "spot.mmrec", key="k")
    assert marked.report["payload_bits"] > 0
    assert found.detected and found.message == "OBJ-ID"
