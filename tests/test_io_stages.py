"""The io.* stages, called directly as plain functions with a hand-built StageContext."""

from __future__ import annotations

import inspect
from pathlib import Path

import numpy as np
import pytest
from meshmark.flow import Emit, StageContext
from meshmark.flow.stage import STAGE_ATTR
from meshmark.plugins.io import read_mesh, synthetic_shape, write_mesh
from meshmark.plugins.io.stages import read_meshes, synthetic, write
from meshmark.plugins.mesh import Mesh


@pytest.fixture
def files(tmp_path, tetrahedron, octahedron):
    src = tmp_path / "in"
    (src / "a").mkdir(parents=True)
    write_mesh(src / "tet.obj", *tetrahedron)
    write_mesh(src / "oct.ply", *octahedron)
    write_mesh(src / "a" / "tet.off", *tetrahedron)
    return src


def test_stage_specs():
    specs = {getattr(f, STAGE_ATTR)[0].id: getattr(f, STAGE_ATTR)[0] for f in (read_meshes, synthetic, write)}
    assert set(specs) == {"io.read:default", "io.synthetic:default", "io.write:default"}
    assert specs["io.read:default"].source and specs["io.synthetic:default"].source
    assert specs["io.write:default"].inputs == ("mesh",)
    assert specs["io.read:default"].wants_context and "paths" in specs["io.read:default"].params
    assert specs["io.read:default"].params["paths"].required


def test_read_yields_one_at_a_time_with_globs_and_unique_keys(files, tmp_path):
    ctx = StageContext(node="n", run_dir=tmp_path / "run", pipeline_dir=files)
    gen = read_meshes(paths=["*.obj", "*.ply", "a/*.off"], context=ctx)
    assert inspect.isgenerator(gen)
    first = next(gen)
    assert isinstance(first, Emit) and first.key == "tet"
    assert first.value.name == "tet" and first.value.meta["format"] == "obj"
    assert Path(first.value.path) == files / "tet.obj"
    rest = list(gen)
    assert [e.key for e in rest] == ["oct", "tet-2"]
    assert rest[1].value.name == "tet" and rest[1].value.meta["format"] == "off"
    assert rest[0].value.meta["encoding"] == "binary_little_endian"


def test_read_plain_relative_path_and_errors(files, tmp_path):
    ctx = StageContext(node="reader", run_dir=tmp_path, pipeline_dir=files)
    (e,) = list(read_meshes(paths=["oct.ply"], context=ctx))
    assert e.value.n_faces == 8
    with pytest.raises(FileNotFoundError, match=r"node 'reader': pattern 'nothing\*.obj' matched no files"):
        list(read_meshes(paths=["tet.obj", "nothing*.obj"], context=ctx))
    with pytest.raises(FileNotFoundError, match="missing.obj"):
        list(read_meshes(paths=["missing.obj"], context=ctx))
    with pytest.raises(ValueError, match="at least one path"):
        list(read_meshes(paths=[], context=ctx))


def test_read_reports_warnings(tmp_path):
    p = tmp_path / "quad.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n")
    ctx = StageContext(node="n", run_dir=tmp_path)
    (e,) = list(read_meshes(paths=[str(p)], context=ctx))
    assert ctx.messages == ["quad.obj: triangulated 1 polygons"]
    assert e.value.meta["read_warnings"] == ["triangulated 1 polygons"]


def test_synthetic_stage(tmp_path):
    (one,) = list(synthetic(level=2))
    assert one.key == "synthetic" and one.value.name == "synthetic"
    V, F = synthetic_shape(level=2)
    assert np.array_equal(one.value.V, V) and np.array_equal(one.value.F, F)
    many = list(synthetic(count=3, level=1, seed=4))
    assert [e.key for e in many] == ["synthetic-0", "synthetic-1", "synthetic-2"]
    assert np.array_equal(many[1].value.V, synthetic_shape(level=1, seed=5)[0])
    with pytest.raises(ValueError, match="count must be an int >= 1"):
        list(synthetic(count=0))


def test_write_stage_templates_sandbox_and_force(tmp_path, tetrahedron):
    mesh = Mesh(*tetrahedron, name="tet")
    run = tmp_path / "run"
    run.mkdir()
    ctx = StageContext(node="w", key="tet/noise=0.1", run_dir=run)
    out = write(mesh, context=ctx)
    assert out.meta["written"] == str(run / "tet.ply") and mesh.meta == {}
    V, F, info = read_mesh(run / "tet.ply")
    assert np.array_equal(V, mesh.V) and info["encoding"] == "binary_little_endian"
    out = write(mesh, path="meshes/{key}.obj", context=ctx)
    assert Path(out.meta["written"]) == run / "meshes" / "tet_noise=0.1.obj"
    write(mesh, path="{name}-ascii.ply", binary=False, context=ctx)
    assert read_mesh(run / "tet-ascii.ply")[2]["encoding"] == "ascii"
    with pytest.raises(FileExistsError, match="force=True"):
        write(mesh, context=ctx)
    forced = StageContext(node="w", key="tet", run_dir=run, force=True)
    write(mesh.replace(V=mesh.V * 2), context=forced)
    assert np.array_equal(read_mesh(run / "tet.ply")[0], mesh.V * 2)
    with pytest.raises(PermissionError, match="leaves the run folder"):
        write(mesh, path="../{name}.ply", context=ctx)
    with pytest.raises(PermissionError, match="may not write"):
        write(mesh, path=str(tmp_path / "abs.ply"), context=ctx)
    with pytest.raises(ValueError, match=r"may use only \{name\} and \{key\}"):
        write(mesh, path="{nam}.ply", context=ctx)
    with pytest.raises(ValueError, match="expected a path ending in"):
        write(mesh, path="{name}.vtk", context=ctx)


def test_write_stage_never_overwrites_its_input(tmp_path, tetrahedron):
    run = tmp_path / "run"
    run.mkdir()
    src = run / "tet.ply"
    write_mesh(src, *tetrahedron)
    mesh = Mesh(*tetrahedron, name="tet", path=str(src))
    before = src.read_bytes()
    with pytest.raises(FileExistsError, match="input of this run"):
        write(mesh.replace(V=mesh.V * 3), context=StageContext(node="w", run_dir=run, force=True))
    assert src.read_bytes() == before
