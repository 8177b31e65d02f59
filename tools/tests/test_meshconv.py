"""tools/meshconv: the PMD reader and 0 A.D. actor assembly on hand-made files (a prop
hung at a prop point, the winding turned counter-clockwise, bad files named), and
Trigger Rally's wheel placement. Run: python3 -m pytest tools/tests/test_meshconv.py"""

import io
import os
import struct
import sys
import zipfile

import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
from meshconv import assemble, pmd  # noqa: E402


def pmd_bytes(verts, faces, props=(), version=4):
    body = struct.pack("<I", len(verts))
    if version >= 4:
        body += struct.pack("<I", 1)
    for p in verts:
        body += struct.pack("<6f2f4B4f", *p, 0.0, 0.0, 1.0, 0.0, 0.0, 255, 255, 255, 255, 0, 0, 0, 0)
    body += struct.pack("<I", len(faces)) + b"".join(struct.pack("<3H", *f) for f in faces)
    body += struct.pack("<I", 0)
    if version >= 2:
        body += struct.pack("<I", len(props))
        for name, t, q in props:
            body += struct.pack("<I", len(name)) + name.encode() + struct.pack("<7fB", *t, *q, 255)
    return b"PSMD" + struct.pack("<II", version, len(body)) + body


# A triangle in the y = 0 plane, clockwise seen from +z as PMD stores it.
TRI = [(0.0, 0.0, 0.0), (0.0, 1.0, 0.0), (1.0, 0.0, 0.0)]


def test_read_pmd_gives_vertices_faces_and_prop_points():
    data = pmd_bytes(TRI, [(0, 1, 2)], [("mast", (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0))])
    pos, nrm, uvs, faces, props = pmd.read_pmd(data)
    assert pos == [tuple(p) for p in TRI] and faces == [(0, 1, 2)]
    assert props["mast"][0] == (1.0, 2.0, 3.0)
    assert pmd.read_pmd(pmd_bytes(TRI, [(0, 1, 2)], version=3))[3] == [(0, 1, 2)]


@pytest.mark.parametrize("cut", [4, 20, 60])
def test_truncated_and_wrong_files_are_named_errors(cut):
    data = pmd_bytes(TRI, [(0, 1, 2)])
    with pytest.raises(pmd.PmdError, match="hull"):
        pmd.read_pmd(data[:cut], "hull")
    with pytest.raises(pmd.PmdError, match="out of 3 vertices"):
        pmd.read_pmd(pmd_bytes(TRI, [(0, 1, 7)]), "hull")


def actor(mesh, props=""):
    return (f'<actor version="1"><group><variant><mesh>{mesh}</mesh><props>{props}</props>'
            f'<textures><texture file="structural/x.png" name="baseTex"/></textures>'
            f"</variant></group></actor>").encode()


def test_actor_hangs_props_at_their_points_and_turns_the_winding(tmp_path):
    buf = io.BytesIO()
    quarter_z = (0.0, 0.0, 0.7071068, 0.7071068)  # 90° about +z
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr("art/actors/structures/boat.xml", actor(
            "structural/hull.dae", '<prop actor="props/sail.xml" attachpoint="mast"/>'
            '<prop actor="props/bolt_projectile.xml" attachpoint="mast"/>'))
        z.writestr("art/actors/props/sail.xml", actor("props/sail.dae"))
        z.writestr("art/actors/props/bolt_projectile.xml", actor("props/bolt.dae"))
        z.writestr("art/meshes/structural/hull.dae.cached.pmd",
                   pmd_bytes(TRI, [(0, 1, 2)], [("mast", (0.0, 0.0, 5.0), quarter_z)]))
        z.writestr("art/meshes/props/sail.dae.cached.pmd", pmd_bytes(TRI, [(0, 1, 2)]))
        z.writestr("art/textures/skins/structural/x.png.cached.dds", b"DDS fake")
    with zipfile.ZipFile(buf) as z:
        out = tmp_path / "m.obj"
        r = pmd.actor_to_obj(z, "structures/boat.xml", str(out))
    assert r["parts"] == 2 and r["vertices"] == 6 and r["faces"] == 2  # the projectile left out
    assert r["textures"] == ["x.dds"] and (tmp_path / "x.dds").read_bytes() == b"DDS fake"
    lines = out.read_text().splitlines()
    v = [tuple(round(float(c), 4) for c in ln.split()[1:]) for ln in lines if ln.startswith("v ")]
    # The sail: turned a quarter about +z, then lifted 5 up the mast.
    assert v[3:] == [(0.0, 0.0, 5.0), (-1.0, 0.0, 5.0), (0.0, 1.0, 5.0)]
    faces = [ln.split()[1:] for ln in lines if ln.startswith("f ")]
    assert [c.split("/")[0] for c in faces[0]] == ["1", "3", "2"]  # counter-clockwise from +z


def test_an_actor_without_its_mesh_is_a_named_error(tmp_path):
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr("art/actors/boat.xml", actor("structural/gone.dae"))
    with zipfile.ZipFile(buf) as z, pytest.raises(pmd.PmdError, match="gone.dae"):
        pmd.actor_to_obj(z, "boat.xml", str(tmp_path / "m.obj"))


def test_trigger_wheels_are_scaled_by_their_radius_and_placed(tmp_path):
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr("vehicles/c/c.vehicle", """<vehicle><genparams wheelmodel="w.obj"
            wheelscale="0.5"/><part pos="0, 0, 1" model="b.obj" scale="2">
            <wheel pos="1, 2, 0" radius="0.4"/><wheel pos="-1, 2, 0" radius="0.4"/>
            </part></vehicle>""")
        z.writestr("vehicles/c/b.obj", "v 1 1 1\nv 0 0 0\nv 1 0 0\nf 1 2 3\n")
        z.writestr("vehicles/c/w.obj", "v 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\n")
    with zipfile.ZipFile(buf) as z:
        r = assemble.trigger_vehicle_to_obj(z, "vehicles/c/c.vehicle", str(tmp_path / "m.obj"))
    assert r["vertices"] == 9 and r["faces"] == 3
    text = (tmp_path / "m.obj").read_text().splitlines()
    v = [tuple(float(c) for c in ln.split()[1:]) for ln in text if ln.startswith("v ")]
    assert v[0] == (2.0, 2.0, 3.0)  # body: scale 2, then the part's position
    assert v[3] == (1.2, 2.0, 0.0)  # right wheel: 0.5 × 0.4 = 0.2 of its model, at its pos
    assert v[6] == (-1.2, 2.0, 0.0)  # left wheel mirrored
    f = [ln for ln in text if ln.startswith("f ")]
    assert f[2].split()[1:] == ["9", "8", "7"]  # the mirrored wheel's winding turned back
