"""Ghost buffers: the per-step state of the blocks a neighbour needs, packed into one buffer.

A ghost record is 9 float64: x, y, angle, cos, sin, vx, vy, angular_velocity, moved (the
`pdem.parallel.strips` protocol, GHOST_WIDTH). The loops replace numpy's fancy indexing,
which made six temporaries per side and step.
"""

from .jit import kernel


@kernel
def pack_ghosts(buf, idx, position, angle, rot, velocity, angular_velocity, moved):
    """buf[j] = the record of block idx[j]."""
    for j in range(idx.shape[0]):
        i = idx[j]
        buf[j, 0] = position[i, 0]
        buf[j, 1] = position[i, 1]
        buf[j, 2] = angle[i]
        buf[j, 3] = rot[i, 0]
        buf[j, 4] = rot[i, 1]
        buf[j, 5] = velocity[i, 0]
        buf[j, 6] = velocity[i, 1]
        buf[j, 7] = angular_velocity[i]
        buf[j, 8] = moved[i]


@kernel
def unpack_ghosts(buf, idx, position, angle, rot, velocity, angular_velocity, moved):
    """Write record j of buf into the ghost slot idx[j]."""
    for j in range(idx.shape[0]):
        i = idx[j]
        position[i, 0] = buf[j, 0]
        position[i, 1] = buf[j, 1]
        angle[i] = buf[j, 2]
        rot[i, 0] = buf[j, 3]
        rot[i, 1] = buf[j, 4]
        velocity[i, 0] = buf[j, 5]
        velocity[i, 1] = buf[j, 6]
        angular_velocity[i] = buf[j, 7]
        moved[i] = buf[j, 8]
