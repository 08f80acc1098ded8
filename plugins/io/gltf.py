"""glTF 2.0, JSON (``.gltf``) and binary (``.glb``), read with pygltflib.

Reading
    The default scene (or every root node) is walked with its node transforms (``matrix`` or
    translation/rotation/scale). meshmark sees every primitive drawn as triangles (``TRIANGLES``,
    ``TRIANGLE_STRIP`` and ``TRIANGLE_FAN``, converted; points and lines are skipped) in WORLD space. A
    POSITION accessor is one block of vertices, shared by the primitives that use it. A mesh instanced by
    several nodes is read once, in the frame of its first instance (every instance then shows the same
    marked mesh; the reader says so). Skinned primitives are read in their bind space. Positions may be
    float or quantized integers (``KHR_mesh_quantization``, normalized or not); primitives compressed with
    ``KHR_draco_mesh_compression`` are decoded with DracoPy. Sparse POSITION accessors are refused.
Writing back (:func:`render_gltf_document`)
    New world positions go back into each block's local space (inverse node transform) and into its
    POSITION accessor, in its component type, with min/max updated; Draco primitives are re-encoded with
    every attribute they had (16-bit position quantization at least, so the mark survives). Everything else
    (scenes, nodes, materials, textures, UVs, normals, tangents, skins, animations, extensions) is kept; the
    JSON is re-serialised with the same content. Buffers held in external files are written back inline
    (as ``data:`` URIs) so the output stands alone.
Plain writing (:func:`write_gltf`)
    One mesh, one node: float32 positions, uint32 indices.
"""

from __future__ import annotations

import base64
import json
import struct

import numpy as np
import pygltflib
from meshmark.plugins.geometry import vertex_normals
from meshmark.plugins.io.common import MeshFormatError

__all__ = ["read_gltf", "render_gltf_document", "write_gltf"]

_COMPONENT = {5120: "i1", 5121: "u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
_NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_NORM = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}
_DRACO = "KHR_draco_mesh_compression"
_GLB_MAGIC = b"glTF"
DRACO_MIN_QUANTIZATION_BITS = 16


def _split_glb(data: bytes, path):
    """The JSON text and the BIN chunk (or None) of a GLB file."""
    if len(data) < 20 or data[:4] != _GLB_MAGIC:
        raise MeshFormatError(f"expected a GLB file starting with 'glTF', got {data[:4]!r}", path=path)
    version, length = struct.unpack_from("<II", data, 4)
    if version != 2:
        raise MeshFormatError(f"expected glTF version 2, got version {version}", path=path)
    if length > len(data):
        raise MeshFormatError(f"truncated GLB: the header promises {length} bytes, the file has {len(data)}",
                              path=path)
    pos, text, blob = 12, None, None
    while pos + 8 <= length:
        size, kind = struct.unpack_from("<I4s", data, pos)
        chunk = data[pos + 8: pos + 8 + size]
        if kind == b"JSON" and text is None:
            text = chunk.decode("utf-8")
        elif kind == b"BIN\x00" and blob is None:
            blob = bytes(chunk)
        pos += 8 + size
    if text is None:
        raise MeshFormatError("expected a JSON chunk in the GLB file, found none", path=path)
    return text, blob


def _load(data: bytes, path, resolve):
    """(JSON dict, pygltflib.GLTF2, buffer bytes list, {uri: bytes} of external buffers, GLB?)."""
    is_glb = data[:4] == _GLB_MAGIC
    if is_glb:
        text, blob = _split_glb(data, path)
    else:
        text, blob = data.decode("utf-8-sig"), None
    try:
        doc = json.loads(text)
        gltf = pygltflib.GLTF2.from_json(text)
    except (ValueError, TypeError, KeyError) as exc:
        raise MeshFormatError(f"expected glTF JSON, got: {exc}", path=path) from None
    version = str(doc.get("asset", {}).get("version", ""))
    if not version.startswith("2"):
        raise MeshFormatError(f"expected a glTF 2.0 asset, got asset.version {version!r}", path=path)
    buffers, external = [], {}
    for i, b in enumerate(doc.get("buffers", [])):
        uri = b.get("uri")
        if uri is None:
            if not is_glb or blob is None or i != 0:
                raise MeshFormatError(f"expected buffer {i} to have a 'uri' or be the GLB's BIN chunk", path=path)
            buffers.append(blob)
        elif uri.startswith("data:"):
            buffers.append(base64.b64decode(uri.split(",", 1)[1]))
        else:
            if resolve is None:
                raise MeshFormatError(f"buffer {i} refers to the file {uri!r}, which cannot be found", path=path)
            external[uri] = resolve(uri)
            buffers.append(external[uri])
    return doc, gltf, buffers, external, is_glb


