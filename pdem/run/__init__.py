"""The driver layer beside the time loop (`pdem.run.simulation.Simulation`): what a run does
besides stepping, one concern per module.

    decomposition  strips, localisation, migration at rebuilds, re-cutting, the domain check
    detection      the candidate-pair (Verlet) list of contacts, history carried over
    loading        the platen speed: ramp and adaptive control
    sampling       history rows (exact global sums), the runaway and stop checks
    events         crack events from a step's spring failures
    gather         gathers in global-id order and the state digest
"""
