"""Open Inventor (.iv) reader that writes Wavefront OBJ + MTL.

Python 3.11, standard library only (no pivy/Coin).

Reads the Open Inventor file format in both of its encodings:

* ASCII   -- ``#Inventor V2.1 ascii`` (also V2.0 / V1.0 ascii headers), and
* binary  -- ``#Inventor V2.1 binary`` / ``#Inventor V2.0 binary`` (big-endian
  32-bit words, length-prefixed strings padded to 4 bytes).  Most of the sample
  models of Debian's ``inventor-data`` package are stored in this encoding.

Only what is needed to get the visible polygon geometry is interpreted:

* grouping: Separator / TransformSeparator / Group (and Switch, Array,
  MultipleCopy, LOD, LevelOfDetail, Selection, Annotation, node kits, File),
* transforms: Transform, MatrixTransform, Translation, Rotation, Rotor,
  Pendulum, Shuttle, RotationXYZ, Scale, ResetTransform -- with Inventor's
  row-vector convention (a point is transformed as ``p * M``, the current
  model matrix becomes ``M_node * M_current``),
* properties: Coordinate3 / Coordinate4 / VertexProperty points, Material
  ``diffuseColor`` (first value), BaseColor, VertexProperty ``orderedRGBA``
  (first value), ShapeHints ``vertexOrdering`` (CLOCKWISE faces are flipped so
  that the OBJ is counter-clockwise), DrawStyle (only FILLED shapes are kept),
* shapes: IndexedFaceSet, FaceSet, IndexedTriangleStripSet, TriangleStripSet,
  QuadMesh, NurbsSurface (untrimmed B-spline/NURBS evaluation), Cube, Sphere,
  Cylinder, Cone,
* DEF / USE (USE re-instantiates the node under the current state).

Everything else (lights, cameras, textures, text, line and point sets, ...)
is parsed and ignored.  In ASCII files unknown node types are skipped by
matching braces; in binary files they are readable only when the file carries
their field descriptions (as Inventor writes them for extension nodes).

Malformed or truncated input raises ``ValueError``.

Public API: ``to_obj(src, out_obj) -> {"vertices": n, "faces": n}``.
"""

from __future__ import annotations

import math
import os
import re
import struct
import sys

__all__ = ["to_obj", "read_iv", "IvNode"]

# --------------------------------------------------------------------------
# Field type tables (Inventor 2.1 built-in nodes)
# --------------------------------------------------------------------------

_SEP = {"renderCaching": "SFEnum", "boundingBoxCaching": "SFEnum",
        "renderCulling": "SFEnum", "pickCulling": "SFEnum"}
_VSHAPE = {"vertexProperty": "SFNode"}
_NONINDEXED = dict(_VSHAPE, startIndex="SFInt32")
_INDEXED = dict(_VSHAPE, coordIndex="MFInt32", materialIndex="MFInt32",
                normalIndex="MFInt32", textureCoordIndex="MFInt32")
_LIGHT = {"on": "SFBool", "intensity": "SFFloat", "color": "SFColor"}
_CAMERA = {"viewportMapping": "SFEnum", "position": "SFVec3f",
           "orientation": "SFRotation", "aspectRatio": "SFFloat",
           "nearDistance": "SFFloat", "farDistance": "SFFloat",
           "focalDistance": "SFFloat"}
_TEXT = {"string": "MFString", "spacing": "SFFloat", "justification": "SFEnum"}
_NURBS_SURF = {"numUControlPoints": "SFInt32", "numVControlPoints": "SFInt32",
               "numSControlPoints": "SFInt32", "numTControlPoints": "SFInt32",
               "uKnotVector": "MFFloat", "vKnotVector": "MFFloat",
               "sKnotVector": "MFFloat", "tKnotVector": "MFFloat"}
_PROFILE = {"index": "MFInt32", "linkage": "SFEnum"}

NODE_FIELDS: dict[str, dict[str, str]] = {
    # groups
    "Group": {},
    "Separator": _SEP,
    "TransformSeparator": {},
    "Switch": {"whichChild": "SFInt32"},
    "Blinker": {"whichChild": "SFInt32", "speed": "SFFloat", "on": "SFBool"},
    "Array": {"numElements1": "SFShort", "numElements2": "SFShort",
              "numElements3": "SFShort", "separation1": "SFVec3f",
              "separation2": "SFVec3f", "separation3": "SFVec3f",
              "origin": "SFEnum"},
    "MultipleCopy": {"matrix": "MFMatrix"},
    "LOD": {"center": "SFVec3f", "range": "MFFloat"},
    "LevelOfDetail": {"screenArea": "MFFloat"},
    "Selection": dict(_SEP, policy="SFEnum"),
    "Annotation": _SEP,
    "WWWAnchor": dict(_SEP, name="SFString", description="SFString",
                      map="SFEnum"),
    # transforms
    "Transform": {"translation": "SFVec3f", "rotation": "SFRotation",
                  "scaleFactor": "SFVec3f", "scaleOrientation": "SFRotation",
                  "center": "SFVec3f"},
    "MatrixTransform": {"matrix": "SFMatrix"},
    "Translation": {"translation": "SFVec3f"},
    "Rotation": {"rotation": "SFRotation"},
    "Rotor": {"rotation": "SFRotation", "speed": "SFFloat", "on": "SFBool"},
    "Pendulum": {"rotation": "SFRotation", "rotation0": "SFRotation",
                 "rotation1": "SFRotation", "speed": "SFFloat",
                 "on": "SFBool"},
    "Shuttle": {"translation": "SFVec3f", "translation0": "SFVec3f",
                "translation1": "SFVec3f", "speed": "SFFloat", "on": "SFBool"},
    "RotationXYZ": {"axis": "SFEnum", "angle": "SFFloat"},
    "Scale": {"scaleFactor": "SFVec3f"},
    "ResetTransform": {"whatToReset": "SFBitMask"},
    "Units": {"units": "SFEnum"},
    "AntiSquish": {"sizing": "SFEnum", "recalcAlways": "SFBool"},
    "Surround": {"numNodesUpToContainer": "SFInt32",
                 "numNodesUpToReset": "SFInt32"},
    # properties
    "Material": {"ambientColor": "MFColor", "diffuseColor": "MFColor",
                 "specularColor": "MFColor", "emissiveColor": "MFColor",
                 "shininess": "MFFloat", "transparency": "MFFloat"},
    "BaseColor": {"rgb": "MFColor"},
    "PackedColor": {"orderedRGBA": "MFUInt32"},
    "MaterialBinding": {"value": "SFEnum"},
    "NormalBinding": {"value": "SFEnum"},
    "TextureCoordinateBinding": {"value": "SFEnum"},
    "VertexProperty": {"vertex": "MFVec3f", "normal": "MFVec3f",
                       "texCoord": "MFVec2f", "orderedRGBA": "MFUInt32",
                       "materialBinding": "SFEnum", "normalBinding": "SFEnum"},
    "Coordinate3": {"point": "MFVec3f"},
    "Coordinate4": {"point": "MFVec4f"},
    "Normal": {"vector": "MFVec3f"},
    "TextureCoordinate2": {"point": "MFVec2f"},
    "TextureCoordinatePlane": {"directionS": "SFVec3f",
                               "directionT": "SFVec3f"},
    "TextureCoordinateEnvironment": {},
    "TextureCoordinateDefault": {},
    "Texture2": {"filename": "SFString", "image": "SFImage",
                 "wrapS": "SFEnum", "wrapT": "SFEnum", "model": "SFEnum",
                 "blendColor": "SFColor"},
    "Texture2Transform": {"translation": "SFVec2f", "rotation": "SFFloat",
                          "scaleFactor": "SFVec2f", "center": "SFVec2f"},
    "ShapeHints": {"vertexOrdering": "SFEnum", "shapeType": "SFEnum",
                   "faceType": "SFEnum", "creaseAngle": "SFFloat"},
    "Complexity": {"type": "SFEnum", "value": "SFFloat",
                   "textureQuality": "SFFloat"},
    "DrawStyle": {"style": "SFEnum", "pointSize": "SFFloat",
                  "lineWidth": "SFFloat", "linePattern": "SFUShort"},
    "LightModel": {"model": "SFEnum"},
    "Environment": {"ambientIntensity": "SFFloat", "ambientColor": "SFColor",
                    "attenuation": "SFVec3f", "fogType": "SFEnum",
                    "fogColor": "SFColor", "fogVisibility": "SFFloat"},
    "PickStyle": {"style": "SFEnum"},
    "Font": {"name": "SFName", "size": "SFFloat"},
    "FontStyle": {"name": "SFName", "size": "SFFloat", "family": "SFEnum",
                  "style": "SFBitMask"},
    "Label": {"label": "SFName"},
    "Info": {"string": "SFString"},
    "File": {"name": "SFString"},
    "WWWInline": {"name": "SFString", "bboxCenter": "SFVec3f",
                  "bboxSize": "SFVec3f", "alternateRep": "SFNode"},
    "Callback": {},
    "EventCallback": {},
    "ProfileCoordinate2": {"point": "MFVec2f"},
    "ProfileCoordinate3": {"point": "MFVec3f"},
    "LinearProfile": _PROFILE,
    "NurbsProfile": dict(_PROFILE, knotVector="MFFloat"),
    # lights and cameras
    "PointLight": dict(_LIGHT, location="SFVec3f"),
    "DirectionalLight": dict(_LIGHT, direction="SFVec3f"),
    "SpotLight": dict(_LIGHT, location="SFVec3f", direction="SFVec3f",
                      dropOffRate="SFFloat", cutOffAngle="SFFloat"),
    "PerspectiveCamera": dict(_CAMERA, heightAngle="SFFloat"),
    "OrthographicCamera": dict(_CAMERA, height="SFFloat"),
    # shapes
    "Cube": {"width": "SFFloat", "height": "SFFloat", "depth": "SFFloat"},
    "Sphere": {"radius": "SFFloat"},
    "Cylinder": {"parts": "SFBitMask", "radius": "SFFloat",
                 "height": "SFFloat"},
    "Cone": {"parts": "SFBitMask", "bottomRadius": "SFFloat",
             "height": "SFFloat"},
    "FaceSet": dict(_NONINDEXED, numVertices="MFInt32"),
    "LineSet": dict(_NONINDEXED, numVertices="MFInt32"),
    "TriangleStripSet": dict(_NONINDEXED, numVertices="MFInt32"),
    "PointSet": dict(_NONINDEXED, numPoints="SFInt32"),
    "QuadMesh": dict(_NONINDEXED, verticesPerColumn="SFInt32",
                     verticesPerRow="SFInt32"),
    "IndexedFaceSet": _INDEXED,
    "IndexedLineSet": _INDEXED,
    "IndexedTriangleStripSet": _INDEXED,
    "NurbsSurface": _NURBS_SURF,
    "IndexedNurbsSurface": dict(_NURBS_SURF, coordIndex="MFInt32",
                                textureCoordIndex="MFInt32"),
    "NurbsCurve": {"numControlPoints": "SFInt32", "knotVector": "MFFloat"},
    "IndexedNurbsCurve": {"numControlPoints": "SFInt32",
                          "knotVector": "MFFloat", "coordIndex": "MFInt32"},
    "Text2": _TEXT,
    "Text3": dict(_TEXT, parts="SFBitMask"),
    "AsciiText": dict(_TEXT, width="MFFloat"),
    # node kit helper
    "NodeKitListPart": {"containerTypeName": "SFName",
                        "childTypeNames": "MFName", "containerNode": "SFNode"},
}

