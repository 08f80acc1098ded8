"""Bad input to the mesh readers, and the safety of the writers (plugins.io)."""

from __future__ import annotations

import os
import pickle
import struct
import time

import meshmark.plugins.io.dispatch as dispatch
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from meshmark.plugins.io import MeshFormatError, read_mesh, synthetic_shape, write_mesh

QUAD_OBJ = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3\nf 1 3 4\n"


def _write(tmp_path, name, content):
    p = tmp_path / name
    p.write_bytes(content if isinstance(content, bytes) else content.encode())
    return p


def _error(path) -> MeshFormatError:
    with pytest.raises(MeshFormatError) as info:
        read_mesh(path)
    err = info.value
    assert isinstance(err, ValueError)
    assert err.path == str(path)
    assert str(err).startswith(str(path))
    return err


# ---------------------------------------------------------------- paths and extensions


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(FileNotFoundError, match="mesh file not found.*nope.obj"):
        read_mesh(tmp_path / "nope.obj")
    d = tmp_path / "folder.ply"
    d.mkdir()
    with pytest.raises(FileNotFoundError, match="got a directory.*folder.ply"):
        read_mesh(d)


def test_unknown_extension_lists_supported(tmp_path):
    p = _write(tmp_path, "mesh.xyz", "x")
    err = _error(p)
    assert "expected a mesh file extension among .obj, .off, .ply, .stl" in err.message
    assert "'.xyz'" in err.message
    err = _error(_write(tmp_path, "noext", "x"))
    assert "got no extension" in err.message


@pytest.mark.parametrize("ext", ["obj", "ply", "off", "stl"])
def test_empty_file(tmp_path, ext):
    err = _error(_write(tmp_path, f"e.{ext}", b""))
    assert "empty file" in err.message


def test_comment_only_files(tmp_path):
    assert "expected vertex ('v x y z') lines" in _error(_write(tmp_path, "c.obj", "# nothing\n\n")).message
    assert "only comments" in _error(_write(tmp_path, "c.off", "# nothing\n")).message


# ---------------------------------------------------------------- OBJ


def test_obj_errors_with_line_numbers(tmp_path):
    cases = {
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n": (4, "expected vertex index in 1..3", "got 9"),
        "v 0 0 0\nv 1 0 0\nv 0 1 0\n# c\nf -4 1 2\n": (5, "got -4 (resolves to 0)", ""),
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n": (4, "at least 3 vertices, got 2", ""),
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n": (4, "1-based or negative vertex index, got 0", ""),
        "v 0 0 0\nv 1 x 0\n": (2, "expected a number (vertex coordinate), got 'x'", ""),
        "v 0 0 0\nv 1 0\n": (2, "expected 'v x y z', got 2 coordinate(s)", ""),
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3.5\n": (4, "expected a 64-bit integer (face vertex index), got '3.5'", ""),
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 /2 3\n": (4, "expected a vertex index before '/'", ""),
        "v 0 0 0\nv 1 nan 0\nv 0 1 0\nf 1 2 3\n": (2, "expected finite coordinates", "nan"),
        "v 0 0 0\nv 1 0 0\nv 0 1 inf\nf 1 2 3\n": (3, "expected finite coordinates", "inf"),
        "v 0 0 0\nf\n": (2, "expected coordinates or corners after 'f'", ""),
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99999999999999999999\n": (4, "expected a 64-bit integer", "9999"),
    }
    for i, (text, (line, msg, extra)) in enumerate(cases.items()):
        err = _error(_write(tmp_path, f"bad{i}.obj", text))
        assert err.line == line, (text, str(err))
        assert msg in err.message and extra in err.message, (text, str(err))
        assert f":{line}: " in str(err)


@pytest.mark.parametrize(
    "ext,expected",
    [("obj", "expected a text OBJ file, found binary data"), ("off", "expected a text OFF file, found binary"),
     ("ply", "expected the magic line 'ply'"), ("stl", "expected a binary STL of 84 + 50 * ")],
)
def test_binary_garbage(tmp_path, ext, expected):
    rng = np.random.default_rng(0)
    err = _error(_write(tmp_path, f"g.{ext}", rng.bytes(2000) + b"\x00"))
    assert expected in err.message


# ---------------------------------------------------------------- PLY


def _ply(fmt, nv, nf, extra=b""):
    return (f"ply\nformat {fmt} 1.0\nelement vertex {nv}\nproperty float x\nproperty float y\nproperty float z\n"
            f"element face {nf}\nproperty list uchar int vertex_indices\n").encode() + extra + b"end_header\n"