def _node_matrix(node: dict) -> np.ndarray:
    if "matrix" in node:
        return np.array(node["matrix"], dtype=np.float64).reshape(4, 4).T
    x, y, z, w = node.get("rotation", [0.0, 0.0, 0.0, 1.0])
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    M = np.eye(4)
    M[:3, :3] = R * np.asarray(node.get("scale", [1.0, 1.0, 1.0]), dtype=np.float64)
    M[:3, 3] = node.get("translation", [0.0, 0.0, 0.0])
    return M


def _instances(doc: dict):
    """(mesh index, world matrix, node index, skinned) for every node drawing a mesh, scene order."""
    nodes = doc.get("nodes", [])
    scenes = doc.get("scenes", [])
    if scenes:
        roots = scenes[doc.get("scene", 0) if doc.get("scene", 0) < len(scenes) else 0].get("nodes", [])
    else:
        children = {c for n in nodes for c in n.get("children", [])}
        roots = [i for i in range(len(nodes)) if i not in children]
    out, stack, seen = [], [(r, np.eye(4)) for r in reversed(roots)], set()
    while stack:
        i, parent = stack.pop()
        if i in seen or i >= len(nodes):
            continue
        seen.add(i)
        node = nodes[i]
        M = parent @ _node_matrix(node)
        if "mesh" in node:
            skinned = "skin" in node
            out.append((node["mesh"], np.eye(4) if skinned else M, i, skinned))
        stack.extend((c, M) for c in reversed(node.get("children", [])))
    return out


def _accessor_view(doc, buffers, index, path):
    """(buffer index, byte offset of element 0, stride, dtype, components, count, normalized) of an accessor."""
    acc = doc["accessors"][index]
    if "sparse" in acc:
        raise MeshFormatError(f"accessor {index} is sparse: sparse accessors are not supported; export the glTF "
                              "without sparse accessors (or convert it with gltf-transform)", path=path)
    if "bufferView" not in acc:
        raise MeshFormatError(f"accessor {index} has no bufferView (all zeros): not supported", path=path)
    view = doc["bufferViews"][acc["bufferView"]]
    dtype = np.dtype(_COMPONENT[acc["componentType"]])
    ncomp = _NCOMP[acc["type"]]
    stride = view.get("byteStride") or dtype.itemsize * ncomp
    base = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    count = acc["count"]
    end = base + (count - 1) * stride + dtype.itemsize * ncomp if count else base
    if end > len(buffers[view["buffer"]]):
        raise MeshFormatError(f"accessor {index} runs past the end of buffer {view['buffer']}", path=path)
    return view["buffer"], base, stride, dtype, ncomp, count, bool(acc.get("normalized", False))


def _read_accessor(doc, buffers, index, path) -> np.ndarray:
    buf, base, stride, dtype, ncomp, count, normalized = _accessor_view(doc, buffers, index, path)
    kind = np.float64 if dtype.kind == "f" or normalized else np.int64
    a = np.ndarray((count, ncomp), dtype=dtype, buffer=buffers[buf], offset=base,
                   strides=(stride, dtype.itemsize)).astype(kind)
    if normalized:
        a = np.maximum(a / _NORM[doc["accessors"][index]["componentType"]], -1.0)
    return a


def _triangles(indices: np.ndarray, mode: int) -> np.ndarray:
    """Triangles of a primitive's index list for TRIANGLES (4), TRIANGLE_STRIP (5), TRIANGLE_FAN (6)."""
    n = indices.size
    if mode == 4:
        return indices[: n - n % 3].reshape(-1, 3)
    if n < 3:
        return np.zeros((0, 3), dtype=np.int64)
    i = np.arange(n - 2)
    if mode == 5:
        odd = i % 2
        return np.stack([indices[i], indices[i + 1 + odd], indices[i + 2 - odd]], axis=1)
    return np.stack([indices[i + 1], indices[i + 2], np.full(n - 2, indices[0])], axis=1)


