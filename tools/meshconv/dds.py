"""DirectDraw Surface (DDS) textures to PNG, in the standard library alone.

0 A.D. ships its skins as DXT1 and DXT5 DDS files. Our renderer reads PNG and JPEG only,
and Blender reads the DDS but not the game's material: where a `player_*` material's
texture is transparent the game paints the owner's colour, and a renderer that shows the
texture's own colour there draws the hull black. So the converter decodes the DDS, mixes in
a player colour where the material asks for one, and writes a PNG that both renderers read
the same way.

Read: DXT1 (with its 1-bit alpha), DXT3, DXT5 and uncompressed 24/32-bit RGB(A) with bit
masks; one mip level, the largest no wider than `max_side` (a 64–224 px crop gains nothing
from a 1024 px skin). Rows stay in the file's order (top row first), as in the DDS.
"""

import struct
import zlib

DDPF_ALPHAPIXELS = 0x1
DDPF_FOURCC = 0x4
DDPF_RGB = 0x40


class DdsError(ValueError):
    """A DDS file this reader cannot decode (the message names the problem)."""


def _565(c):
    return ((c >> 11) & 31) * 255 // 31, ((c >> 5) & 63) * 255 // 63, (c & 31) * 255 // 31


def _colour_block(b, o, four_always):
    """The 16 RGBA pixels of the DXT colour block at b[o:o+8]."""
    c0, c1, idx = struct.unpack_from("<HHI", b, o)
    p0, p1 = _565(c0), _565(c1)
    if c0 > c1 or four_always:
        p2 = tuple((2 * x + y) // 3 for x, y in zip(p0, p1))
        p3 = tuple((x + 2 * y) // 3 for x, y in zip(p0, p1))
        pal = (p0 + (255,), p1 + (255,), p2 + (255,), p3 + (255,))
    else:
        p2 = tuple((x + y) // 2 for x, y in zip(p0, p1))
        pal = (p0 + (255,), p1 + (255,), p2 + (255,), (0, 0, 0, 0))
    return [pal[(idx >> (2 * i)) & 3] for i in range(16)]


def _dxt5_alpha(b, o):
    a0, a1 = b[o], b[o + 1]
    bits = int.from_bytes(b[o + 2:o + 8], "little")
    if a0 > a1:
        pal = [a0, a1] + [((7 - i) * a0 + i * a1) // 7 for i in range(1, 7)]
    else:
        pal = [a0, a1] + [((5 - i) * a0 + i * a1) // 5 for i in range(1, 5)] + [0, 255]
    return [pal[(bits >> (3 * i)) & 7] for i in range(16)]


def _dxt3_alpha(b, o):
    bits = int.from_bytes(b[o:o + 8], "little")
    return [((bits >> (4 * i)) & 15) * 17 for i in range(16)]


def _shift(mask):
    """(right shift, maximum) that take a channel out of a pixel under `mask`."""
    if mask == 0:
        return 0, 0
    s = 0
    while not (mask >> s) & 1:
        s += 1
    return s, mask >> s


def decode(data, max_side=512, name="texture"):
    """(width, height, RGBA bytes) of the chosen mip level of a DDS file's bytes."""
    if len(data) < 128 or data[:4] != b"DDS ":
        raise DdsError(f"{name}: not a DDS file (no 'DDS ' magic or under 128 bytes)")
    size, _flags, height, width = struct.unpack_from("<IIII", data, 4)
    mips = max(1, struct.unpack_from("<I", data, 28)[0])
    pf_flags, fourcc, bits, rm, gm, bm, am = struct.unpack_from("<I4sIIIII", data, 80)
    if size != 124 or width == 0 or height == 0 or width > 16384 or height > 16384:
        raise DdsError(f"{name}: bad header (size {size}, {width}x{height})")
    off = 128
    if pf_flags & DDPF_FOURCC:
        kinds = {b"DXT1": 8, b"DXT3": 16, b"DXT5": 16}
        if fourcc not in kinds:
            raise DdsError(f"{name}: compression {fourcc!r} not read (DXT1/3/5 are)")
        block = kinds[fourcc]

        def level_bytes(w, h):
            return ((w + 3) // 4) * ((h + 3) // 4) * block
    elif pf_flags & DDPF_RGB and bits in (24, 32):
        fourcc = None

        def level_bytes(w, h):
            return w * h * (bits // 8)
    else:
        raise DdsError(f"{name}: pixel format not read (flags {pf_flags:#x}, {bits} bits)")
    w, h = width, height
    for _ in range(mips - 1):
        if max(w, h) <= max_side:
            break
        off += level_bytes(w, h)
        w, h = max(1, w // 2), max(1, h // 2)
    if off + level_bytes(w, h) > len(data):
        raise DdsError(f"{name}: truncated ({len(data)} bytes, level {w}x{h} needs "
                       f"{off + level_bytes(w, h)})")
    out = bytearray(w * h * 4)
    if fourcc is None:
        step = bits // 8
        shifts = [_shift(m) for m in (rm, gm, bm, am if pf_flags & DDPF_ALPHAPIXELS else 0)]
        for i in range(w * h):
            px = int.from_bytes(data[off + i * step:off + (i + 1) * step], "little")
            for c, (s, mx) in enumerate(shifts):
                out[4 * i + c] = ((px >> s) & mx) * 255 // mx if mx else 255
        return w, h, bytes(out)
    bw, bh = (w + 3) // 4, (h + 3) // 4
    for by in range(bh):
        for bx in range(bw):
            o = off + (by * bw + bx) * block
            if fourcc == b"DXT1":
                px = _colour_block(data, o, False)
            else:
                alpha = (_dxt5_alpha if fourcc == b"DXT5" else _dxt3_alpha)(data, o)
                px = [c[:3] + (a,) for c, a in zip(_colour_block(data, o + 8, True), alpha)]
            for i, p in enumerate(px):
                x, y = bx * 4 + (i & 3), by * 4 + (i >> 2)
                if x < w and y < h:
                    k = 4 * (y * w + x)
                    out[k:k + 4] = bytes(p)
    return w, h, bytes(out)


def flatten(rgba, under=None):
    """RGB bytes of RGBA bytes: mixed over the colour `under` where alpha < 255 (0 A.D.'s
    player colour: the game shows the texture where alpha is 255, the colour where it is 0),
    or with the alpha dropped when `under` is None."""
    out = bytearray(len(rgba) // 4 * 3)
    for i in range(len(rgba) // 4):
        r, g, b, a = rgba[4 * i:4 * i + 4]
        if under is not None and a < 255:
            r = (r * a + under[0] * (255 - a)) // 255
            g = (g * a + under[1] * (255 - a)) // 255
            b = (b * a + under[2] * (255 - a)) // 255
        out[3 * i:3 * i + 3] = bytes((r, g, b))
    return bytes(out)


def png_bytes(width, height, rgb):
    """An 8-bit RGB PNG of `rgb` (rows top first)."""
    def chunk(kind, body):
        return (struct.pack(">I", len(body)) + kind + body
                + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF))

    stride = width * 3
    raw = b"".join(b"\0" + rgb[y * stride:(y + 1) * stride] for y in range(height))
    return (b"\x89PNG\r\n\x1a\n"
            + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b""))


def dds_to_png(data, under=None, max_side=512, name="texture"):
    """PNG bytes of a DDS file's bytes, mixed over `under` (see `flatten`)."""
    w, h, rgba = decode(data, max_side, name)
    return png_bytes(w, h, flatten(rgba, under))
