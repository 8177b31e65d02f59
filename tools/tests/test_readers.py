import numpy as np
import pytest

from tools.train.pascal3d import PascalError, read_off
from tools.train.shapenet import list_models


def test_read_off_header_variants(tmp_path):
    a = tmp_path / "a.off"
    a.write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n0 2 0\n3 0 1 2\n")
    b = tmp_path / "b.off"
    b.write_text("OFF3 1 0\n0 0 0\n1 0 0\n0 2 0\n3 0 1 2\n")
    for p in (a, b):
        v = read_off(str(p))
        assert v.shape == (3, 3) and np.allclose(v[2], [0, 2, 0])
    bad = tmp_path / "bad.off"
    bad.write_text("PLY\n")
    with pytest.raises(PascalError, match="bad.off"):
        read_off(str(bad))
    with pytest.raises(PascalError, match="missing.off"):
        read_off(str(tmp_path / "missing.off"))


def test_shapenet_v1_and_v2_layouts(tmp_path):
    (tmp_path / "03001627" / "m1" / "models").mkdir(parents=True)
    (tmp_path / "03001627" / "m1" / "models" / "model_normalized.obj").write_text("v 0 0 0\n")
    (tmp_path / "03001627" / "m2").mkdir()
    (tmp_path / "03001627" / "m2" / "model.obj").write_text("v 0 0 0\n")
    (tmp_path / "03001627" / "m3").mkdir()  # no mesh: not listed
    (tmp_path / "04530566" / "w1").mkdir(parents=True)
    (tmp_path / "04530566" / "w1" / "model.obj").write_text("v 0 0 0\n")
    got = {(m["category"], m["model_id"], m["layout"]) for m in list_models(str(tmp_path))}
    assert got == {("chair", "m1", "v2"), ("chair", "m2", "v1"), ("boat", "w1", "v1")}
    assert [m["model_id"] for m in list_models(str(tmp_path), "chair")] == ["m1", "m2"]