def _draco_decode(doc, buffers, prim, path):
    import DracoPy

    ext = prim["extensions"][_DRACO]
    view = doc["bufferViews"][ext["bufferView"]]
    start = view.get("byteOffset", 0)
    raw = bytes(buffers[view["buffer"]][start: start + view["byteLength"]])
    try:
        return DracoPy.decode(raw)
    except Exception as exc:  # DracoPy raises its own failure types
        raise MeshFormatError(f"expected a decodable Draco primitive, DracoPy says: {exc}", path=path) from None


def _first_instances(doc):
    """{mesh: (world matrix, node, skinned)} of each mesh's first instance, and the reader's warnings."""
    instances = _instances(doc)
    if not instances:
        instances = [(m, np.eye(4), None, False) for m in range(len(doc.get("meshes", [])))]
    warnings, first, counts = [], {}, {}
    for mesh, M, node, skinned in instances:
        counts[mesh] = counts.get(mesh, 0) + 1
        first.setdefault(mesh, (M, node, skinned))
    for mesh, c in counts.items():
        if c > 1:
            warnings.append(f"mesh {mesh} is instanced by {c} nodes: read and marked once, in the frame of its "
                            f"first instance (node {first[mesh][1]}); every instance shows the same marked mesh")
    return first, warnings


def read_gltf(data: bytes, *, path=None, resolve=None):
    """Parse glTF 2.0 (JSON or GLB bytes) into the scene's triangles in world space.

    Parameters
    ----------
    data : bytes
    resolve : callable, optional
        ``resolve(uri) -> bytes`` for buffers stored in other files.

    Returns
    -------
    V : (n, 3) float64
    F : (m, 3) int64
    info : dict
        ``format`` (``"gltf"``), ``encoding`` (``"glb"`` or ``"json"``), ``primitives``, ``warnings`` and the
        writer's ``_state``.
    """
    doc, _gltf, buffers, external, is_glb = _load(data, path, resolve)
    first, warnings = _first_instances(doc)
    blocks, keyed, Vs, Fs, local, offset, skipped, n_prims = [], {}, [], [], [], 0, 0, 0
    for mesh, (M, _node, _skinned) in first.items():
        for p, prim in enumerate(doc["meshes"][mesh].get("primitives", [])):
            mode = prim.get("mode", 4)
            position = prim.get("attributes", {}).get("POSITION")
            if mode not in (4, 5, 6) or position is None:
                skipped += 1
                continue
            n_prims += 1
            key = None if _DRACO in prim.get("extensions", {}) else ("accessor", position)
            if key is None:
                dec = _draco_decode(doc, buffers, prim, path)
                P, idx = np.asarray(dec.points, dtype=np.float64), np.asarray(dec.faces).reshape(-1)
            else:
                P = None if key in keyed else _read_accessor(doc, buffers, position, path)
                idx = (_read_accessor(doc, buffers, prim["indices"], path).reshape(-1) if "indices" in prim
                       else np.arange(doc["accessors"][position]["count"]))
            if key is not None and key in keyed:
                start = blocks[keyed[key]]["start"]
            else:
                start = offset
                blocks.append({"kind": "accessor" if key else "draco", "mesh": mesh, "primitive": p, "start": start,
                               "count": P.shape[0], "accessor": position, "matrix": M.tolist()})
                if key is not None:
                    keyed[key] = len(blocks) - 1
                local.append(P)
                Vs.append(P @ M[:3, :3].T + M[:3, 3])
                offset += P.shape[0]
            Fs.append(_triangles(np.asarray(idx, dtype=np.int64), mode) + start)
    if skipped:
        warnings.append(f"skipped {skipped} primitives that are not triangles (points, lines) or have no POSITION")
    if not Vs:
        raise MeshFormatError("expected at least one triangle primitive in the glTF scene, found none", path=path)
    state = {"blocks": blocks, "local": np.concatenate(local), "external": external, "glb": is_glb}
    info = {"format": "gltf", "encoding": "glb" if is_glb else "json", "primitives": n_prims, "warnings": warnings,
            "_state": state}
    return np.concatenate(Vs), np.concatenate(Fs), info


