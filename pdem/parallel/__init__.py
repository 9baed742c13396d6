"""Everything that talks to other ranks; kernels and state never see a communicator.

- `comm`: the thin layer over MPI that the rest of pdem calls (collectives that accept
  ``comm=None`` for a serial run, abort); mpi4py is imported only when several ranks run.
- `strips`: the strip decomposition: cuts balanced by weight, ownership, redistribution
  at rebuilds, the per-step ghost (halo) exchange (non-blocking, one buffer per neighbour).
- `reduce`: rank-count-independent (exact, fixed-point) sums of floats.
- `rows`: rows keyed by global id, routed to the rank that writes them (the results writer).
- `sort`: rows of every rank sorted together by key fields, each rank keeping a contiguous
  slab of the order and its offset (the crack events' canonical order).
"""
