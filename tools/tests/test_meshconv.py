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
from meshconv import assemble, dds, pmd  # noqa: E402


def dds_bytes(width, height, fourcc, levels, mips=None):
    """A DDS file: header, then the given levels' bytes. `fourcc` None: 32-bit BGRA."""
    if fourcc is None:
        pf = struct.pack("<II4sIIIII", 32, 0x41, b"\0\0\0\0", 32,
                         0x00FF0000, 0x0000FF00, 0x000000FF, 0xFF000000)
    else:
        pf = struct.pack("<II4sIIIII", 32, 0x4, fourcc, 0, 0, 0, 0, 0)
    head = struct.pack("<IIIIIII", 124, 0x1007, height, width, 0, 0, mips or len(levels))
    head += b"\0" * 44 + pf + b"\0" * 20
    assert len(head) == 124
    return b"DDS " + head + b"".join(levels)


def png_pixels(data):
    """(width, height, RGB rows) of an 8-bit RGB PNG with filter 0 rows (ours)."""
    import zlib
    w, h = struct.unpack(">II", data[16:24])
    body, pos = b"", 8
    while pos < len(data):
        n, kind = struct.unpack(">I4s", data[pos:pos + 8])
        if kind == b"IDAT":
            body += data[pos + 8:pos + 8 + n]
        pos += 12 + n
    raw = zlib.decompress(body)
    rows = [raw[y * (3 * w + 1) + 1:(y + 1) * (3 * w + 1)] for y in range(h)]
    return w, h, rows


# Pure red and pure blue in RGB 565; indices 0,1,2,3 in the first row, then all 0.
RED, BLUE = 0xF800, 0x001F


def test_dxt1_block_decodes_its_four_colours_and_the_punch_through_alpha():
    idx = 0b11100100  # pixels 0..3 of row 0 take colours 0, 1, 2, 3
    four = struct.pack("<HHI", RED, BLUE, idx)  # c0 > c1: four colours
    w, h, px = dds.decode(dds_bytes(4, 4, b"DXT1", [four]))
    assert (w, h) == (4, 4)
    assert [tuple(px[4 * i:4 * i + 4]) for i in range(4)] == [
        (255, 0, 0, 255), (0, 0, 255, 255), (170, 0, 85, 255), (85, 0, 170, 255)]
    three = struct.pack("<HHI", BLUE, RED, idx)  # c0 <= c1: three colours and transparent
    px = dds.decode(dds_bytes(4, 4, b"DXT1", [three]))[2]
    assert tuple(px[8:12]) == (127, 0, 127, 255) and tuple(px[12:16]) == (0, 0, 0, 0)
    assert tuple(px[16:20]) == (0, 0, 255, 255)  # row 1 starts with colour 0


def test_dxt5_alpha_ramp_and_the_mip_level_no_wider_than_asked():
    # alpha 255 → 0 in eight steps (a0 > a1), pixel i takes index i & 7
    bits = sum((i & 7) << (3 * i) for i in range(16))
    alpha = bytes((255, 0)) + bits.to_bytes(6, "little")
    block = alpha + struct.pack("<HHI", RED, RED, 0)
    big = block * 4  # 8x8 level: 2x2 blocks
    small = bytes((0, 0)) + bytes(6) + struct.pack("<HHI", BLUE, BLUE, 0)  # 4x4 level
    data = dds_bytes(8, 8, b"DXT5", [big, small])
    w, h, px = dds.decode(data, max_side=8)
    assert (w, h) == (8, 8) and [px[4 * i + 3] for i in range(4)] == [255, 0, 218, 182]
    w, h, px = dds.decode(data, max_side=4)
    assert (w, h) == (4, 4) and tuple(px[:4]) == (0, 0, 255, 0)


def test_bad_dds_files_are_named_errors():
    with pytest.raises(dds.DdsError, match="hull.dds: not a DDS"):
        dds.decode(b"PNG" + bytes(200), name="hull.dds")
    with pytest.raises(dds.DdsError, match="truncated"):
        dds.decode(dds_bytes(8, 8, b"DXT1", [bytes(8)]), name="hull.dds")
    with pytest.raises(dds.DdsError, match="ATI2"):
        dds.decode(dds_bytes(4, 4, b"ATI2", [bytes(16)]), name="hull.dds")


def test_player_colour_shows_where_the_texture_is_transparent():
    # 2x1 BGRA: opaque green, then fully transparent black
    data = dds_bytes(2, 1, None, [bytes((0, 255, 0, 255, 0, 0, 0, 0))])
    w, h, rows = png_pixels(dds.dds_to_png(data, under=(21, 55, 149)))
    assert (w, h) == (2, 1) and rows[0] == bytes((0, 255, 0, 21, 55, 149))
    rows = png_pixels(dds.dds_to_png(data))[2]
    assert rows[0] == bytes((0, 255, 0, 0, 0, 0))  # no player: the alpha is dropped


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


def actor(mesh, props="", material="player_trans.xml"):
    return (f'<actor version="1"><group><variant><mesh>{mesh}</mesh><props>{props}</props>'
            f'<textures><texture file="structural/x.png" name="baseTex"/></textures>'
            f"</variant></group><material>{material}</material></actor>").encode()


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
        z.writestr("art/textures/skins/structural/x.png.cached.dds",
                   dds_bytes(1, 1, None, [bytes((0, 0, 0, 0))]))
    with zipfile.ZipFile(buf) as z:
        out = tmp_path / "m.obj"
        r = pmd.actor_to_obj(z, "structures/boat.xml", str(out), player=(150, 20, 20))
    assert r["parts"] == 2 and r["vertices"] == 6 and r["faces"] == 2  # the projectile left out
    # A player material: the transparent texel shows the owner's colour, as a PNG.
    assert r["textures"] == ["x_player.png"]
    assert png_pixels((tmp_path / "x_player.png").read_bytes())[2] == [bytes((150, 20, 20))]
    assert "map_Kd x_player.png" in (tmp_path / "m.mtl").read_text()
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
