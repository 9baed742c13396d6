"""The output folder (pdem/io/outdir.py): one list of half-written files, atomic writes, preparing."""

import json
import os

import pytest

from pdem.errors import InputError
from pdem.io import outdir


def test_every_file_has_one_part_name():
    assert outdir.PARTS == tuple(f + ".part" for f in outdir.FILES)
    assert "checkpoint-error.h5.part" in outdir.PARTS and "summary.json.part" in outdir.PARTS


def test_write_atomically_leaves_the_whole_file_and_no_part(tmp_path):
    path = str(tmp_path / "summary.json")
    outdir.write_summary(str(tmp_path), {"a": 1})
    assert json.load(open(path)) == {"a": 1} and os.listdir(tmp_path) == ["summary.json"]
    calls = []
    outdir.write_atomically(path, b"new", before_rename=lambda: calls.append(os.path.exists(path + ".part")))
    assert calls == [True] and open(path, "rb").read() == b"new" and os.listdir(tmp_path) == ["summary.json"]


def test_a_stop_before_the_rename_keeps_the_part_and_a_failed_write_names_it(tmp_path):
    path = str(tmp_path / "x.h5")

    def boom():
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        outdir.write_atomically(path, b"data", before_rename=boom)
    assert os.listdir(tmp_path) == ["x.h5.part"]  # complete, not renamed (what a kill there leaves)
    outdir.discard_half_written(str(tmp_path))  # not one of an output folder's files: left alone
    assert os.listdir(tmp_path) == ["x.h5.part"]
    with pytest.raises(OSError) as err:
        outdir.write_atomically(str(tmp_path / "no" / "x.h5"), b"data")
    assert err.value.filename == str(tmp_path / "no" / "x.h5.part")


def test_discard_and_prepare_remove_every_part(tmp_path):
    d = str(tmp_path)
    for name in outdir.PARTS + (outdir.CHECKPOINT,):
        open(os.path.join(d, name), "w").write("x")
    outdir.prepare_output(d, overwrite=False)
    assert os.listdir(d) == [outdir.CHECKPOINT]
    for name in outdir.PARTS:
        open(os.path.join(d, name), "w").write("x")
    outdir.discard_half_written(d)
    assert os.listdir(d) == [outdir.CHECKPOINT]
    open(os.path.join(d, outdir.RESULTS), "w").write("x")
    with pytest.raises(InputError, match="already holds results.h5 \\(use --overwrite to replace\\)"):
        outdir.prepare_output(d, overwrite=False)
    assert outdir.present(d, outdir.RESULTS) == "results.h5" and outdir.present(d, outdir.SUMMARY) is None
