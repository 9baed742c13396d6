"""The state digest (pdem/run/gather.py, `state_sha256`): the SHA-256 of the blocks' rows in
global-id order up to one chunk of blocks, a digest of the chunks' digests above; any order of
the local blocks gives the same value."""

import hashlib
from types import SimpleNamespace

import numpy as np

from pdem.run.gather import DIGEST_CHUNK, state_sha256


def blocks(n, seed=0):
    rng = np.random.default_rng(seed)
    perm = rng.permutation(n)  # local order is not global-id order
    return SimpleNamespace(n_owned=n, block_id=perm.astype(np.int64), position=rng.random((n, 2)),
                           angle=rng.random(n), velocity=rng.random((n, 2)), angular_velocity=rng.random(n))


def rows_in_id_order(b):
    o = np.argsort(b.block_id)
    return np.column_stack([b.position[o, 0], b.position[o, 1], b.angle[o], b.velocity[o, 0], b.velocity[o, 1],
                            b.angular_velocity[o]]).astype("<f8")


def test_up_to_one_chunk_the_digest_is_that_of_the_rows():
    b = blocks(1000)
    assert state_sha256(None, b) == hashlib.sha256(rows_in_id_order(b).tobytes()).hexdigest()


def test_above_one_chunk_the_digest_is_that_of_the_chunk_digests():
    n = 2 * DIGEST_CHUNK + 123
    b = blocks(n, seed=1)
    rows = rows_in_id_order(b)
    chunks = b"".join(hashlib.sha256(rows[k:k + DIGEST_CHUNK].tobytes()).digest()
                      for k in range(0, n, DIGEST_CHUNK))
    assert state_sha256(None, b) == hashlib.sha256(chunks).hexdigest()
    b.position[int(np.nonzero(b.block_id == n - 1)[0][0]), 1] += 1e-16  # the last block of the last chunk
    assert state_sha256(None, b) != hashlib.sha256(chunks).hexdigest()