# Nodes that are read with children (SoGroup subclasses).
GROUP_NODES = {"Group", "Separator", "TransformSeparator", "Switch", "Blinker",
               "Array", "MultipleCopy", "LOD", "LevelOfDetail", "Selection",
               "Annotation", "WWWAnchor"}

# Fields of SoSeparatorKit (kits otherwise consist of SFNode "part" fields).
_KIT_FIELDS = dict(_SEP)

_BITMASK_VALUES = {
    "parts": {"SIDES": 1, "TOP": 2, "BOTTOM": 4, "ALL": 7,
              "FRONT": 1, "BACK": 4},
}

_MAX_DEPTH = 400          # nesting depth limit (nodes inside nodes)
_MAX_FILE_DEPTH = 16      # File node nesting limit
_MAX_TRIANGLES = 20_000_000  # output size limit (guards against runaway USE/Array)


class IvNode:
    """One node of the scene graph."""

    __slots__ = ("cls", "fields", "children", "name", "known")

    def __init__(self, cls: str, name: str | None = None, known: bool = True):
        self.cls = cls
        self.fields: dict[str, object] = {}
        self.children: list[IvNode] = []
        self.name = name
        self.known = known

    def get(self, key, default=None):
        return self.fields.get(key, default)

    def __repr__(self):  # pragma: no cover - debugging aid
        return "IvNode(%s%s, %d fields, %d children)" % (
            self.cls, (" DEF " + self.name) if self.name else "",
            len(self.fields), len(self.children))


def _field_types(cls: str) -> dict[str, str] | None:
    t = NODE_FIELDS.get(cls)
    if t is not None:
        return t
    if cls.endswith("Kit"):
        return _KIT_FIELDS
    return None


def _is_kit(cls: str) -> bool:
    return cls not in NODE_FIELDS and cls.endswith("Kit")


# --------------------------------------------------------------------------
# Binary reader
# --------------------------------------------------------------------------

_SF_FLOATS = {"SFFloat": 1, "SFVec2f": 2, "SFVec3f": 3, "SFVec4f": 4,
              "SFColor": 3, "SFRotation": 4, "SFPlane": 4, "SFMatrix": 16}
_MF_FLOATS = {"MFFloat": 1, "MFVec2f": 2, "MFVec3f": 3, "MFVec4f": 4,
              "MFColor": 3, "MFRotation": 4, "MFPlane": 4, "MFMatrix": 16}
_SF_INTS = {"SFInt32", "SFShort", "SFLong", "SFBool"}
_SF_UINTS = {"SFUInt32", "SFUShort", "SFULong"}
_MF_INTS = {"MFInt32", "MFShort", "MFLong", "MFBool"}
_MF_UINTS = {"MFUInt32", "MFUShort", "MFULong"}


_PAD_RE = re.compile(rb"[\0 \t\r\n]*")


class _NodeReader:
    """What the binary and the ASCII reader share: the nesting guard, the DEF table, and a
    node's head (`NULL`, `USE name`, or `[DEF name] Class`). A reader supplies `_token()`
    (the next name), `_pos()`, `_point_back(start)` (aim an error at the offending token:
    the binary reader can only go back to the node's start) and `error()`."""

    _SHOW = None  # how much of a bad class name an error shows (None: all of it)

    def __init__(self):
        self.defs: dict[str, IvNode] = {}
        self.depth = 0

    def read_node(self) -> IvNode | None:
        self.depth += 1
        if self.depth > _MAX_DEPTH:
            self.error("nodes nested too deeply")
        try:
            return self._read_node()
        finally:
            self.depth -= 1

    def _head(self):
        """(True, node) for NULL (None) and USE; (False, (class, DEF name or None)) for a
        node whose body comes next."""
        start = self._pos()
        word = self._token()
        if word == "NULL":
            return True, None
        if word == "USE":
            ref = self._token()
            node = self.defs.get(ref)
            if node is None:
                self._point_back(start)
                self.error("USE of undefined name %r" % ref)
            return True, node
        name = None
        if word == "DEF":
            name = self._token()
            word = self._token()
        if not word or not (word[0].isalpha() or word[0] == "_"):
            self._point_back(start)
            self.error("expected a node type name, got %r" % word[:self._SHOW])
        return False, (word, name)


