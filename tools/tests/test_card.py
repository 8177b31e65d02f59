import os
import re

import numpy as np

from tools.train.card import DEPTH_ENCODING, encode_depth, encode_rgb, make_card

CARD_RS = os.path.join(os.path.dirname(__file__), "..", "..", "src", "embed", "card.rs")


def test_rgb_encoding_is_card_rs_formula():
    img = np.zeros((2, 3, 3), np.uint8)
    img[0, 1] = [255, 0, 51]
    x = encode_rgb(img, mean=[0.5, 0.0, 0.1], std=[0.5, 2.0, 0.2])
    assert x.shape == (3, 2, 3) and x.dtype == np.float32
    assert np.isclose(x[0, 0, 1], (1.0 - 0.5) / 0.5)
    assert np.isclose(x[1, 0, 1], 0.0)
    assert np.isclose(x[2, 0, 1], (0.2 - 0.1) / 0.2)
    assert np.isclose(x[0, 1, 2], -1.0)


def test_depth_encoding_is_card_rs_formula():
    z = np.array([[0.0, 3.0], [3.5, 2.25]], np.float32)
    x = encode_depth(z)
    o, s, b = DEPTH_ENCODING["offset"], DEPTH_ENCODING["scale"], DEPTH_ENCODING["background"]
    assert x.shape == (1, 2, 2)
    assert np.allclose(x[0], [[b, (3.0 - o) / s], [(3.5 - o) / s, (2.25 - o) / s]])
    # background lies outside the foreground range of a unit model at distance 3
    assert b < (3.0 - 0.87 - o) / s


def _struct_fields(src, name):
    body = re.search(r"pub struct " + name + r" \{(.*?)\n\}", src, re.DOTALL).group(1)
    return set(re.findall(r"pub (\w+):", body))


def test_card_has_exactly_the_fields_of_card_rs():
    with open(CARD_RS) as f:
        src = f.read()
    for kind in ("pose", "depth"):
        card = make_card(kind, 64, 128, {}, {}, {})
        assert set(card) == _struct_fields(src, "ModelCard")
        if card["depth"] is not None:
            assert set(card["depth"]) == _struct_fields(src, "DepthEncoding")
    assert make_card("pose", 64, 128, {}, {}, {})["channels"] == "rgb"
    assert make_card("depth", 64, 128, {}, {}, {})["channels"] == "depth"