def _to_local(state, V):
    """New local positions of every block: old local + inverse linear part x world displacement."""
    local_old = state["local"]
    local_new = local_old.copy()
    for b in state["blocks"]:
        M = np.asarray(b["matrix"])
        sl = slice(b["start"], b["start"] + b["count"])
        world_old = local_old[sl] @ M[:3, :3].T + M[:3, 3]
        delta = V[sl] - world_old
        moved = np.any(delta != 0, axis=1)
        # unchanged vertices keep their exact local values; moved ones go back through the inverse
        local_new[sl][moved] = local_old[sl][moved] + np.linalg.solve(M[:3, :3], delta[moved].T).T
    return local_new


def _block_triangles(F: np.ndarray, block: dict) -> np.ndarray:
    """The triangles of *F* inside a block of vertices, in the block's own numbering."""
    lo, hi = block["start"], block["start"] + block["count"]
    inside = ((F >= lo) & (F < hi)).all(axis=1)
    return F[inside] - lo


def _store(doc, buffers, index, values, path, *, bounds: bool = False):
    """Write *values* (count, k) into an accessor, in its component type; update its min/max."""
    buf, base, stride, dtype, ncomp, count, normalized = _accessor_view(doc, buffers, index, path)
    acc = doc["accessors"][index]
    if normalized:
        values = values * _NORM[acc["componentType"]]
    if dtype.kind != "f":
        limits = np.iinfo(dtype)
        values = np.clip(np.rint(values), limits.min, limits.max)
    stored = values.astype(dtype)
    target = np.ndarray((count, ncomp), dtype=dtype, buffer=buffers[buf], offset=base,
                        strides=(stride, dtype.itemsize))
    target[...] = stored
    if bounds or "min" in acc or "max" in acc:
        cast = float if dtype.kind == "f" else int
        acc["min"] = [cast(x) for x in stored.min(axis=0)]
        acc["max"] = [cast(x) for x in stored.max(axis=0)]


def _replace_view(doc, buffers, view_index, content: bytes):
    """Put *content* in place of a bufferView's bytes, shifting the views after it in the same buffer."""
    view = doc["bufferViews"][view_index]
    b, start, old = view["buffer"], view.get("byteOffset", 0), view["byteLength"]
    padded = content + b"\x00" * (-len(content) % 4)
    old_padded = min(old + (-old % 4), len(buffers[b]) - start)
    buf = bytes(buffers[b])
    buffers[b] = bytearray(buf[:start] + padded + buf[start + old_padded:])
    shift = len(padded) - old_padded
    for v in doc["bufferViews"]:
        if v is not view and v["buffer"] == b and v.get("byteOffset", 0) >= start + old:
            v["byteOffset"] = v.get("byteOffset", 0) + shift
    view["byteLength"] = len(content)


def _draco_encode(doc, buffers, prim, P_local, recompute_normals, path):
    """Re-encode a Draco primitive with new local positions, keeping its other attributes and ids."""
    import DracoPy

    dec = _draco_decode(doc, buffers, prim, path)
    ext = prim["extensions"][_DRACO]
    faces = np.asarray(dec.faces, dtype=np.uint32).reshape(-1, 3)
    by_id = {a["unique_id"]: a for a in dec.attributes}
    generic = {}
    for semantic, uid in ext["attributes"].items():
        if semantic == "POSITION" or uid not in by_id:
            continue
        values = np.ascontiguousarray(by_id[uid]["data"])
        if semantic == "NORMAL" and recompute_normals:
            values = vertex_normals(P_local, faces.astype(np.int64))
        if values.dtype.kind == "f":
            values = values.astype(np.float32)
        generic[int(uid)] = values.reshape(values.shape[0], -1)
    encoded = DracoPy.encode(P_local.astype(np.float32), faces, quantization_bits=DRACO_MIN_QUANTIZATION_BITS,
                             preserve_order=True, generic_attributes=generic or None)
    check = DracoPy.decode(encoded)
    ext["attributes"]["POSITION"] = int(next(a["unique_id"] for a in check.attributes if a["attribute_type"] == 0))
    _replace_view(doc, buffers, ext["bufferView"], encoded)
    acc = doc["accessors"][prim["attributes"]["POSITION"]]
    stored = np.asarray(check.points, dtype=np.float32)
    acc["min"] = [float(x) for x in stored.min(axis=0)]
    acc["max"] = [float(x) for x in stored.max(axis=0)]