class _BinaryReader(_NodeReader):
    _SHOW = 40

    def __init__(self, data: bytes, pos: int, version: float, src: str):
        super().__init__()
        self.d = data
        self.p = pos
        self.n = len(data)
        self.version = version
        self.src = src

    def _token(self) -> str:
        return self.string()

    def _pos(self) -> int:
        return self.p

    def _point_back(self, start: int):
        self.p = start

    # -- primitives ------------------------------------------------------
    def error(self, msg: str):
        raise ValueError("%s: %s (binary, byte offset %d)" % (self.src, msg, self.p))

    def need(self, nbytes: int):
        if nbytes < 0 or self.p + nbytes > self.n:
            self.error("truncated file (need %d more bytes, %d left)"
                       % (nbytes, self.n - self.p))

    def u32(self) -> int:
        self.need(4)
        v = struct.unpack_from(">I", self.d, self.p)[0]
        self.p += 4
        return v

    def i32(self) -> int:
        self.need(4)
        v = struct.unpack_from(">i", self.d, self.p)[0]
        self.p += 4
        return v

    def floats(self, k: int) -> tuple:
        self.need(4 * k)
        v = struct.unpack_from(">%df" % k, self.d, self.p)
        self.p += 4 * k
        return v

    def string(self) -> str:
        ln = self.u32()
        if ln == 0:
            return ""
        if ln > 1 << 24:
            self.error("implausible string length %d" % ln)
        padded = (ln + 3) & ~3
        self.need(padded)
        raw = self.d[self.p:self.p + ln]
        self.p += padded
        return raw.decode("latin-1")

    # -- nodes -----------------------------------------------------------
    def read_all(self) -> IvNode:
        root = IvNode("Separator")
        while self.p < self.n:
            # some writers pad the end of the file
            if _PAD_RE.fullmatch(self.d, self.p):
                break
            node = self.read_node()
            if node is not None:
                root.children.append(node)
        return root

    def _read_node(self) -> IvNode | None:
        start = self.p
        done, got = self._head()
        if done:
            return got
        cls, name = got
        flags = 0
        if self.version > 2.0:
            flags = self.u32()
        if flags & 0x01:
            self.p = start
            self.error("engines (%s) are not supported" % cls)
        types = _field_types(cls)
        node = IvNode(cls, name, known=types is not None)
        if name:
            self.defs[name] = node
        is_group = cls in GROUP_NODES
        read_fields = True
        if is_group and self.version < 2.0:
            read_fields = False
        if cls == "Group" and self.version < 2.1:
            read_fields = False
        if read_fields:
            self.read_fields(node, types)
        if is_group or (types is None and (flags & 0x02)):
            count = self.u32()
            if count > self.n - self.p:
                self.error("implausible child count %d in %s" % (count, cls))
            for _ in range(count):
                child = self.read_node()
                if child is not None:
                    node.children.append(child)
        return node

    def read_fields(self, node: IvNode, types: dict[str, str] | None):
        word = self.u32()
        numfields = word & 0xFF
        fflags = (word >> 8) & 0xFF
        types = dict(types) if types is not None else None
        if fflags & 0x40:  # NOTBUILTIN: field descriptions follow
            if types is None:
                types = {}
            for _ in range(numfields):
                ftype = self.string()
                fname = self.string()
                if not (ftype.startswith("SF") or ftype.startswith("MF")):
                    self.error("bad field type %r in %s" % (ftype, node.cls))
                types.setdefault(fname, ftype)
        elif types is None:
            self.error("unknown node type %r without field descriptions"
                       % node.cls)
        elif fflags:
            self.error("unknown field flags 0x%02x in %s" % (fflags, node.cls))
        for _ in range(numfields):
            fname = self.string()
            ftype = types.get(fname)
            if ftype is None:
                if _is_kit(node.cls) or node.cls == "NodeKitListPart":
                    ftype = "SFNode"
                else:
                    self.error("unknown field %r in %s" % (fname, node.cls))
            value = self.read_value(ftype, fname)
            fl = self.u32()
            if fl & ~0x07:
                self.error("bad field flags 0x%x for %s.%s"
                           % (fl, node.cls, fname))
            if fl & 0x02:  # connected to another field / engine output
                self.read_node()
                self.string()
            if not (fl & 0x01):   # not ignored
                node.fields[fname] = value

    def read_value(self, ftype: str, fname: str):
        k = _SF_FLOATS.get(ftype)
        if k is not None:
            v = self.floats(k)
            return v[0] if k == 1 else v
        k = _MF_FLOATS.get(ftype)
        if k is not None:
            cnt = self.u32()
            if cnt * 4 * k > self.n - self.p:
                self.error("truncated %s (%d values)" % (ftype, cnt))
            flat = self.floats(cnt * k)
            if k == 1:
                return list(flat)
            return [flat[i:i + k] for i in range(0, len(flat), k)]
        if ftype in _SF_INTS:
            return self.i32()
        if ftype in _SF_UINTS:
            return self.u32()
        if ftype in _MF_INTS or ftype in _MF_UINTS:
            cnt = self.u32()
            if cnt * 4 > self.n - self.p:
                self.error("truncated %s (%d values)" % (ftype, cnt))
            self.need(4 * cnt)
            fmt = ">%d%s" % (cnt, "i" if ftype in _MF_INTS else "I")
            v = list(struct.unpack_from(fmt, self.d, self.p))
            self.p += 4 * cnt
            return v
        if ftype == "SFTime":
            self.need(8)
            v = struct.unpack_from(">d", self.d, self.p)[0]
            self.p += 8
            return v
        if ftype == "MFTime":
            cnt = self.u32()
            self.need(8 * cnt)
            v = list(struct.unpack_from(">%dd" % cnt, self.d, self.p))
            self.p += 8 * cnt
            return v
        if ftype in ("SFEnum", "SFString", "SFName"):
            return self.string()
        if ftype in ("MFEnum", "MFString", "MFName"):
            cnt = self.u32()
            if cnt * 4 > self.n - self.p:
                self.error("truncated %s (%d values)" % (ftype, cnt))
            return [self.string() for _ in range(cnt)]
        if ftype == "SFBitMask":
            names = []
            while True:
                s = self.string()
                if not s:
                    break
                names.append(s)
                if len(names) > 64:
                    self.error("runaway bit mask value")
            return names
        if ftype == "SFNode":
            return self.read_node()
        if ftype == "MFNode":
            cnt = self.u32()
            if cnt * 4 > self.n - self.p:
                self.error("truncated MFNode (%d values)" % cnt)
            out = []
            for _ in range(cnt):
                nd = self.read_node()
                if nd is not None:
                    out.append(nd)
            return out
        if ftype == "SFImage":
            w = self.i32()
            h = self.i32()
            nc = self.i32()
            if w < 0 or h < 0 or nc < 0 or nc > 4:
                self.error("bad SFImage size %dx%dx%d" % (w, h, nc))
            size = w * h * nc
            if self.version >= 2.1:
                self.need((size + 3) & ~3)
                self.p += (size + 3) & ~3
            else:
                self.need(4 * w * h)
                self.p += 4 * w * h
            return (w, h, nc)
        self.error("unsupported field type %s (field %s)" % (ftype, fname))


# --------------------------------------------------------------------------
# ASCII reader
# --------------------------------------------------------------------------

_TOKEN_RE = re.compile(r'''
      (?P<ws>[ \t\r\n,]+)
    | (?P<comment>\#[^\n]*)
    | (?P<str>"(?:[^"\\]|\\.)*")
    | (?P<punct>[{}\[\]()|~=])
    | (?P<word>[^\s,{}\[\]()|~="\#]+)
    | (?P<bad>["])
''', re.VERBOSE | re.DOTALL)

_WORD, _STR, _PUNCT = 0, 1, 2


