"""PDEM_AUDIT=1 (pdem/parallel/audit.py, docs/parallel.md "Auditing O(N/P)"): a tiled run on
4 ranks, with frames, checkpoints and a restart on 4 ranks, holds and sends O(N/P) per rank.

Against the same job on one rank (which holds the whole specimen): no rank holds an array
of half the rows of the one-rank run's array (the same array, or the largest of its phase)
or more, and no call sends or receives more than `C` x N/P block rows on one rank."""

import json
import os
import subprocess
import sys

import pytest

from pdem.parallel.audit import findings
from test_cli import ROOT, _mpirun

N = 20000
C = 2.0  # the largest call is a column of rows (a rank's N/P blocks and their ghosts) routed in one Alltoallv
# the state digest (pdem/run/gather.py) hashes whole runs of 65,536 block ids on one rank;
# a frame's XDMF lines are made a piece of at most rows.PIECE_ROWS interfaces at a time, which
# cuts the one-rank run's (60,000 interfaces) as well: a constant bound, not N
ALLOWANCE = {"pdem/run/gather.py:state_sha256": 1.0, "pdem/io/xdmf.py:topology_slabs": 1.0}
JOB = f"""\
[specimen]
generator = "tiled"
width = 0.848
height = 1.696
n_blocks = {N}

[loading]
test = "compression"
platens = "fixed"

[material]
strength_spread = 0.2

[solver]
max_steps = 20

[output]
history_every = 10
frame_every = 10
checkpoint_every = 10

[parallel]
rebalance_threshold = 0
"""


def audited(ranks: int, *args) -> dict:
    env = dict(os.environ, PDEM_AUDIT="1", PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    launch = (_mpirun(ranks) + ["-x", "PDEM_AUDIT", "-x", "PYTHONPATH"]) if ranks > 1 else []
    r = subprocess.run(launch + [sys.executable, "-m", "pdem.cli", *args, "--quiet"], capture_output=True,
                       text=True, timeout=900, env=env, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    out = args[args.index("--out") + 1] if "--out" in args else args[1]
    with open(os.path.join(out, "summary.json")) as fh:
        return json.load(fh)["audit"]


@pytest.fixture(scope="module")
def reports(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("audit")
    job = tmp / "job.toml"
    job.write_text(JOB)
    one = audited(1, "run", str(job), "--out", str(tmp / "one"))
    four = audited(4, "run", str(job), "--out", str(tmp / "four"))
    again = audited(4, "resume", str(tmp / "four"), "--set", "solver.max_steps=30")
    return one, four, again


def test_every_phase_is_booked(reports):
    one, four, again = reports
    assert four["n_ranks"] == again["n_ranks"] == 4 and four["n_blocks"] == N
    for rank in four["per_rank"]:
        assert {"setup", "run", "frame", "checkpoint"} <= set(rank["arrays"])
        assert rank["messages"]["run"]["Isend"]["calls"] >= 20  # a ghost update per step and neighbour
        assert rank["messages"]["setup"]["Alltoallv"]["calls"] > 0 and rank["arrays"]["setup"]
    assert all("restart" in rank["arrays"] for rank in again["per_rank"])
    assert 200 < four["block_row_bytes"] < 400


@pytest.mark.parametrize("which", ["run", "restart"])
def test_no_rank_holds_or_sends_order_n(reports, which):
    one, four, again = reports
    found = findings(four if which == "run" else again, one, C, ALLOWANCE)
    assert not found, "\n".join(found)
