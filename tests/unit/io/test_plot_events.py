"""The crack-event figure of `pdem plot` (`pdem.plot.results.figure_events`) names the spring events by
what they are under the run's `material.interface_law`, read from the job stored in results.h5:
failures under `brittle`, yields under `yield`."""

import os

import numpy as np
import pytest

from pdem import api, plot
from pdem.fields import EVENT_SPRING

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
# the paper's direct tension (under `yield`) on a 40-block prism, pulled to separation
TENSION = os.path.join(ROOT, "jobs", "paper-tension.toml")
SMALL = ["specimen.n_blocks=40", "specimen.width=0.04", "specimen.height=0.08"]


@pytest.mark.parametrize("law, name, other", [("yield", "spring yields", "spring failures"),
                                              ("brittle", "spring failures", "spring yields")])
def test_event_plot_names_the_spring_events_of_the_run_s_law(tmp_path, law, name, other):
    pytest.importorskip("matplotlib")
    out = str(tmp_path / law)
    api.run(api.load_job(TENSION, overrides=SMALL + [f"material.interface_law='{law}'"]), out_dir=out)
    run = plot.Run(out)
    assert plot.interface_law(run) == law
    n = int(np.count_nonzero(run.events["kind"] == EVENT_SPRING))
    assert n > 0
    labels = [t.get_text() for t in plot.figure_events(run, law).axes[0].get_legend().get_texts()]
    assert f"{name} ({n})" in labels
    assert not any(other in t for t in labels)


def test_a_job_without_the_key_is_brittle():
    class Bare:  # what `interface_law` reads of a run: its attributes
        attrs = {"config": "[material]\ntensile_strength = 1.0\n"}
    assert plot.interface_law(Bare()) == "brittle"
    Bare.attrs = {}
    assert plot.interface_law(Bare()) == "brittle"
