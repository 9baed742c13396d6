"""Figures of runs and sweeps (``pdem plot``): `data` (what the figures draw, plain functions of
arrays), `style` (the figures' frame), `results` (the figures of runs), `sweep` (those of a
sweep folder) and `command` (the subcommand). Matplotlib is imported only when drawing.
"""

from .command import FIGURES, FORMATS, add_parser, main
from .data import (Run, block_polygons, event_strains, frame_after_peak, interface_law, interface_segments,
                   parse_list, peak_index, post_peak, select_frames, unique_labels)
from .results import (figure_cracks, figure_displacement, figure_events, figure_load_cmod, figure_load_deflection,
                      figure_post_peak, figure_stress_strain)

__all__ = ["FIGURES", "FORMATS", "add_parser", "main", "Run", "block_polygons", "event_strains", "frame_after_peak",
           "interface_law", "interface_segments", "parse_list", "peak_index", "post_peak", "select_frames",
           "unique_labels", "figure_cracks", "figure_displacement", "figure_events", "figure_load_cmod", "figure_load_deflection",
           "figure_post_peak",
           "figure_stress_strain"]
