"""3MF (3D Manufacturing Format): a zip package whose model part (``3D/3dmodel.model``) is XML.

Reading
    The package's root model part (named by ``_rels/.rels``, else ``3D/3dmodel.model``) is parsed with
    :mod:`xml.etree.ElementTree`: every ``<object>`` with a ``<mesh>`` gives its ``<vertex x y z>`` and
    ``<triangle v1 v2 v3>``; ``<build><item transform>`` and ``<components><component transform>`` place
    objects. meshmark sees each mesh object once, in the build (world) frame of its first placement (a mesh
    placed several times is marked once, in its own space: every copy carries the same mark); objects the
    build never places are read in their own frame.
Writing back
    Only the text of the ``x``, ``y``, ``z`` attribute values of the ``<vertex>`` elements changes (mapped
    back through the inverse placement); every other byte of the model part and every other part of the
    package (thumbnails, textures, print tickets, relationships) is kept.
Plain writing
    One object, one build item, unit millimetre.
"""

from __future__ import annotations

import io
import re
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
from meshmark.plugins.io.common import MeshFormatError
from meshmark.plugins.io.textpatch import patch_numbers

__all__ = ["read_3mf", "write_3mf", "render_3mf_document"]

CORE = "http://schemas.microsoft.com/3dmanufacturing/core/2015/02"
_MODEL_REL = "http://schemas.microsoft.com/3dmanufacturing/2013/01/3dmodel"
_VERTEX = re.compile(rb"<(?:[A-Za-z_][\w.-]*:)?vertex\b([^>]*)>")
_ATTR = {a: re.compile(rb"(?:^|\s)" + a + rb"\s*=\s*([\"'])([^\"']*)\1") for a in (b"x", b"y", b"z")}


def _model_part(zf: zipfile.ZipFile, path) -> str:
    names = set(zf.namelist())
    if "_rels/.rels" in names:
        rels = ET.fromstring(zf.read("_rels/.rels"))
        for rel in rels:
            if rel.get("Type") == _MODEL_REL and rel.get("Target"):
                target = rel.get("Target").lstrip("/")
                if target in names:
                    return target
    if "3D/3dmodel.model" in names:
        return "3D/3dmodel.model"
    raise MeshFormatError("expected a 3MF package with a 3D model part (3D/3dmodel.model), found none", path=path)


def _transform(text: str | None, path) -> np.ndarray:
    """A 3MF ``transform`` attribute (12 numbers, row-vector convention) as a 4x4 column-vector matrix."""
    M = np.eye(4)
    if not text:
        return M
    vals = np.array(text.split(), dtype=np.float64)
    if vals.size != 12:
        raise MeshFormatError(f"expected a 3MF transform of 12 numbers, got {text!r}", path=path)
    M[:3, :3] = vals[:9].reshape(3, 3).T
    M[:3, 3] = vals[9:]
    return M


def read_3mf(data: bytes, *, path=None):
    """Parse a 3MF package.

    Returns
    -------
    V : (n, 3) float64
        Vertices of every mesh object, in the build frame of its first placement.
    F : (m, 3) int64
    info : dict
        ``format``, ``encoding``, ``objects``, ``warnings``, and the writer's ``_state``.
    """
    try:
        zf = zipfile.ZipFile(io.BytesIO(data))
    except zipfile.BadZipFile as exc:
        raise MeshFormatError(f"expected a 3MF package (a zip archive), got: {exc}", path=path) from None
    with zf:
        part = _model_part(zf, path)
        xml = zf.read(part)
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as exc:
        raise MeshFormatError(f"expected well-formed XML in {part}, got: {exc}", path=path) from None
    ns = root.tag[1: root.tag.index("}")] if root.tag.startswith("{") else ""
    q = (lambda t: f"{{{ns}}}{t}") if ns else (lambda t: t)
    objects = {o.get("id"): o for o in root.iter(q("object"))}
    placement: dict[str, np.ndarray] = {}

    def place(oid, M, depth=0):
        obj = objects.get(oid)
        if obj is None or depth > 32:
            return
        if obj.find(q("mesh")) is not None:
            placement.setdefault(oid, M)
        for comp in obj.iter(q("component")):
            place(comp.get("objectid"), M @ _transform(comp.get("transform"), path), depth + 1)

    build = root.find(q("build"))
    for item in ([] if build is None else build.iter(q("item"))):
        place(item.get("objectid"), _transform(item.get("transform"), path))
    blocks, Vs, Fs, offset, local = [], [], [], 0, []
    for oid, obj in objects.items():
        mesh = obj.find(q("mesh"))
        if mesh is None:
            continue
        verts = [(v.get("x"), v.get("y"), v.get("z")) for v in mesh.iter(q("vertex"))]
        tris = [(t.get("v1"), t.get("v2"), t.get("v3")) for t in mesh.iter(q("triangle"))]
        P = np.array(verts, dtype=np.float64).reshape(-1, 3)
        T = np.array(tris, dtype=np.int64).reshape(-1, 3)
        if T.size and (T.min() < 0 or T.max() >= P.shape[0]):
            raise MeshFormatError(f"expected triangle indices in 0..{P.shape[0] - 1} in object {oid}", path=path)
        M = placement.get(oid, np.eye(4))
        blocks.append((offset, P.shape[0], M.tolist()))
        local.append(P)
        Vs.append(P @ M[:3, :3].T + M[:3, 3])
        Fs.append(T + offset)
        offset += P.shape[0]
    if not Vs:
        raise MeshFormatError(f"expected at least one <object> with a <mesh> in {part}, found none", path=path)
    V, F = np.concatenate(Vs), np.concatenate(Fs)
    begin, end = _vertex_spans(xml, V.shape[0], path)
    warnings = []
    unplaced = [oid for oid in objects if oid not in placement and objects[oid].find(q("mesh")) is not None]
    if unplaced and placement:
        warnings.append(f"objects {unplaced} are not placed by the build: read in their own frame")
    state = {"part": part, "begin": begin, "end": end, "local": np.concatenate(local), "blocks": blocks}
    info = {"format": "3mf", "encoding": "zip+xml", "objects": len(blocks), "warnings": warnings, "_state": state}
    return V, F, info


