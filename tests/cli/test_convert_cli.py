"""End-to-end: ``pdem convert`` in a subprocess, and a job on the file it writes."""

import os
import subprocess
import sys

import meshio
import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def pdem(*args, cwd):
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "pdem.cli", *args], capture_output=True, text=True, timeout=300,
                          env=env, cwd=cwd)


def _grid(tmp_path, name, dart=False):
    xs, ys = np.meshgrid(np.arange(5) * 0.01, np.arange(4) * 0.01, indexing="ij")
    pts = np.column_stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)])
    quads = np.array([[i * 4 + j, (i + 1) * 4 + j, (i + 1) * 4 + j + 1, i * 4 + j + 1] for i in range(4) for j in range(3)])
    if dart:
        pts = np.vstack([pts, [[0.004, 0.004, 0.0]]])
        quads[0, 2] = len(pts) - 1
    meshio.Mesh(pts, [("quad", quads)]).write(str(tmp_path / name))


def test_convert_help_says_what_it_does(tmp_path):
    r = pdem("convert", "--help", cwd=tmp_path)
    assert r.returncode == 0
    text = " ".join(r.stdout.split())
    assert "usage: pdem convert [-h] mesh out" in text
    assert "OUT.h5.part, then renamed" in text and "exit status: 0 written, 2 bad input" in text


def test_convert_then_validate_a_job_on_the_converted_file(tmp_path):
    _grid(tmp_path, "wall.vtu")
    r = pdem("convert", "wall.vtu", "wall.h5", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "pdem: wall.h5: 12 cells, 48 vertices (from wall.vtu)"
    (tmp_path / "job.toml").write_text('[specimen]\nfile = "wall.h5"\n[loading]\ntest = "compression"\n'
                                       'platens = "fixed"\n')
    v = pdem("validate", "job.toml", cwd=tmp_path)
    assert v.returncode == 0, v.stderr
    assert "ok: 12 blocks, 25 interfaces" in v.stdout  # 17 shared edges and 2 x 4 platen bonds


def test_convert_refuses_a_bad_mesh_in_one_line_with_status_2_and_writes_nothing(tmp_path):
    _grid(tmp_path, "bad.vtu", dart=True)
    r = pdem("convert", "bad.vtu", "bad.h5", cwd=tmp_path)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pdem: error: bad.vtu: cell 0 is not convex")
    assert "Traceback" not in r.stderr
    assert sorted(os.listdir(tmp_path)) == ["bad.vtu"]
    r = pdem("convert", "missing.vtu", "x.h5", cwd=tmp_path)
    assert r.returncode == 2 and r.stderr.strip() == "pdem: error: missing.vtu: no such mesh file"