def _tri_ply(fmt="binary_little_endian", V=None, F=None):
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], "<f4") if V is None else V
    F = np.array([[0, 1, 2]]) if F is None else F
    rec = np.zeros(len(F), dtype=[("n", "u1"), ("i", "<i4", (F.shape[1],))])
    rec["n"], rec["i"] = F.shape[1], F
    return _ply(fmt, len(V), len(F)) + V.astype("<f4").tobytes() + rec.tobytes()


def test_ply_truncated_binary(tmp_path):
    data = _tri_ply()
    err = _error(_write(tmp_path, "t.ply", data[:-5]))
    assert "truncated binary PLY" in err.message
    assert "the header promises 1 face records" in err.message
    err = _error(_write(tmp_path, "t2.ply", data[: len(_ply("binary_little_endian", 3, 1)) + 20]))
    assert "truncated binary PLY" in err.message


def test_ply_huge_list_length_fails_fast(tmp_path):
    head = (b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
            b"property float z\nelement face 1\nproperty list uint int vertex_indices\nend_header\n")
    body = np.zeros(9, "<f4").tobytes() + struct.pack("<I", 2**32 - 1) + struct.pack("<3i", 0, 1, 2)
    start = time.perf_counter()
    err = _error(_write(tmp_path, "list.ply", head + body))
    assert time.perf_counter() - start < 2.0
    assert "the header promises 1 face records, the file ends inside face record 0" in err.message


@pytest.mark.parametrize("fmt", ["binary_little_endian", "binary_big_endian", "ascii"])
def test_ply_allocation_bomb_fails_fast(tmp_path, fmt):
    p = _write(tmp_path, "bomb.ply", _ply(fmt, 3, 10**12) + b"\0" * 64 if fmt != "ascii" else
               _ply(fmt, 3, 10**12) + b"0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    start = time.perf_counter()
    err = _error(p)
    assert time.perf_counter() - start < 2.0  # nothing of 10**12 size is allocated
    assert "truncated" in err.message and "1000000000000 face" in err.message


def test_ply_header_errors(tmp_path):
    cases = [
        (b"plyx\n", "expected the magic line 'ply'", 1),
        (b"ply\nformat ascii 1.0\nelement vertex 3\n", "expected 'end_header'", None),
        (b"ply\nformat binary_middle_endian 1.0\nend_header\n", "expected 'format' one of ascii", 2),
        (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float128 x\nend_header\n", "property <type>", 4),
        (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n0 0\n",
         "expected vertex property 'z'", 3),
        (b"ply\nformat ascii 1.0\nelement vertex three\nend_header\n", "element <name> <count>", 3),
        (b"ply\nformat ascii 1.0\nelement face 1\nproperty list uchar int idx\nend_header\n",
         "expected a 'vertex' element", None),
        (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\n"
         b"element face 1\nproperty list uchar int corners\nend_header\n0 0 0\n3 0 0 0\n",
         "expected a face list property 'vertex_indices' or 'vertex_index'", 7),
        (b"ply\nelement vertex 1\nend_header\n", "expected a 'format' line", None),
        (b"ply\nformat ascii 1.0\nbogus line\nend_header\n", "expected a PLY header keyword", 3),
    ]
    for i, (data, msg, line) in enumerate(cases):
        err = _error(_write(tmp_path, f"h{i}.ply", data))
        assert msg in err.message, (data, str(err))
        assert err.line == line, (data, str(err))


def test_ply_content_errors(tmp_path):
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], "<f4")
    err = _error(_write(tmp_path, "oor.ply", _tri_ply(F=np.array([[0, 1, 3]]))))
    assert "expected vertex indices in 0..2 (0-based), face 0 refers to vertex 3" in err.message
    err = _error(_write(tmp_path, "neg.ply", _tri_ply(F=np.array([[0, -1, 2]]))))
    assert "refers to vertex -1" in err.message
    err = _error(_write(tmp_path, "two.ply", _tri_ply(F=np.array([[0, 1]]))))
    assert "at least 3 vertices, face 0 has 2" in err.message
    Vn = V.copy()
    Vn[1, 2] = np.nan
    err = _error(_write(tmp_path, "nan.ply", _tri_ply(V=Vn)))
    assert "expected finite coordinates, vertex 1" in err.message
    # ASCII: line numbers are known
    head = _ply("ascii", 3, 1)
    err = _error(_write(tmp_path, "a1.ply", head + b"0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n"))
    assert err.line == 13 and "refers to vertex 7" in err.message
    err = _error(_write(tmp_path, "a2.ply", head + b"0 0 0\n1 zero 0\n0 1 0\n3 0 1 2\n"))
    assert err.line == 11 and "got 'zero'" in err.message
    err = _error(_write(tmp_path, "a3.ply", head + b"0 0 0\n1 0 0\n0 1 inf\n3 0 1 2\n"))
    assert err.line == 12 and "finite" in err.message
    err = _error(_write(tmp_path, "a4.ply", head + b"0 0 0\n1 0 0\n0 1 0\n2 0 1\n"))
    assert err.line == 13 and "at least 3 vertices" in err.message
    err = _error(_write(tmp_path, "a5.ply", head + b"0 0 0\n1 0 0\n0 1 0\n3 0 1\n"))
    assert err.line == 13 and "expected 3 vertex indices after the list length, got 2" in err.message
    err = _error(_write(tmp_path, "a6.ply", head + b"0 0 0\n1 0 0\n"))
    assert "truncated ASCII PLY" in err.message
    err = _error(_write(tmp_path, "a7.ply", head + b"0 0 0\n1 0 0\x00\x00\n"))
    assert "binary bytes" in err.message


