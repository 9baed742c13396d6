"""A run: the API's `launch.run` (which set-up, the output folder, the summary, the clean-up),
the time loop (`simulation.Simulation`, the order of the phases) and the driver's parts, each
the owner of what it makes and returning it.

    launch         a job run from start to finish, and `pdem validate`'s checks and figures
    simulation     the loop: one step as ordered, timed phases; sampling, control, output
    setup          the tiled set-up: each rank builds its tiles' share of the specimen
    mesh_setup     the set-up of a converted mesh, read in slabs
    validate       the model built and checked before a run (`pdem.checks.model`, the strips)
    tiled_check    the same for a tiled specimen, a batch of tiles at a time
    decomposition  strips, localisation, migration at rebuilds, re-cutting, the domain check
    detection      the candidate-pair (Verlet) list of contacts, history carried over
    loading        the platen speed: ramp and adaptive control
    sampling       history rows (exact global sums), the runaway and stop checks
    events         crack events from a step's spring failures
    gather         gathers in global-id order and the state digest
"""