def _tokenize(text: str, src: str):
    kinds = []
    vals = []
    offs = []
    pos = 0
    n = len(text)
    match = _TOKEN_RE.match
    while pos < n:
        m = match(text, pos)
        if m is None:  # pragma: no cover - regex covers every character
            raise ValueError("%s: cannot tokenize at offset %d" % (src, pos))
        kind = m.lastgroup
        if kind == "word":
            kinds.append(_WORD)
            vals.append(m.group())
            offs.append(pos)
        elif kind == "punct":
            kinds.append(_PUNCT)
            vals.append(m.group())
            offs.append(pos)
        elif kind == "str":
            s = m.group()[1:-1]
            if "\\" in s:
                s = re.sub(r"\\(.)", r"\1", s, flags=re.DOTALL)
            kinds.append(_STR)
            vals.append(s)
            offs.append(pos)
        elif kind == "bad":
            line = text.count("\n", 0, pos) + 1
            raise ValueError("%s: unterminated string at line %d" % (src, line))
        pos = m.end()
    return kinds, vals, offs


class _AsciiReader(_NodeReader):
    def __init__(self, text: str, src: str, version: float):
        super().__init__()
        self.text = text
        self.src = src
        self.version = version
        self.kinds, self.vals, self.offs = _tokenize(text, src)
        self.i = 0
        self.n = len(self.kinds)

    def _token(self) -> str:
        return self.word()

    def _pos(self) -> int:
        return self.i

    def _point_back(self, start: int):
        self.i -= 1  # the token just read

    def error(self, msg: str):
        if self.i < self.n:
            line = self.text.count("\n", 0, self.offs[self.i]) + 1
            where = "line %d" % line
        else:
            where = "end of file"
        raise ValueError("%s: %s (at %s)" % (self.src, msg, where))

    # -- token helpers ---------------------------------------------------
    def peek(self, k: int = 0):
        j = self.i + k
        if j < self.n:
            return self.kinds[j], self.vals[j]
        return None, None

    def next(self):
        if self.i >= self.n:
            self.error("unexpected end of file (truncated?)")
        j = self.i
        self.i += 1
        return self.kinds[j], self.vals[j]

    def expect_punct(self, ch: str):
        kind, val = self.next()
        if kind != _PUNCT or val != ch:
            self.i -= 1
            self.error("expected '%s', got %r" % (ch, val))

    def word(self) -> str:
        kind, val = self.next()
        if kind != _WORD:
            self.i -= 1
            self.error("expected a name, got %r" % val)
        return val

    def number(self) -> float:
        kind, val = self.next()
        if kind == _WORD:
            try:
                return float(val)
            except ValueError:
                try:
                    return float(int(val, 16)) if val[:2].lower() == "0x" else float(int(val, 0))
                except ValueError:
                    pass
        self.i -= 1
        self.error("expected a number, got %r" % val)

    def integer(self) -> int:
        kind, val = self.next()
        if kind == _WORD:
            try:
                if val[:2].lower() in ("0x",) or val[:3].lower() in ("-0x", "+0x"):
                    return int(val, 16)
                return int(val)
            except ValueError:
                try:
                    f = float(val)
                    if f == int(f):
                        return int(f)
                except (ValueError, OverflowError):
                    pass
        self.i -= 1
        self.error("expected an integer, got %r" % val)

    # -- nodes -----------------------------------------------------------
    def read_all(self) -> IvNode:
        root = IvNode("Separator")
        while self.i < self.n:
            node = self.read_node()
            if node is not None:
                root.children.append(node)
        return root

    def _read_node(self) -> IvNode | None:
        done, got = self._head()
        if done:
            return got
        cls, name = got
        self.expect_punct("{")
        types = _field_types(cls)
        node = IvNode(cls, name, known=types is not None)
        if name:
            self.defs[name] = node
        if types is None:
            self.skip_body()
            return node
        kit = _is_kit(cls) or cls == "NodeKitListPart"
        while True:
            kind, val = self.peek()
            if kind is None:
                self.error("unexpected end of file inside %s (missing '}')" % cls)
            if kind == _PUNCT and val == "}":
                self.i += 1
                return node
            if kind != _WORD:
                self.error("unexpected %r inside %s" % (val, cls))
            k2, v2 = self.peek(1)
            if val in ("DEF", "USE") or (k2 == _PUNCT and v2 == "{"):
                child = self.read_node()
                if child is not None:
                    node.children.append(child)
                continue
            self.i += 1
            if val == "fields" and k2 == _PUNCT and v2 == "[":
                self.skip_bracket()
                continue
            ftype = types.get(val)
            if ftype is None and kit:
                ftype = "SFNode"
            if ftype is None:
                self.skip_value()
                continue
            kind, nv = self.peek()
            if kind == _PUNCT and nv == "~":
                self.i += 1
                continue
            if kind == _PUNCT and nv == "=":
                self.i += 1
                self.skip_connection()
                continue
            value = self.read_value(ftype, val)
            kind, nv = self.peek()
            if kind == _PUNCT and nv == "~":
                self.i += 1
            elif kind == _PUNCT and nv == "=":
                self.i += 1
                self.skip_connection()
            node.fields[val] = value

    def skip_connection(self):
        # "= Container { ... } . fieldName" (or ".fieldName" as one word)
        self.read_node()
        kind, val = self.next()
        if kind == _WORD and val.startswith(".") and len(val) > 1:
            return
        if kind == _WORD and val == ".":
            self.word()
            return
        self.i -= 1
        self.error("bad field connection")

    def skip_body(self):
        """Skip to the '}' matching an already consumed '{'."""
        depth = 1
        kinds, vals = self.kinds, self.vals
        while self.i < self.n:
            k = kinds[self.i]
            v = vals[self.i]
            self.i += 1
            if k == _PUNCT:
                if v == "{":
                    depth += 1
                elif v == "}":
                    depth -= 1
                    if depth == 0:
                        return
            elif k == _WORD and v == "DEF" and self.i + 1 < self.n \
                    and kinds[self.i] == _WORD:
                # keep names defined inside skipped nodes resolvable
                nm = vals[self.i]
                cls = vals[self.i + 1] if kinds[self.i + 1] == _WORD else "Unknown"
                self.defs.setdefault(nm, IvNode(cls, nm, known=False))
        self.error("unexpected end of file (unbalanced braces)")

    def skip_bracket(self):
        self.expect_punct("[")
        depth = 1
        while self.i < self.n:
            k, v = self.kinds[self.i], self.vals[self.i]
            self.i += 1
            if k == _PUNCT:
                if v in "[{(":
                    depth += 1
                elif v in "]})":
                    depth -= 1
                    if depth == 0:
                        return
        self.error("unexpected end of file (unbalanced '[')")

    def skip_value(self):
        """Skip the value of a field whose type is unknown."""
        kind, val = self.peek()
        if kind is None:
            self.error("unexpected end of file")
        if kind == _PUNCT:
            if val == "[":
                self.skip_bracket()
            elif val == "(":
                depth = 0
                while True:
                    k, v = self.next()
                    if k == _PUNCT and v == "(":
                        depth += 1
                    elif k == _PUNCT and v == ")":
                        depth -= 1
                        if depth == 0:
                            break
            elif val == "~":
                self.i += 1
            elif val == "=":
                self.i += 1
                self.skip_connection()
            else:
                self.error("unexpected %r" % val)
            return
        if kind == _STR:
            self.i += 1
            return
        k2, v2 = self.peek(1)
        if val in ("DEF", "USE") or (k2 == _PUNCT and v2 == "{"):
            self.read_node()
            return
        # numbers (any count) or a single identifier
        if _is_number(val):
            while True:
                kind, val = self.peek()
                if kind == _WORD and _is_number(val):
                    self.i += 1
                else:
                    break
        else:
            self.i += 1

    def read_value(self, ftype: str, fname: str):
        if ftype.startswith("MF"):
            single = "SF" + ftype[2:]
            kind, val = self.peek()
            if kind == _PUNCT and val == "[":
                self.i += 1
                out = []
                while True:
                    kind, val = self.peek()
                    if kind is None:
                        self.error("unexpected end of file in %s" % fname)
                    if kind == _PUNCT and val == "]":
                        self.i += 1
                        break
                    before = self.i
                    v = self.read_single(single, fname)
                    if self.i == before:  # pragma: no cover - safety
                        self.error("cannot parse value of %s" % fname)
                    if not (single == "SFNode" and v is None):
                        out.append(v)
                return out
            v = self.read_single(single, fname)
            return [] if (single == "SFNode" and v is None) else [v]
        return self.read_single(ftype, fname)

    def read_single(self, ftype: str, fname: str):
        k = _SF_FLOATS.get(ftype)
        if k is not None:
            if k == 1:
                return self.number()
            return tuple(self.number() for _ in range(k))
        if ftype in _SF_INTS or ftype in _SF_UINTS:
            if ftype == "SFBool":
                kind, val = self.peek()
                if kind == _WORD and val in ("TRUE", "FALSE"):
                    self.i += 1
                    return 1 if val == "TRUE" else 0
            return self.integer()
        if ftype in ("SFEnum", "SFName"):
            kind, val = self.next()
            if kind in (_WORD, _STR):
                return val
            self.i -= 1
            self.error("bad value for %s: %r" % (fname, val))
        if ftype == "SFString":
            kind, val = self.next()
            if kind in (_WORD, _STR):
                return val
            self.i -= 1
            self.error("bad string value for %s: %r" % (fname, val))
        if ftype == "SFBitMask":
            kind, val = self.next()
            if kind == _WORD:
                return [val]
            if kind == _PUNCT and val == "(":
                names = []
                while True:
                    kind, val = self.next()
                    if kind == _PUNCT and val == ")":
                        return names
                    if kind == _PUNCT and val == "|":
                        continue
                    if kind != _WORD:
                        self.i -= 1
                        self.error("bad bit mask value for %s" % fname)
                    names.append(val)
            self.i -= 1
            self.error("bad bit mask value for %s: %r" % (fname, val))
        if ftype == "SFNode":
            return self.read_node()
        if ftype == "SFTime":
            return self.number()
        if ftype == "SFImage":
            w = self.integer()
            h = self.integer()
            nc = self.integer()
            if w < 0 or h < 0 or nc < 0 or nc > 4:
                self.error("bad SFImage size %dx%dx%d" % (w, h, nc))
            for _ in range(w * h):
                self.integer()
            return (w, h, nc)
        self.error("unsupported field type %s (field %s)" % (ftype, fname))


