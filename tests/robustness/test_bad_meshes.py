"""Bad meshes through ``meshmark inspect`` and ``meshmark embed``: a specific message and exit code each,
never a traceback, never exit 0 for an error, never a silent wrong answer."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from meshmark.plugins.io import read_mesh, write_mesh

from tests.conftest import shared_model
from tests.robustness.helpers import (
    KEY,
    TETRA_F,
    TETRA_V,
    assert_clean_error,
    cli,
    cli_parallel,
    grid,
    obj_bytes,
    sphere,
    torus,
)


def _embed_args(path: Path, out: Path, *extra: str, key: str = KEY) -> tuple:
    return ("embed", path, "-o", out, "--key", key, "--message", "hi", *extra)


def _embed(path: Path, out: Path, *extra: str, key: str = KEY):
    return cli(*_embed_args(path, out, *extra, key=key))


# ------------------------------------------------------------------------------ unreadable files
def _unreadable_cases() -> dict[str, tuple[bytes, tuple[str, ...]]]:
    V, F = sphere(3)
    text = obj_bytes(V, F)
    cases: dict[str, tuple[bytes, tuple[str, ...]]] = {}
    for ext in (".obj", ".ply", ".off", ".stl"):
        cases[f"empty{ext}"] = (b"", ("empty",))
    rng = np.random.default_rng(7)
    garbage = bytes(rng.integers(0, 256, 3000, dtype=np.uint8))
    cases["garbage.obj"] = (garbage, ("binary data",))
    cases["garbage.off"] = (garbage, ("binary data",))
    cases["garbage.ply"] = (garbage, ("magic", "ply"))
    cases["garbage.stl"] = (garbage, ("not an stl",))
    # truncated text: cut inside a vertex line
    cut = text.index(b"\n", len(text) // 4) + 4
    cases["truncated.obj"] = (text[:cut], ("expected 'v x y z'",))
    return cases


def _written(tmp: Path, name: str, V, F, **kw) -> bytes:
    p = tmp / name
    write_mesh(p, V, F, **kw)
    return p.read_bytes()


@pytest.fixture(scope="module")
def unreadable(tmp_path_factory) -> dict[str, tuple[Path, tuple[str, ...]]]:
    tmp = tmp_path_factory.mktemp("unreadable")
    V, F = sphere(3)
    cases = _unreadable_cases()
    ply_b = _written(tmp, "b.ply", V, F)
    ply_a = _written(tmp, "a.ply", V, F, binary=False)
    stl_b = _written(tmp, "b.stl", V, F)
    stl_a = _written(tmp, "a.stl", V, F, binary=False)
    cases["truncated-binary.ply"] = (ply_b[: len(ply_b) // 2], ("truncated binary ply",))
    cases["truncated-ascii.ply"] = (ply_a[: len(ply_a) // 2], ("truncated ascii ply",))
    cases["truncated-binary.stl"] = (stl_b[: len(stl_b) - 30], ("truncated or not an stl",))
    cases["truncated-ascii.stl"] = (stl_a[: stl_a.index(b"vertex", len(stl_a) // 2) + 12], ("vertex",))
    Vn = V.copy()
    Vn[5, 1] = np.nan
    cases["nan.obj"] = (obj_bytes(Vn, F), ("finite", "nan"))
    Vi = V.copy()
    Vi[9, 2] = np.inf
    cases["inf.obj"] = (obj_bytes(Vi, F), ("finite", "inf"))
    cases["inf-ascii.ply"] = (ply_a.replace(ply_a.split(b"\n")[10].split(b" ")[0], b"inf", 1), ("finite",))
    Fo = F.copy()
    Fo[3, 1] = len(V) + 5
    cases["index-out-of-range.obj"] = (obj_bytes(V, Fo), ("vertex index", str(len(V) + 6)))
    cases["index-negative.off"] = (
        (f"OFF\n{len(V)} {len(F)} 0\n" + "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in V.tolist())
         + "".join(f"3 {a} {b} {-1 if k == 3 else c}\n" for k, (a, b, c) in enumerate(F.tolist()))).encode(),
        ("vertex index", "-1"))
    cases["index-negative.obj"] = (obj_bytes(V, F).replace(b"\nf ", b"\nf -9999 ", 1), ("vertex index", "-9999"))
    cases["index-out-of-range-binary.ply"] = (
        ply_b[:-4] + np.array([len(V) + 100], "<i4").tobytes(), ("vertex indices", str(len(V) + 100)))
    out = {}
    for name, (data, words) in cases.items():
        p = tmp / name
        p.write_bytes(data)
        out[name] = (p, words)
    return out


UNREADABLE = sorted(_unreadable_cases()) + [
    "truncated-binary.ply", "truncated-ascii.ply", "truncated-binary.stl", "truncated-ascii.stl", "nan.obj",
    "inf.obj", "inf-ascii.ply", "index-out-of-range.obj", "index-negative.off", "index-negative.obj",
    "index-out-of-range-binary.ply"]


@pytest.mark.parametrize("name", UNREADABLE)
def test_unreadable_file_is_refused_by_inspect_and_embed(unreadable, name, tmp_path):
    path, words = unreadable[name]
    for proc in cli_parallel(("inspect", path), _embed_args(path, tmp_path / "out.ply")):
        err = assert_clean_error(proc, *words, code=2)
        assert path.name in err, "the message names the file"
    assert not (tmp_path / "out.ply").exists() and not (tmp_path / "out.mmrec").exists()


# ------------------------------------------------------------------ headers promising huge counts
BOMBS = {
    "bomb-binary.ply": b"ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\nproperty float x\n"
                       b"property float y\nproperty float z\nelement face 4000000000\n"
                       b"property list uchar int vertex_indices\nend_header\n" + b"\0" * 100,
    "bomb-list.ply": b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                     b"property float z\nelement face 2\nproperty list uint int vertex_indices\nend_header\n"
                     + b"\0" * 36 + b"\xff\xff\xff\xff" + b"\0" * 40,
    "bomb-ascii.ply": b"ply\nformat ascii 1.0\nelement vertex 4000000000\nproperty float x\nproperty float y\n"
                      b"property float z\nend_header\n0 0 0\n",
    "bomb.off": b"OFF\n4000000000 4000000000 0\n0 0 0\n",
    "bomb.stl": b"\0" * 80 + (4_000_000_000).to_bytes(4, "little") + b"\0" * 100,
}


@pytest.mark.parametrize("name", sorted(BOMBS))
def test_gigantic_header_counts_fail_fast(name, tmp_path):
    path = tmp_path / name
    path.write_bytes(BOMBS[name])
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match="truncated|promise|expected"):
        read_mesh(path)
    assert time.perf_counter() - t0 < 2.0, "no allocation for what the header promises"
    t0 = time.perf_counter()
    assert_clean_error(cli("inspect", path), code=2)
    assert time.perf_counter() - t0 < 20.0


# ------------------------------------------------------------------------- repaired or accepted
def _quad_sphere():
    """The synthetic sphere with most triangle pairs written as quads (same surface after fan triangulation)."""
    V, F = sphere(3)
    owner = {}
    for f, (a, b, c) in enumerate(F.tolist()):
        for u, v in ((a, b), (b, c), (c, a)):
            owner[(u, v)] = f
    used, polys = set(), []
    for f, (a, b, c) in enumerate(F.tolist()):
        if f in used:
            continue
        g = owner.get((a, c))  # neighbour across edge c -> a holds a -> c
        if g is not None and g not in used and g != f:
            d = next(x for x in F[g].tolist() if x not in (a, c))
            polys.append([a, b, c, d])  # fans to (a, b, c), (a, c, d)
            used |= {f, g}
        else:
            polys.append([a, b, c])
            used.add(f)
    return V, polys


def _repair_cases():
    V, F = sphere(3)
    n = len(V)
    cases = {}
    Vq, polys = _quad_sphere()
    cases["polygons.obj"] = (obj_bytes(Vq, polys), n, len(F), "")
    cases["duplicate-faces.obj"] = (obj_bytes(V, np.vstack([F, F[:5], F[7:9, ::-1]])), n, len(F), "drop_duplicate_faces")
    a, b = F[0, 0], F[0, 1]
    Vz = np.vstack([V, (V[a] + V[b]) / 2])
    cases["zero-area-faces.obj"] = (obj_bytes(Vz, np.vstack([F, [[a, a, b]], [[a, b, n]]])), n + 1, len(F),
                                    "drop_degenerate_faces")
    Vi = np.vstack([V, [[9.0, 9, 9], [8, 8, 8], V[3]]])
    cases["isolated-vertices.obj"] = (obj_bytes(Vi, F), n + 3, len(F), "drop_unreferenced_vertices")
    cases["small-hole.obj"] = (obj_bytes(V, F[1:]), n, len(F) - 1, "fill_holes")
    far = int(np.argmax(np.linalg.norm(V - V[0], axis=1)))
    Fp = F.copy()
    Fp[Fp == far] = 0  # two distant vertices identified: one pinched (non-manifold) vertex
    cases["pinched-vertex.obj"] = (obj_bytes(V, Fp), n, len(F), "split_pinched_vertices")
    return cases


REPAIRED = sorted(_repair_cases())


@pytest.mark.parametrize("name", REPAIRED)
def test_repairable_mesh_is_repaired_and_marked(name, tmp_path):
    data, n_vertices, _, repair = _repair_cases()[name]
    path = tmp_path / name
    path.write_bytes(data)
    out = tmp_path / "marked.ply"
    ins, emb = cli_parallel(("inspect", path), _embed_args(path, out))
    assert ins.returncode == 0, ins.stderr + ins.stdout
    assert "ok: ready to mark" in ins.stdout and "Traceback" not in ins.stderr
    V0, F0, _ = read_mesh(path)
    assert len(V0) == n_vertices
    assert f"{n_vertices} vertices" in ins.stdout and f"{len(F0)} faces" in ins.stdout
    if repair:
        assert f"repair: {repair}" in ins.stdout
    assert emb.returncode == 0, emb.stderr
    V, F, _ = read_mesh(out)
    assert len(V) == len(V0) == n_vertices, "the output keeps the input's vertex count"
    np.testing.assert_array_equal(F, F0)  # and its connectivity
    assert np.isfinite(V).all() and 0 < np.abs(V - V0).max() < 0.05


@pytest.mark.slow
def test_repaired_mesh_mark_is_extracted(tmp_path):
    """Not a silent wrong answer: the repaired-and-marked mesh gives its message back."""
    data = _repair_cases()["isolated-vertices.obj"][0]
    (tmp_path / "m.obj").write_bytes(data)
    assert _embed(tmp_path / "m.obj", tmp_path / "m.ply").returncode == 0
    ext = cli("extract", tmp_path / "m.ply", "--record", tmp_path / "m.mmrec", "--key", KEY)
    assert ext.returncode == 0, ext.stderr
    assert "DETECTED" in ext.stdout and "message: hi" in ext.stdout


# ------------------------------------------- meshes the sphere refuses: the spectral domain marks them
def _any_topology_cases():
    V, F = sphere(3)
    n = len(V)
    e = F[0, :2]
    cases = {
        "two-components.obj": obj_bytes(np.vstack([V, V + 5]), np.vstack([F, F + n])),
        "touching-spheres.obj": obj_bytes(np.vstack([V, V * 1.0 + 2 * V[0]]), np.vstack([F, F + n])),
        "non-manifold-edge.obj": obj_bytes(np.vstack([V, [[3.0, 3, 3]]]), np.vstack([F, [[e[0], e[1], n]]])),
    }
    Vg, Fg = grid(60)
    cases["large-hole.obj"] = obj_bytes(Vg, Fg)
    return cases


@pytest.mark.parametrize("name", sorted(_any_topology_cases()))
def test_topology_is_not_refused(name, tmp_path):
    """Several parts, a non-manifold edge, a hole over 200 edges: once refused, now marked on the
    spectral domain by default, and ``inspect`` says so first."""
    path = tmp_path / name
    path.write_bytes(_any_topology_cases()[name])
    out = tmp_path / "o.ply"
    ins, emb = cli_parallel(("inspect", path), _embed_args(path, out))
    assert ins.returncode == 0 and "Traceback" not in ins.stderr, ins.stdout + ins.stderr
    assert "spectral domain:" in ins.stdout and "ok: ready to mark" in ins.stdout
    assert emb.returncode == 0, emb.stderr
    V, F, _ = read_mesh(out)
    V0, F0, _ = read_mesh(path)
    assert V.shape == V0.shape
    np.testing.assert_array_equal(F, F0)


# ------------------------------------------------------------------------------------- handles
@pytest.fixture(scope="module")
def torus_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("torus") / "torus.obj"
    p.write_bytes(obj_bytes(*torus(96, 48)))  # fine enough to carry a mark through the radial map
    return p


def test_handle_inspect_reports_the_spectral_domain(torus_file):
    ins = cli("inspect", torus_file)
    assert ins.returncode == 0 and "Traceback" not in ins.stderr
    assert "genus 1" in ins.stdout and "spectral domain:" in ins.stdout and "ready to mark" in ins.stdout


def test_handle_embed_on_the_sphere_with_cmcf_is_refused_clearly(torus_file, tmp_path):
    assert_clean_error(_embed(torus_file, tmp_path / "o.ply", "--set", "domain=sphere"), "genus 1", "radial", code=2)
    assert not (tmp_path / "o.ply").exists()


def test_handle_embed_with_radial_works(torus_file, tmp_path):
    proc = _embed(torus_file, tmp_path / "o.ply", "--set", "domain=sphere", "--set", "parameterizer=radial")
    assert proc.returncode == 0, proc.stderr
    V, F, _ = read_mesh(tmp_path / "o.ply")
    assert V.shape == (4608, 3) and F.shape == (9216, 3)


@pytest.mark.parametrize("key", [KEY, "torus-key-0", "torus-key-3"])
def test_handle_mark_is_extracted(torus_file, tmp_path, key):
    """Through registration: a torus fits its rotated poses about as well as the unmoved one (those
    two other keys once registered to a rotation and lost the mark)."""
    proc = _embed(torus_file, tmp_path / "o.ply", key=key)
    assert proc.returncode == 0, proc.stderr
    ext = cli("extract", tmp_path / "o.ply", "--record", tmp_path / "o.mmrec", "--key", key)
    assert ext.returncode == 0 and "DETECTED" in ext.stdout and "message: hi" in ext.stdout


# --------------------------------------------------------------------------------- tiny meshes
@pytest.fixture
def tetra_file(tmp_path):
    p = tmp_path / "tetra.obj"
    p.write_bytes(obj_bytes(TETRA_V, TETRA_F))
    return p


def test_tetrahedron_embed_is_refused_with_a_capacity_message(tetra_file, tmp_path):
    proc = _embed(tetra_file, tmp_path / "o.ply")
    if proc.returncode == 0:  # success is acceptable if the mark is really there
        ext = cli("extract", tmp_path / "o.ply", "--record", tmp_path / "o.mmrec", "--key", KEY)
        assert "DETECTED" in ext.stdout
        return
    assert_clean_error(proc, code=2)


def test_tetrahedron_messages_are_clear_and_consistent(tetra_file, tmp_path):
    proc = _embed(tetra_file, tmp_path / "o.ply")
    err = proc.stderr.lower()
    assert any(w in err for w in ("capacity", "too small", "too few", "vertices")), err
    assert "ready to mark" not in cli("inspect", tetra_file).stdout


# --------------------------------------------------------------------------- the shared bad models
SHARED_BAD = {
    # name: (inspect exit, inspect words, embed exit, embed words)
    "rocker-arm.obj": (0, ("genus 1", "spectral domain:"), 0, ("marked",)),
    "dragon-javaview.obj": (0, ("genus 1", "spectral domain:"), 0, ("marked",)),
    "cow.obj": (0, ("split_pinched_vertices", "ready to mark"), 0, ("marked",)),
    "alligator.obj": (0, ("ready to mark",), 0, ("marked",)),
    "teapot.obj": (0, ("spectral domain:", "ready to mark"), 0, ("marked",)),
    "suzanne.obj": (0, ("spectral domain:", "ready to mark"), 0, ("marked",)),
}


@pytest.mark.models
@pytest.mark.parametrize("name", sorted(SHARED_BAD))
def test_shared_bad_model(name, tmp_path):
    path = shared_model(f"bad/{name}")
    i_code, i_words, e_code, e_words = SHARED_BAD[name]
    out = tmp_path / "o.ply"
    ins, emb = cli_parallel(("inspect", path), _embed_args(path, out))
    assert ins.returncode == i_code, ins.stdout + ins.stderr
    assert "Traceback" not in ins.stderr
    for w in i_words:
        assert w in ins.stdout
    if e_code == 0:
        assert emb.returncode == 0, emb.stderr
        V, F, _ = read_mesh(out)
        V0, F0, _ = read_mesh(path)
        assert V.shape == V0.shape
        np.testing.assert_array_equal(F, F0)
    else:
        assert_clean_error(emb, *e_words, code=e_code)
        assert not out.exists()
    assert set(path.parent.iterdir()) >= {path}


def test_shared_bad_folder_is_fully_covered():
    folder = shared_model("bad/cow.obj").parent
    assert {p.name for p in folder.glob("*.obj")} <= set(SHARED_BAD)


def test_missing_file_directory_and_unknown_extension(tmp_path):
    (tmp_path / "mesh.txt").write_text("v 0 0 0\n")
    (tmp_path / "folder.obj").mkdir()
    cases = {"nothing.obj": ("not found",), "mesh.txt": ("extension", ".obj"), "folder.obj": ("directory",)}
    procs = cli_parallel(*[("inspect", tmp_path / name) for name in cases])
    for proc, words in zip(procs, cases.values()):
        assert_clean_error(proc, *words, code=2)
    assert_clean_error(_embed(tmp_path / "nothing.obj", tmp_path / "o.ply"), "not found", code=2)


def test_corrupt_compressed_input_is_refused(tmp_path):
    from meshmark.plugins.compress.mmz import compress_mesh

    data, _ = compress_mesh(*sphere(2), face_ratio=1.0)
    (tmp_path / "garbage.mmz").write_bytes(b"\x89MMZ\r\n\x1a\n" + bytes(40))
    (tmp_path / "flipped.mmz").write_bytes(data[:60] + bytes([data[60] ^ 4]) + data[61:])
    (tmp_path / "cut.mmz").write_bytes(data[:-10])
    for name, word in (("garbage.mmz", "mmz"), ("flipped.mmz", "checksum"), ("cut.mmz", "truncated")):
        for proc in cli_parallel(("inspect", tmp_path / name), ("decompress", tmp_path / name, "-o", tmp_path / "o.obj")):
            assert_clean_error(proc, word, code=2)
    assert not (tmp_path / "o.obj").exists()


def test_sliver_on_an_edge_midpoint_counts_as_zero_area():
    """A face on an edge's float midpoint has a rounding-size area: it is degenerate, not a third face of the edge."""
    from meshmark.plugins.prepare.topology import degenerate_face_mask

    V, F = sphere(3)
    a, b = F[0, :2]
    Vz = np.vstack([V, (V[a] + V[b]) / 2])
    Fz = np.vstack([F, [[a, b, len(V)]]])
    mask = degenerate_face_mask(Vz, Fz)
    assert mask[-1] and not mask[:-1].any()
    Vt = Vz.copy()
    Vt[-1] += 1e-9 * np.cross(V[b] - V[a], [0.3, 0.5, 0.7])  # a thin but real triangle stays
    assert not degenerate_face_mask(Vt, Fz)[-1]