# ---------------------------------------------------------------- OFF


def test_off_errors(tmp_path):
    cases = {
        "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n": (6, "expected vertex index in 0..2, got 3"),
        "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 -1 2\n": (6, "expected vertex index in 0..2, got -1"),
        "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n2 0 1\n": (6, "at least 3 vertices, got 2"),
        "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n4 0 1 2\n": (6, "expected 4 vertex indices, got 3"),
        "OFF\n3 1 0\n0 0 0\n1 nan 0\n0 1 0\n3 0 1 2\n": (4, "expected finite coordinates"),
        "OFF\n3 1 0\n0 0 0\n1 0\n0 1 0\n3 0 1 2\n": (4, "expected 'x y z' for vertex 1, got 2"),
        "OFF\n3 2 0\n# c\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n": (7, "truncated OFF: the counts promise 3 vertex and 2"),
        "OFF\nthree 1 0\n": (2, "expected integer counts"),
        "4OFF\n3 1 0\n": (1, "n-dimensional OFF is not supported"),
        "OFF BINARY\n": (1, "binary OFF is not supported"),
        "PLY\n3 1 0\n": (1, "expected the keyword 'OFF' or the counts"),
        "OFF\n": (1, "expected the counts line 'nv nf ne' after 'OFF'"),
    }
    for i, (text, (line, msg)) in enumerate(cases.items()):
        err = _error(_write(tmp_path, f"bad{i}.off", text))
        assert msg in err.message, (text, str(err))
        assert err.line == line, (text, str(err))


# ---------------------------------------------------------------- STL


def _bin_stl(n_claimed, n_records, values=None):
    rec = np.zeros(n_records, dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    rec["v"] = np.arange(9, dtype=np.float32).reshape(3, 3) if values is None else values
    return b"solid binary".ljust(80, b" ") + struct.pack("<I", n_claimed) + rec.tobytes()


def test_stl_truncated_and_garbage(tmp_path):
    err = _error(_write(tmp_path, "t.stl", _bin_stl(10, 9)))
    # starts with 'solid' but is binary: the size rule decides, and the message gives both sizes
    assert "expected a binary STL of 84 + 50 * 10 = 584 bytes" in err.message
    assert "got 534 bytes of binary data" in err.message
    err = _error(_write(tmp_path, "t2.stl", _bin_stl(10, 9)[5:].rjust(84 + 450 + 5 - 5, b"\x01")))
    assert "expected a binary STL of 84 + 50 * " in err.message
    err = _error(_write(tmp_path, "bomb.stl", b"\x01" * 80 + struct.pack("<I", 2**32 - 1) + b"\0" * 100))
    assert f"84 + 50 * {2**32 - 1}" in err.message and "truncated or not an STL" in err.message
    err = _error(_write(tmp_path, "short.stl", b"xyz"))
    assert "expected an STL file" in err.message
    err = _error(_write(tmp_path, "nan.stl", _bin_stl(1, 1, np.full((3, 3), np.nan, np.float32))))
    assert "facet 0 has NaN or infinite" in err.message


def test_stl_ascii_errors(tmp_path):
    good = "solid s\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\nendloop\nendfacet\n"
    err = _error(_write(tmp_path, "a.stl", good.replace("vertex 1 0 0", "vertex 1 zero 0")))
    assert err.line == 5 and "got 'zero'" in err.message
    err = _error(_write(tmp_path, "b.stl", good.replace("vertex 1 0 0", "vertex 1 0")))
    assert err.line == 5 and "expected 'vertex x y z'" in err.message
    err = _error(_write(tmp_path, "c.stl", good.replace("vertex 0 1 0\n", "")))
    assert "3 vertices per 'outer loop'" in err.message
    err = _error(_write(tmp_path, "d.stl", good.replace("vertex 0 1 0", "vertex 0 1 inf")))
    assert err.line == 6 and "finite" in err.message
    err = _error(_write(tmp_path, "e.stl", "solid empty\nendsolid empty\n"))
    assert "found none" in err.message


# ---------------------------------------------------------------- fuzz: never a raw exception


@pytest.mark.parametrize("ext,binary", [("obj", None), ("off", None), ("ply", True), ("ply", False),
                                        ("stl", True), ("stl", False)])
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_fuzz_damaged_files_raise_mesh_format_error(tmp_path, ext, binary, data):
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    F = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])
    good = tmp_path / f"good.{ext}"
    if not good.exists():
        write_mesh(good, V, F, binary=binary)
    raw = bytearray(good.read_bytes())
    cut = data.draw(st.integers(0, len(raw)))
    damaged = raw[:cut]
    for _ in range(data.draw(st.integers(0, 3))):
        if damaged:
            damaged[data.draw(st.integers(0, len(damaged) - 1))] = data.draw(st.integers(0, 255))
    p = tmp_path / f"bad.{ext}"
    p.write_bytes(bytes(damaged))
    try:
        V2, F2, _ = read_mesh(p)
    except MeshFormatError:
        return
    assert V2.dtype == np.float64 and F2.dtype == np.int64 and np.isfinite(V2).all()
    assert F2.size == 0 or (F2.min() >= 0 and F2.max() < V2.shape[0])