def _is_number(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        if s[:2].lower() == "0x":
            try:
                int(s, 16)
                return True
            except ValueError:
                return False
        return False


# --------------------------------------------------------------------------
# File level
# --------------------------------------------------------------------------

_HEADER_RE = re.compile(rb"#(Inventor|VRML) V(\d+)\.(\d+) (ascii|binary|utf8)")


def read_iv(path: str) -> IvNode:
    """Parse an Inventor file and return a root Separator node."""
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as e:
        raise ValueError("%s: cannot read file: %s" % (path, e)) from None
    return parse_bytes(data, path)


def parse_bytes(data: bytes, src: str = "<iv>") -> IvNode:
    nl = data.find(b"\n")
    header = data[:nl if nl >= 0 else min(len(data), 80)]
    m = _HEADER_RE.match(header)
    if not m:
        raise ValueError("%s: not an Open Inventor file (header %r)"
                         % (src, header[:40]))
    fmt_name = m.group(1).decode()
    version = float("%s.%s" % (m.group(2).decode(), m.group(3).decode()))
    encoding = m.group(4).decode()
    if fmt_name == "VRML" and version >= 2.0:
        raise ValueError("%s: VRML 2.0 / VRML97 is not supported" % src)
    try:
        if encoding == "binary":
            if nl < 0:
                raise ValueError("%s: truncated binary header" % src)
            pos = nl + 1
            # the binary body starts at the next 4-byte boundary
            pos = (pos + 3) & ~3
            reader = _BinaryReader(data, pos, version, src)
            return reader.read_all()
        text = data[nl + 1:].decode("latin-1") if nl >= 0 else ""
        reader = _AsciiReader(text, src, version)
        return reader.read_all()
    except RecursionError:
        raise ValueError("%s: scene graph nested too deeply" % src) from None


# --------------------------------------------------------------------------
# Matrix helpers (row-vector convention, 4x4 as flat 16-tuples, row major)
# --------------------------------------------------------------------------

_IDENTITY = (1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0,
             0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0)


def _mul(a, b):
    """a * b for row-major 4x4 flat tuples."""
    return tuple(
        a[r * 4] * b[c] + a[r * 4 + 1] * b[4 + c] + a[r * 4 + 2] * b[8 + c]
        + a[r * 4 + 3] * b[12 + c]
        for r in range(4) for c in range(4))


def _translate(t):
    return (1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0,
            float(t[0]), float(t[1]), float(t[2]), 1.0)


def _scale(s):
    return (float(s[0]), 0.0, 0.0, 0.0, 0.0, float(s[1]), 0.0, 0.0,
            0.0, 0.0, float(s[2]), 0.0, 0.0, 0.0, 0.0, 1.0)


def _rotate(rot, inverse=False):
    """Row-vector matrix for an (axis x, y, z, angle) rotation."""
    x, y, z, ang = (float(v) for v in rot)
    ln = math.sqrt(x * x + y * y + z * z)
    if ln < 1e-12 or ang == 0.0:
        return _IDENTITY
    x, y, z = x / ln, y / ln, z / ln
    if inverse:
        ang = -ang
    c = math.cos(ang)
    s = math.sin(ang)
    t = 1.0 - c
    # column-vector rotation R; row-vector matrix is R transposed
    r00 = t * x * x + c
    r01 = t * x * y - s * z
    r02 = t * x * z + s * y
    r10 = t * x * y + s * z
    r11 = t * y * y + c
    r12 = t * y * z - s * x
    r20 = t * x * z - s * y
    r21 = t * y * z + s * x
    r22 = t * z * z + c
    return (r00, r10, r20, 0.0,
            r01, r11, r21, 0.0,
            r02, r12, r22, 0.0,
            0.0, 0.0, 0.0, 1.0)


def _transform_matrix(node: IvNode):
    t = node.get("translation", (0.0, 0.0, 0.0))
    r = node.get("rotation", (0.0, 0.0, 1.0, 0.0))
    s = node.get("scaleFactor", (1.0, 1.0, 1.0))
    so = node.get("scaleOrientation", (0.0, 0.0, 1.0, 0.0))
    c = node.get("center", (0.0, 0.0, 0.0))
    m = _translate((-c[0], -c[1], -c[2]))
    if tuple(s) != (1.0, 1.0, 1.0):
        m = _mul(m, _rotate(so, inverse=True))
        m = _mul(m, _scale(s))
        m = _mul(m, _rotate(so))
    m = _mul(m, _rotate(r))
    m = _mul(m, _translate(t))
    m = _mul(m, _translate(c))
    return m


def _xform(p, m):
    x, y, z = p
    px = x * m[0] + y * m[4] + z * m[8] + m[12]
    py = x * m[1] + y * m[5] + z * m[9] + m[13]
    pz = x * m[2] + y * m[6] + z * m[10] + m[14]
    w = x * m[3] + y * m[7] + z * m[11] + m[15]
    if w != 1.0 and abs(w) > 1e-12:
        return (px / w, py / w, pz / w)
    return (px, py, pz)


# --------------------------------------------------------------------------
# Primitive tessellation (local coordinates, CCW outward triangles)
# --------------------------------------------------------------------------

_SEGMENTS = 24
_RINGS = 12


def _cube(w, h, d):
    x, y, z = w / 2.0, h / 2.0, d / 2.0
    pts = [(-x, -y, -z), (x, -y, -z), (x, y, -z), (-x, y, -z),
           (-x, -y, z), (x, -y, z), (x, y, z), (-x, y, z)]
    quads = [(4, 5, 6, 7), (1, 0, 3, 2), (5, 1, 2, 6), (0, 4, 7, 3),
             (7, 6, 2, 3), (0, 1, 5, 4)]
    tris = []
    for a, b, c, e in quads:
        tris.append((a, b, c))
        tris.append((a, c, e))
    return pts, tris


def _sphere(r):
    pts = [(0.0, r, 0.0)]
    for i in range(1, _RINGS):
        phi = math.pi * i / _RINGS
        y = r * math.cos(phi)
        rr = r * math.sin(phi)
        for j in range(_SEGMENTS):
            th = 2.0 * math.pi * j / _SEGMENTS
            pts.append((rr * math.sin(th), y, rr * math.cos(th)))
    pts.append((0.0, -r, 0.0))
    bottom = len(pts) - 1
    tris = []

    def ring(i, j):
        return 1 + (i - 1) * _SEGMENTS + (j % _SEGMENTS)

    for j in range(_SEGMENTS):
        tris.append((0, ring(1, j), ring(1, j + 1)))
    for i in range(1, _RINGS - 1):
        for j in range(_SEGMENTS):
            a, b = ring(i, j), ring(i, j + 1)
            c, d = ring(i + 1, j), ring(i + 1, j + 1)
            tris.append((a, c, d))
            tris.append((a, d, b))
    for j in range(_SEGMENTS):
        tris.append((bottom, ring(_RINGS - 1, j + 1), ring(_RINGS - 1, j)))
    return pts, tris


def _parts_mask(node: IvNode, default: int) -> int:
    names = node.get("parts")
    if names is None:
        return default
    table = _BITMASK_VALUES["parts"]
    m = 0
    for nm in names:
        m |= table.get(nm, 0)
    return m


def _cylinder(r, h, parts):
    y0, y1 = -h / 2.0, h / 2.0
    pts = []
    for j in range(_SEGMENTS):
        th = 2.0 * math.pi * j / _SEGMENTS
        x, z = r * math.sin(th), r * math.cos(th)
        pts.append((x, y0, z))
        pts.append((x, y1, z))
    tris = []
    n = _SEGMENTS
    if parts & 1:
        for j in range(n):
            a, b = 2 * j, 2 * j + 1
            c, d = 2 * ((j + 1) % n), 2 * ((j + 1) % n) + 1
            tris.append((a, c, d))
            tris.append((a, d, b))
    if parts & 2:
        top = len(pts)
        pts.append((0.0, y1, 0.0))
        for j in range(n):
            tris.append((top, 2 * j + 1, 2 * ((j + 1) % n) + 1))
    if parts & 4:
        bot = len(pts)
        pts.append((0.0, y0, 0.0))
        for j in range(n):
            tris.append((bot, 2 * ((j + 1) % n), 2 * j))
    return pts, tris


def _cone(r, h, parts):
    y0, y1 = -h / 2.0, h / 2.0
    n = _SEGMENTS
    pts = []
    for j in range(n):
        th = 2.0 * math.pi * j / n
        pts.append((r * math.sin(th), y0, r * math.cos(th)))
    tris = []
    if parts & 1:
        apex = len(pts)
        pts.append((0.0, y1, 0.0))
        for j in range(n):
            tris.append((j, (j + 1) % n, apex))
    if parts & 4:
        bot = len(pts)
        pts.append((0.0, y0, 0.0))
        for j in range(n):
            tris.append((bot, (j + 1) % n, j))
    return pts, tris


# --------------------------------------------------------------------------
# NURBS evaluation
# --------------------------------------------------------------------------

def _basis_funcs(knots, order, t):
    """Values of all B-spline basis functions of the given order at t."""
    n = len(knots) - order  # number of control points
    deg = order - 1
    lo, hi = knots[deg], knots[n]
    if t >= hi:
        span = n - 1
        while span > deg and knots[span] >= knots[span + 1]:
            span -= 1
    else:
        span = deg
        while span < n - 1 and knots[span + 1] <= t:
            span += 1
    # Cox-de Boor (triangular scheme, "The NURBS Book" A2.2)
    N = [0.0] * order
    N[0] = 1.0
    left = [0.0] * order
    right = [0.0] * order
    for j in range(1, order):
        left[j] = t - knots[span + 1 - j]
        right[j] = knots[span + j] - t
        saved = 0.0
        for r in range(j):
            den = right[r + 1] + left[j - r]
            tmp = N[r] / den if den != 0.0 else 0.0
            N[r] = saved + right[r + 1] * tmp
            saved = left[j - r] * tmp
        N[j] = saved
    return span - deg, N, (lo, hi)


def _nurbs_surface(node: IvNode, ctrl4):
    nu = int(node.get("numUControlPoints", 0))
    nv = int(node.get("numVControlPoints", 0))
    uk = [float(v) for v in node.get("uKnotVector", [])]
    vk = [float(v) for v in node.get("vKnotVector", [])]
    if nu < 2 or nv < 2 or nu * nv > len(ctrl4):
        return [], []
    ou, ov = len(uk) - nu, len(vk) - nv
    if ou < 2 or ov < 2 or ou > nu or ov > nv:
        return [], []
    if any(uk[i] > uk[i + 1] for i in range(len(uk) - 1)) or \
            any(vk[i] > vk[i + 1] for i in range(len(vk) - 1)):
        return [], []
    su = max(8, min(48, 4 * (nu - ou + 1)))
    sv = max(8, min(48, 4 * (nv - ov + 1)))
    u0, u1 = uk[ou - 1], uk[nu]
    v0, v1 = vk[ov - 1], vk[nv]
    if u1 <= u0 or v1 <= v0:
        return [], []
    ub = [_basis_funcs(uk, ou, u0 + (u1 - u0) * i / su) for i in range(su + 1)]
    vb = [_basis_funcs(vk, ov, v0 + (v1 - v0) * j / sv) for j in range(sv + 1)]
    pts = []
    for j in range(sv + 1):
        vs, vn, _ = vb[j]
        for i in range(su + 1):
            us, un, _ = ub[i]
            x = y = z = w = 0.0
            for b in range(ov):
                row = (vs + b) * nu
                for a in range(ou):
                    wt = un[a] * vn[b]
                    if wt == 0.0:
                        continue
                    cx, cy, cz, cw = ctrl4[row + us + a]
                    x += wt * cx
                    y += wt * cy
                    z += wt * cz
                    w += wt * cw
            if abs(w) < 1e-12:
                w = 1.0
            pts.append((x / w, y / w, z / w))
    tris = []
    stride = su + 1
    for j in range(sv):
        for i in range(su):
            a = j * stride + i
            b = a + 1
            c = a + stride + 1
            d = a + stride
            tris.append((a, b, c))
            tris.append((a, c, d))
    return pts, tris


# --------------------------------------------------------------------------
# Scene traversal -> triangle soup
# --------------------------------------------------------------------------

class _State:
    __slots__ = ("matrix", "coords", "coords4", "color", "cw", "filled")

    def __init__(self):
        self.matrix = _IDENTITY
        self.coords = None     # list of (x, y, z)
        self.coords4 = None    # list of (x, y, z, w) for NURBS
        self.color = (0.8, 0.8, 0.8)
        self.cw = False        # ShapeHints vertexOrdering CLOCKWISE
        self.filled = True     # DrawStyle FILLED (LINES/POINTS/INVISIBLE: no faces)

    def copy(self):
        s = _State.__new__(_State)
        s.matrix = self.matrix
        s.coords = self.coords
        s.coords4 = self.coords4
        s.color = self.color
        s.cw = self.cw
        s.filled = self.filled
        return s


def _rgba_color(v):
    v = int(v) & 0xFFFFFFFF
    return ((v >> 24) / 255.0, ((v >> 16) & 0xFF) / 255.0,
            ((v >> 8) & 0xFF) / 255.0)


class _Builder:
    def __init__(self, src: str):
        self.src = src
        self.verts: list[tuple] = []
        self.faces: dict[str, list[tuple]] = {}
        self.mat_names: dict[tuple, str] = {}
        self.vcache: dict[tuple, tuple] = {}
        self.active: set[int] = set()
        self.file_stack: list[str] = [os.path.abspath(src)]
        self.file_cache: dict[str, IvNode] = {}
        self.nshapes = 0
        self.ntris = 0

    # -- output ----------------------------------------------------------
    def material(self, color) -> str:
        key = tuple(round(max(0.0, min(1.0, float(c))), 4) for c in color[:3])
        nm = self.mat_names.get(key)
        if nm is None:
            nm = "mat%d" % len(self.mat_names)
            self.mat_names[key] = nm
            self.faces[nm] = []
        return nm

    def emit(self, st: _State, pts, tris, key=None, flip=False):
        """Add triangles (index triples into pts) under the state's matrix."""
        if not tris or not st.filled:
            return
        m = st.matrix
        if key is not None:
            ck = (id(key), id(m))
            entry = self.vcache.get(ck)
            if entry is None:
                entry = (key, m, {})
                self.vcache[ck] = entry
            remap = entry[2]
        else:
            remap = {}
        verts = self.verts
        npts = len(pts)
        self.ntris += len(tris)
        if self.ntris > _MAX_TRIANGLES:
            raise ValueError("%s: more than %d triangles (runaway instancing?)"
                             % (self.src, _MAX_TRIANGLES))
        out = self.faces[self.material(st.color)]
        for tri in tris:
            g = []
            for idx in tri:
                if idx < 0 or idx >= npts:
                    raise ValueError("%s: vertex index %d out of range (%d points)"
                                     % (self.src, idx, npts))
                gi = remap.get(idx)
                if gi is None:
                    gi = len(verts)
                    p = pts[idx]
                    q = _xform((float(p[0]), float(p[1]), float(p[2])), m)
                    if not (math.isfinite(q[0]) and math.isfinite(q[1])
                            and math.isfinite(q[2])):
                        raise ValueError("%s: non-finite vertex coordinate"
                                         % self.src)
                    verts.append(q)
                    remap[idx] = gi
                g.append(gi)
            a, b, c = g
            if a == b or b == c or a == c:
                continue
            out.append((a, c, b) if flip else (a, b, c))

    # -- traversal -------------------------------------------------------
    def traverse(self, node: IvNode | None, st: _State):
        if node is None:
            return
        nid = id(node)
        if nid in self.active:
            raise ValueError("%s: node %s (%s) contains itself via USE"
                             % (self.src, node.name or "?", node.cls))
        self.active.add(nid)
        try:
            self._traverse(node, st)
        finally:
            self.active.discard(nid)

    def children(self, node: IvNode, st: _State):
        for ch in node.children:
            self.traverse(ch, st)

    def _traverse(self, node: IvNode, st: _State):
        cls = node.cls
        f = node.fields
        if not node.known:
            alt = f.get("alternateRep")
            if isinstance(alt, IvNode):
                self.traverse(alt, st)
            return
        # ---- groups
        if cls in ("Separator", "Selection", "Annotation", "WWWAnchor"):
            self.children(node, st.copy())
        elif cls == "Group":
            self.children(node, st)
        elif cls == "TransformSeparator":
            saved = st.matrix
            self.children(node, st)
            st.matrix = saved
        elif cls in ("Switch", "Blinker"):
            which = int(f.get("whichChild", -1))
            if cls == "Blinker" and which < 0:
                which = 0
            if which == -3:
                self.children(node, st)
            elif 0 <= which < len(node.children):
                self.traverse(node.children[which], st)
        elif cls in ("LOD", "LevelOfDetail"):
            # highest detail; like Switch, LOD does not isolate state
            if node.children:
                self.traverse(node.children[0], st)
        elif cls == "Array":
            self.array(node, st)
        elif cls == "MultipleCopy":
            for mat in f.get("matrix", []):
                s2 = st.copy()
                s2.matrix = _mul(tuple(float(v) for v in mat), s2.matrix)
                self.children(node, s2)
        elif cls == "File":
            self.file(node, st)
        elif cls == "NodeKitListPart":
            self.traverse(f.get("containerNode"), st)
        elif _is_kit(cls):
            s2 = st.copy()
            for v in f.values():
                if isinstance(v, IvNode):
                    self.traverse(v, s2)
        # ---- transforms
        elif cls == "Transform":
            st.matrix = _mul(_transform_matrix(node), st.matrix)
        elif cls == "MatrixTransform":
            mat = f.get("matrix")
            if mat is not None:
                st.matrix = _mul(tuple(float(v) for v in mat), st.matrix)
        elif cls in ("Translation", "Shuttle"):
            t = f.get("translation")
            if t is not None:
                st.matrix = _mul(_translate(t), st.matrix)
        elif cls in ("Rotation", "Rotor", "Pendulum"):
            r = f.get("rotation")
            if r is not None:
                st.matrix = _mul(_rotate(r), st.matrix)
        elif cls == "RotationXYZ":
            ax = f.get("axis", "X")
            axis = {"X": (1, 0, 0), "Y": (0, 1, 0), "Z": (0, 0, 1)}.get(ax)
            if axis is None:
                raise ValueError("%s: bad RotationXYZ axis %r" % (self.src, ax))
            st.matrix = _mul(_rotate(axis + (float(f.get("angle", 0.0)),)),
                             st.matrix)
        elif cls == "Scale":
            s = f.get("scaleFactor")
            if s is not None:
                st.matrix = _mul(_scale(s), st.matrix)
        elif cls == "ResetTransform":
            what = f.get("whatToReset", ["TRANSFORM"])
            if "TRANSFORM" in what:
                st.matrix = _IDENTITY
        # ---- properties
        elif cls == "Coordinate3":
            pts = f.get("point")
            if pts is not None:
                st.coords = pts
                st.coords4 = None
        elif cls == "Coordinate4":
            pts = f.get("point")
            if pts is not None:
                st.coords4 = pts
                st.coords = [((x / w, y / w, z / w) if w else (x, y, z))
                             for (x, y, z, w) in pts]
        elif cls == "VertexProperty":
            self.vertex_property(node, st)
        elif cls == "Material":
            dc = f.get("diffuseColor")
            if dc:
                st.color = dc[0]
        elif cls == "BaseColor":
            dc = f.get("rgb")
            if dc:
                st.color = dc[0]
        elif cls == "PackedColor":
            rgba = f.get("orderedRGBA")
            if rgba:
                st.color = _rgba_color(rgba[0])
        elif cls == "DrawStyle":
            style = f.get("style")
            if style is not None:
                st.filled = (style == "FILLED")
        elif cls == "ShapeHints":
            vo = f.get("vertexOrdering")
            if vo is not None:
                st.cw = (vo == "CLOCKWISE")
        # ---- shapes
        elif cls == "Cube":
            pts, tris = _cube(float(f.get("width", 2.0)), float(f.get("height", 2.0)),
                              float(f.get("depth", 2.0)))
            self.emit(st, pts, tris)
        elif cls == "Sphere":
            pts, tris = _sphere(float(f.get("radius", 1.0)))
            self.emit(st, pts, tris)
        elif cls == "Cylinder":
            pts, tris = _cylinder(float(f.get("radius", 1.0)), float(f.get("height", 2.0)),
                                  _parts_mask(node, 7))
            self.emit(st, pts, tris)
        elif cls == "Cone":
            pts, tris = _cone(float(f.get("bottomRadius", 1.0)), float(f.get("height", 2.0)),
                              _parts_mask(node, 5))
            self.emit(st, pts, tris)
        elif cls in ("IndexedFaceSet", "FaceSet", "IndexedTriangleStripSet",
                     "TriangleStripSet", "QuadMesh"):
            self.vertex_shape(node, st)
        elif cls == "NurbsSurface":
            ctrl = st.coords4
            if ctrl is None and st.coords is not None:
                ctrl = [(x, y, z, 1.0) for (x, y, z) in st.coords]
            if ctrl:
                pts, tris = _nurbs_surface(node, ctrl)
                self.emit(st, pts, tris, flip=st.cw)
        # everything else: no geometry, no state change we care about

    def vertex_property(self, vp: IvNode, st: _State):
        pts = vp.get("vertex")
        if pts:
            st.coords = pts
            st.coords4 = None
        rgba = vp.get("orderedRGBA")
        if rgba:
            st.color = _rgba_color(rgba[0])

    def array(self, node: IvNode, st: _State):
        f = node.fields
        ns = [max(0, int(f.get("numElements%d" % k, 1))) for k in (1, 2, 3)]
        seps = [tuple(float(c) for c in f.get("separation%d" % k, d))
                for k, d in ((1, (1, 0, 0)), (2, (0, 1, 0)), (3, (0, 0, 1)))]
        total = ns[0] * ns[1] * ns[2]
        if total > 100000:
            raise ValueError("%s: Array with %d copies" % (self.src, total))
        origin = f.get("origin", "FIRST")
        off = [0.0, 0.0, 0.0]
        if origin in ("CENTER", "LAST"):
            fac = 0.5 if origin == "CENTER" else 1.0
            for k in range(3):
                for c in range(3):
                    off[c] += fac * (ns[k] - 1) * seps[k][c]
        for i in range(ns[0]):
            for j in range(ns[1]):
                for k in range(ns[2]):
                    t = [i * seps[0][c] + j * seps[1][c] + k * seps[2][c] - off[c]
                         for c in range(3)]
                    s2 = st.copy()
                    s2.matrix = _mul(_translate(t), s2.matrix)
                    self.children(node, s2)

    def file(self, node: IvNode, st: _State):
        name = node.get("name")
        if not name:
            return
        base = os.path.dirname(self.file_stack[-1])
        cands = [name] if os.path.isabs(name) else [os.path.join(base, name)]
        # Files written on SGI machines refer to e.g.
        # /usr/share/data/models/chess/chessboard.iv: also look for the
        # trailing path components next to the including file and in its
        # parent folders.
        parts = [p for p in re.split(r"[\\/]+", name) if p and p != "."]
        anc = base
        for _ in range(4):
            for k in range(1, min(4, len(parts)) + 1):
                cands.append(os.path.join(anc, *parts[-k:]))
            parent = os.path.dirname(anc)
            if parent == anc:
                break
            anc = parent
        path = next((c for c in cands if os.path.isfile(c)), None)
        if path is None:
            raise ValueError("%s: File node refers to missing file %r"
                             % (self.src, name))
        path = os.path.abspath(path)
        if path in self.file_stack or len(self.file_stack) > _MAX_FILE_DEPTH:
            raise ValueError("%s: recursive File reference %r" % (self.src, name))
        root = self.file_cache.get(path)
        if root is None:
            root = read_iv(path)
            self.file_cache[path] = root
        self.file_stack.append(path)
        try:
            # SoFile children are traversed like a Group (no state isolation)
            self.children(root, st)
        finally:
            self.file_stack.pop()

    def vertex_shape(self, node: IvNode, st: _State):
        f = node.fields
        cls = node.cls
        vp = f.get("vertexProperty")
        if isinstance(vp, IvNode):
            st = st.copy()
            self.vertex_property(vp, st)
        coords = st.coords
        if not coords:
            return
        tris = []
        if cls == "IndexedFaceSet":
            poly = []
            for idx in f.get("coordIndex", []):
                if idx < 0:
                    for k in range(1, len(poly) - 1):
                        tris.append((poly[0], poly[k], poly[k + 1]))
                    poly = []
                else:
                    poly.append(idx)
            for k in range(1, len(poly) - 1):
                tris.append((poly[0], poly[k], poly[k + 1]))
        elif cls == "IndexedTriangleStripSet":
            strip = []
            for idx in list(f.get("coordIndex", [])) + [-1]:
                if idx < 0:
                    for k in range(len(strip) - 2):
                        if k % 2 == 0:
                            tris.append((strip[k], strip[k + 1], strip[k + 2]))
                        else:
                            tris.append((strip[k + 1], strip[k], strip[k + 2]))
                    strip = []
                else:
                    strip.append(idx)
        elif cls in ("FaceSet", "TriangleStripSet"):
            start = int(f.get("startIndex", 0))
            nums = f.get("numVertices", [-1])
            cur = start
            for nv in nums:
                nv = int(nv)
                if nv < 0:
                    nv = len(coords) - cur
                if cur + nv > len(coords):
                    raise ValueError("%s: %s needs %d vertices, only %d"
                                     % (self.src, cls, cur + nv, len(coords)))
                if cls == "FaceSet":
                    for k in range(1, nv - 1):
                        tris.append((cur, cur + k, cur + k + 1))
                else:
                    for k in range(nv - 2):
                        a = cur + k
                        if k % 2 == 0:
                            tris.append((a, a + 1, a + 2))
                        else:
                            tris.append((a + 1, a, a + 2))
                cur += nv
        elif cls == "QuadMesh":
            start = int(f.get("startIndex", 0))
            rows = int(f.get("verticesPerColumn", 1))
            cols = int(f.get("verticesPerRow", 1))
            if rows >= 2 and cols >= 2:
                if start + rows * cols > len(coords):
                    raise ValueError("%s: QuadMesh needs %d vertices, only %d"
                                     % (self.src, start + rows * cols, len(coords)))
                for r in range(rows - 1):
                    for c in range(cols - 1):
                        a = start + r * cols + c
                        b = a + cols
                        tris.append((a, b, b + 1))
                        tris.append((a, b + 1, a + 1))
        self.nshapes += 1
        self.emit(st, coords, tris, key=coords, flip=st.cw)


# --------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------

def _fmt(v: float) -> str:
    s = "%.6g" % v
    return "0" if s == "-0" else s


def to_obj(src: str, out_obj: str) -> dict:
    """Convert the Inventor file ``src`` to ``out_obj`` (+ ``.mtl`` beside it).

    Returns ``{"vertices": n, "faces": n}`` (faces are triangles).
    Raises ``ValueError`` for malformed, truncated or unsupported input.
    """
    root = read_iv(src)
    b = _Builder(src)
    try:
        b.traverse(root, _State())
    except RecursionError:
        raise ValueError("%s: scene graph nested too deeply" % src) from None
    # drop unused vertices? all emitted vertices are referenced by a face
    # unless every face of a shape was degenerate; compact to be safe.
    used = bytearray(len(b.verts))
    nfaces = 0
    for tris in b.faces.values():
        nfaces += len(tris)
        for t in tris:
            used[t[0]] = used[t[1]] = used[t[2]] = 1
    newidx = [0] * len(b.verts)
    n = 0
    for i, u in enumerate(used):
        if u:
            n += 1
            newidx[i] = n      # 1-based
    mtl_path = os.path.splitext(out_obj)[0] + ".mtl"
    mtl_name = os.path.basename(mtl_path)
    out_dir = os.path.dirname(os.path.abspath(out_obj))
    os.makedirs(out_dir, exist_ok=True)
    with open(out_obj, "w", encoding="ascii") as fh:
        fh.write("# converted from %s by tools/meshconv/iv.py\n"
                 % os.path.basename(src))
        fh.write("mtllib %s\n" % mtl_name)
        w = fh.write
        for i, p in enumerate(b.verts):
            if used[i]:
                w("v %s %s %s\n" % (_fmt(p[0]), _fmt(p[1]), _fmt(p[2])))
        for nm, tris in b.faces.items():
            if not tris:
                continue
            w("usemtl %s\n" % nm)
            for a, bb, c in tris:
                w("f %d %d %d\n" % (newidx[a], newidx[bb], newidx[c]))
    with open(mtl_path, "w", encoding="ascii") as fh:
        for color, nm in b.mat_names.items():
            if not b.faces.get(nm):
                continue
            fh.write("newmtl %s\nKd %s %s %s\n\n"
                     % (nm, _fmt(color[0]), _fmt(color[1]), _fmt(color[2])))
    return {"vertices": n, "faces": nfaces}


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.stderr.write("usage: iv.py INPUT.iv OUTPUT.obj\n")
        sys.exit(2)
    print(to_obj(sys.argv[1], sys.argv[2]))
