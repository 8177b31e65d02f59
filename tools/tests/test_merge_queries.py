import json
import os
import pytest

from tools import merge_queries


def _folder(path, models):
    os.makedirs(path)
    with open(os.path.join(path, "annotations.jsonl"), "w") as f:
        for i, m in enumerate(models):
            f.write(json.dumps({"image": f"images/{i:06d}.png", "model_id": m, "i": i}) + "\n")


def _read(out):
    return [json.loads(l) for l in open(os.path.join(out, "annotations.jsonl"))]


def test_plain_merge_makes_paths_absolute(tmp_path):
    _folder(tmp_path / "a", ["x", "y"])
    _folder(tmp_path / "b", ["z"])
    merge_queries.main([str(tmp_path / "o"), str(tmp_path / "a"), str(tmp_path / "b")])
    rows = _read(tmp_path / "o")
    assert [r["model_id"] for r in rows] == ["x", "y", "z"]
    assert rows[2]["image"] == os.path.join(str(tmp_path / "b"), "images/000000.png")


def test_take_slices_and_caps_per_model(tmp_path):
    _folder(tmp_path / "a", ["x", "x", "x", "y", "x", "y", "z", "y"])
    merge_queries.main(["--take", str(tmp_path / "o"), f"{tmp_path / 'a'}:1:4:2"])
    # from line 2 on: x x (cap reached, skip x at 3 and 5), y, y -> 4 records
    assert [r["i"] for r in _read(tmp_path / "o")] == [1, 2, 3, 5]


def test_take_refuses_short_sources_and_bad_specs(tmp_path):
    _folder(tmp_path / "a", ["x", "x", "y"])
    for spec in [f"{tmp_path / 'a'}:0:3:1", f"{tmp_path / 'a'}:0:x", f"{tmp_path / 'a'}:-1:2"]:
        with pytest.raises(SystemExit) as e:
            merge_queries.main(["--take", str(tmp_path / "o"), spec])
        assert str(e.value)  # a message, not a bare exit code
    assert not os.path.exists(tmp_path / "o" / "annotations.jsonl")
    assert not os.path.exists(tmp_path / "o" / "annotations.jsonl.tmp")
    with pytest.raises(SystemExit):  # a missing source: no temporary file left either
        merge_queries.main(["--take", str(tmp_path / "o"), f"{tmp_path / 'nowhere'}:0:1"])
    assert not os.path.exists(tmp_path / "o" / "annotations.jsonl.tmp")


def test_take_counts_records_not_lines_and_reads_colons_in_folder_names(tmp_path):
    d = tmp_path / "run:7"
    _folder(d, ["x", "y", "z"])
    with open(d / "annotations.jsonl") as f:
        text = f.read()
    with open(d / "annotations.jsonl", "w") as f:
        f.write("\n" + text.replace("\n", "\n\n", 1))  # blank lines before and between records
    # "run:7" + START 1, COUNT 2 also reads as folder "run" + START 7, COUNT 1, CAP 2: the
    # reading that names an existing folder wins
    merge_queries.main(["--take", str(tmp_path / "o"), f"{d}:1:2"])
    assert [r["i"] for r in _read(tmp_path / "o")] == [1, 2]


def test_split_relabels_every_record(tmp_path):
    _folder(tmp_path / "a", ["x", "y"])
    merge_queries.main(["--split", "train", "--take", str(tmp_path / "o"), f"{tmp_path / 'a'}:0:2"])
    assert [r["split"] for r in _read(tmp_path / "o")] == ["train", "train"]


def test_training_names_records_it_leaves_out(tmp_path, capsys):
    import types

    from tools.train import train

    _folder(tmp_path / "a", ["x"])
    merge_queries.main(["--split", "val", str(tmp_path / "o"), str(tmp_path / "a")])
    train._warn_unused_splits(types.SimpleNamespace(val="elsewhere", data=str(tmp_path / "o")))
    assert "1 of split 'val' not trained on" in capsys.readouterr().out
    # without --val the data's own val split is the validation set: nothing to say
    train._warn_unused_splits(types.SimpleNamespace(val=None, data=str(tmp_path / "o")))
    assert capsys.readouterr().out == ""
    # records without a split are trained on (load_samples keeps them): nothing to say
    train._warn_unused_splits(types.SimpleNamespace(val="elsewhere", data=str(tmp_path / "a")))
    assert capsys.readouterr().out == ""