def test_error_is_picklable(tmp_path):
    err = _error(_write(tmp_path, "p.obj", "v 0 0 0\nf 1 2 3\n"))
    again = pickle.loads(pickle.dumps(err))
    assert (again.path, again.line, again.message, str(again)) == (err.path, err.line, err.message, str(err))


# ---------------------------------------------------------------- writing safely


def test_refuses_overwrite_without_force(tmp_path, tetrahedron):
    V, F = tetrahedron
    p = tmp_path / "t.ply"
    write_mesh(p, V, F)
    before = p.read_bytes()
    with pytest.raises(FileExistsError, match="refusing to overwrite existing file.*force=True"):
        write_mesh(p, V * 2, F)
    assert p.read_bytes() == before
    write_mesh(p, V * 2, F, force=True)
    assert np.array_equal(read_mesh(p)[0], V * 2)


def test_protected_input_never_overwritten(tmp_path, tetrahedron):
    V, F = tetrahedron
    p = tmp_path / "input.obj"
    write_mesh(p, V, F)
    before = p.read_bytes()
    with pytest.raises(FileExistsError, match="it is an input of this run"):
        write_mesh(p, V * 2, F, force=True, protect=[str(p)])
    with pytest.raises(FileExistsError, match="input of this run"):
        write_mesh(tmp_path / "." / "input.obj", V, F, force=True, protect=[p])
    assert p.read_bytes() == before


def test_write_into_missing_folder_or_onto_directory(tmp_path, tetrahedron):
    V, F = tetrahedron
    with pytest.raises(FileNotFoundError, match="does not exist"):
        write_mesh(tmp_path / "no" / "t.obj", V, F)
    (tmp_path / "d.obj").mkdir()
    with pytest.raises(FileExistsError, match="directory"):
        write_mesh(tmp_path / "d.obj", V, F, force=True)


def test_atomic_write_leaves_nothing_on_failure(tmp_path, monkeypatch):
    V, F = synthetic_shape(level=2)

    def broken(fh, V, F, *, binary=True):
        fh.write(b"ply\npartial")
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(dispatch, "write_ply", broken)
    with pytest.raises(RuntimeError, match="disk on fire"):
        write_mesh(tmp_path / "new.ply", V, F)
    assert os.listdir(tmp_path) == []
    # an existing file survives a failed forced rewrite untouched
    good = tmp_path / "keep.obj"
    write_mesh(good, V, F)
    before = good.read_bytes()
    monkeypatch.setattr(dispatch, "write_obj", lambda fh, V, F: (fh.write(b"v 1"), 1 / 0))
    with pytest.raises(ZeroDivisionError):
        write_mesh(good, V, F, force=True)
    assert good.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["keep.obj"]


def test_written_file_has_ordinary_permissions(tmp_path, tetrahedron):
    # the temporary file is created 0600; the result gets the usual 0666 & ~umask
    mask = os.umask(0o022)
    try:
        p = write_mesh(tmp_path / "perm.off", *tetrahedron)
    finally:
        os.umask(mask)
    assert p.stat().st_mode & 0o777 == 0o644