def render_gltf_document(document, V: np.ndarray, *, recompute_normals: bool = False) -> bytes:
    """The glTF/GLB file of *document* with new world positions *V* (see the module notes)."""
    state = document.state
    doc, _g, buffers, _ext, is_glb = _load(document.data, None, lambda uri: state["external"][uri])
    buffers = [bytearray(b) for b in buffers]
    local = _to_local(state, V)
    for block in state["blocks"]:
        prim = doc["meshes"][block["mesh"]]["primitives"][block["primitive"]]
        P = local[block["start"]: block["start"] + block["count"]]
        if block["kind"] == "draco":
            _draco_encode(doc, buffers, prim, P, recompute_normals, None)
            continue
        _store(doc, buffers, block["accessor"], P, None, bounds=True)
        normal = prim.get("attributes", {}).get("NORMAL")
        if recompute_normals and normal is not None:
            _store(doc, buffers, normal, vertex_normals(P, _block_triangles(document.F, block)), None)
    for i, b in enumerate(doc.get("buffers", [])):
        if b.get("uri") is not None:
            b["uri"] = "data:application/octet-stream;base64," + base64.b64encode(bytes(buffers[i])).decode("ascii")
        b["byteLength"] = len(buffers[i])
    if not is_glb:
        indent = 2 if b"\n" in document.data[:4096] else None
        return (json.dumps(doc, indent=indent, ensure_ascii=False) + ("\n" if indent else "")).encode("utf-8")
    blob = bytes(buffers[0]) if doc.get("buffers") and doc["buffers"][0].get("uri") is None else None
    return _glb(json.dumps(doc, separators=(",", ":"), ensure_ascii=False).encode("utf-8"), blob)


def _glb(json_bytes: bytes, blob: bytes | None) -> bytes:
    json_bytes += b" " * (-len(json_bytes) % 4)
    chunks = [struct.pack("<I4s", len(json_bytes), b"JSON"), json_bytes]
    if blob is not None:
        blob += b"\x00" * (-len(blob) % 4)
        chunks += [struct.pack("<I4s", len(blob), b"BIN\x00"), blob]
    body = b"".join(chunks)
    return _GLB_MAGIC + struct.pack("<II", 2, 12 + len(body)) + body


def write_gltf(fh, V: np.ndarray, F: np.ndarray, *, binary: bool = True) -> None:
    """Write a plain glTF 2.0 file (GLB when *binary*, else JSON with an inline buffer): float32 positions."""
    P = np.ascontiguousarray(V, dtype="<f4")
    idx = np.ascontiguousarray(F, dtype="<u4")
    blob = idx.tobytes() + P.tobytes()
    g = pygltflib.GLTF2(
        asset=pygltflib.Asset(version="2.0", generator="meshmark"),
        scene=0,
        scenes=[pygltflib.Scene(nodes=[0])],
        nodes=[pygltflib.Node(mesh=0)],
        meshes=[pygltflib.Mesh(primitives=[pygltflib.Primitive(attributes=pygltflib.Attributes(POSITION=1),
                                                               indices=0)])],
        accessors=[
            pygltflib.Accessor(bufferView=0, componentType=5125, count=int(idx.size), type="SCALAR",
                               max=[int(idx.max())] if idx.size else None, min=[int(idx.min())] if idx.size else None),
            pygltflib.Accessor(bufferView=1, componentType=5126, count=int(P.shape[0]), type="VEC3",
                               max=P.max(axis=0).tolist(), min=P.min(axis=0).tolist()),
        ],
        bufferViews=[pygltflib.BufferView(buffer=0, byteOffset=0, byteLength=idx.nbytes, target=34963),
                     pygltflib.BufferView(buffer=0, byteOffset=idx.nbytes, byteLength=P.nbytes, target=34962)],
        buffers=[pygltflib.Buffer(byteLength=len(blob))],
    )
    if binary:
        g.set_binary_blob(blob)
        fh.write(b"".join(g.save_to_bytes()))
        return
    g.buffers[0].uri = "data:application/octet-stream;base64," + base64.b64encode(blob).decode("ascii")
    fh.write(g.to_json().encode("utf-8"))