def _vertex_spans(xml: bytes, n: int, path):
    """Byte bounds of the x, y, z attribute values of every ``<vertex>`` element, in document order."""
    begin = np.empty((n, 3), dtype=np.int64)
    end = np.empty((n, 3), dtype=np.int64)
    k = 0
    for m in _VERTEX.finditer(xml):
        if k >= n:
            break
        attrs, base = m.group(1), m.start(1)
        for j, a in enumerate((b"x", b"y", b"z")):
            am = _ATTR[a].search(attrs)
            if am is None:
                raise MeshFormatError(f"expected x, y, z attributes on every <vertex>, vertex {k} lacks {a!r}",
                                      path=path)
            begin[k, j], end[k, j] = base + am.start(2), base + am.end(2)
        k += 1
    if k != n:
        raise MeshFormatError(f"expected {n} <vertex> elements in the model text, found {k}", path=path)
    return begin, end


def render_3mf_document(data: bytes, state: dict, V: np.ndarray) -> bytes:
    """The 3MF package *data* with the vertex coordinates of its model part set from world positions *V*."""
    local_old = state["local"]
    local_new = local_old.copy()
    world_old = np.empty_like(local_old)
    for start, count, M in state["blocks"]:
        M = np.asarray(M)
        sl = slice(start, start + count)
        world_old[sl] = local_old[sl] @ M[:3, :3].T + M[:3, 3]
        delta = V[sl] - world_old[sl]
        moved = np.any(delta != 0, axis=1)
        # unchanged vertices keep their exact local values; moved ones go back through the inverse
        local_new[sl][moved] = local_old[sl][moved] + np.linalg.solve(M[:3, :3], delta[moved].T).T
    with zipfile.ZipFile(io.BytesIO(data)) as src:
        xml = src.read(state["part"])
        new_xml = patch_numbers(xml, state["begin"], state["end"], local_old, local_new)
        out = io.BytesIO()
        with zipfile.ZipFile(out, "w") as dst:
            dst.comment = src.comment
            for info in src.infolist():
                content = new_xml if info.filename == state["part"] else src.read(info.filename)
                dst.writestr(info, content, compress_type=info.compress_type)
    return out.getvalue()


_CONTENT_TYPES = (
    '<?xml version="1.0" encoding="UTF-8"?>\n'
    '<Types xmlns="http://schemas.openxmlformats.org/package/2006/content-types">'
    '<Default Extension="rels" ContentType="application/vnd.openxmlformats-package.relationships+xml"/>'
    '<Default Extension="model" ContentType="application/vnd.ms-package.3dmanufacturing-3dmodel+xml"/>'
    "</Types>\n"
)
_RELS = (
    '<?xml version="1.0" encoding="UTF-8"?>\n'
    '<Relationships xmlns="http://schemas.openxmlformats.org/package/2006/relationships">'
    f'<Relationship Target="/3D/3dmodel.model" Id="rel0" Type="{_MODEL_REL}"/>'
    "</Relationships>\n"
)


def write_3mf(fh, V: np.ndarray, F: np.ndarray) -> None:
    """Write a plain 3MF package (one object, one build item, millimetres) to a binary file object."""
    verts = "".join(('<vertex x="%r" y="%r" z="%r"/>' * V.shape[0]) % tuple(V.ravel().tolist()))
    tris = "".join(('<triangle v1="%d" v2="%d" v3="%d"/>' * F.shape[0]) % tuple(F.ravel().tolist()))
    model = (f'<?xml version="1.0" encoding="UTF-8"?>\n<model unit="millimeter" xml:lang="en-US" xmlns="{CORE}">'
             f'<metadata name="Application">meshmark</metadata><resources><object id="1" type="model"><mesh>'
             f"<vertices>{verts}</vertices><triangles>{tris}</triangles></mesh></object></resources>"
             f'<build><item objectid="1"/></build></model>\n')
    with zipfile.ZipFile(fh, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("[Content_Types].xml", _CONTENT_TYPES)
        zf.writestr("_rels/.rels", _RELS)
        zf.writestr("3D/3dmodel.model", model)
