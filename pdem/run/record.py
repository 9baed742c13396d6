"""The run's record: its history rows, the peaks, the energy reference, the frame schedule and
the crack events of this rank, with the part of them a checkpoint keeps (`scalars`).

The `Simulation` owns one `Record` and hands it each sampled row (`add`); the record decides
which rows are frames (`frame_due`). Nothing here is collective.
"""

from __future__ import annotations

from ..errors import InputError
from ..io.events import EventLog
from ..state.events import EventBuffer

FRAME_PAST_PEAK = 0.98  # a frame when the stress (or load) first falls below this share of its peak


class Record:
    """History rows, peaks and frame schedule of a run.

    history : {column: list}, the columns ``fields`` in order; last : the last row added (or
    None); peak_stress [Pa], strain_at_peak, step_at_peak : the peak of the nominal stress;
    peak_load [N], deflection_at_peak [m], step_at_peak_load : that of the load P of a
    group-loaded test (from the history, not checkpointed); e0 [J] : the energy present at
    the start (None before the first sample); next_frame_strain, framed_first_crack,
    framed_peak_step : the frame schedule (``output.frame_strain``, the first crack, the
    peak); events : this rank's crack events (`pdem.state.events.EventBuffer`); event_log :
    where they stand in checkpoint-events.bin (`pdem.io.events.EventLog`)."""

    SCALARS = ("peak_stress", "strain_at_peak", "step_at_peak", "next_frame_strain", "framed_first_crack",
               "framed_peak_step")

    def __init__(self, fields, frame_strain: float):
        self.fields = tuple(fields)
        self.history = {key: [] for key in self.fields}
        self.last = None
        self.peak_stress, self.strain_at_peak, self.step_at_peak = 0.0, 0.0, 0
        self.peak_load, self.deflection_at_peak, self.step_at_peak_load = 0.0, 0.0, 0
        self.e0 = None
        self.next_frame_strain = frame_strain
        self.framed_first_crack = False
        self.framed_peak_step = -1
        self.events = EventBuffer()
        self.event_log = EventLog()

    def add(self, s: dict):
        """Append row ``s`` and track the peaks."""
        for key in self.fields:
            self.history[key].append(s[key])
        self.last = s
        if s["stress"] > self.peak_stress:
            self.peak_stress, self.strain_at_peak, self.step_at_peak = s["stress"], s["strain"], s["step"]
        self._track_peak_load(s)

    def _track_peak_load(self, s: dict):
        """The peak of the load P of a group-loaded test so far (the first sample of the maximum)."""
        if "load" in s and s["load"] > self.peak_load:
            self.peak_load, self.deflection_at_peak, self.step_at_peak_load = s["load"], s["deflection"], s["step"]

    def frame_due(self, s: dict, out, step: int) -> bool:
        """Whether row ``s`` of step ``step`` is also a frame (``out``: the job's [output]): every
        ``frame_strain`` of strain, every ``frame_every`` steps, the first crack, and just past
        the peak."""
        due = out.frame_strain > 0 and s["strain"] >= self.next_frame_strain
        if due:
            while self.next_frame_strain <= s["strain"]:
                self.next_frame_strain += out.frame_strain
        if out.frame_every and step % out.frame_every < out.history_every:
            due = True
        if s["cracked_interfaces"] > 0 and not self.framed_first_crack:
            self.framed_first_crack = due = True
        peak, now, at = ((self.peak_load, s["load"], self.step_at_peak_load) if "load" in s else
                         (self.peak_stress, s["stress"], self.step_at_peak))
        if peak > 0 and now < FRAME_PAST_PEAK * peak and self.framed_peak_step != at:
            self.framed_peak_step = at
            due = True
        return due

    def scalars(self) -> dict:
        """The record's part of a checkpoint's scalars."""
        out = {key: getattr(self, key) for key in self.SCALARS}
        out.update({"e0": 0.0 if self.e0 is None else self.e0, "e0_set": self.e0 is not None})
        return out

    def restore(self, attrs, history: dict, events, log):
        """Take the scalars ``attrs``, the history, this rank's events and their log from a
        checkpoint (`pdem.io.restart.Restored`)."""
        self.step_at_peak, self.framed_peak_step = int(attrs["step_at_peak"]), int(attrs["framed_peak_step"])
        self.framed_first_crack = bool(attrs["framed_first_crack"])
        self.peak_stress, self.strain_at_peak = float(attrs["peak_stress"]), float(attrs["strain_at_peak"])
        self.next_frame_strain = float(attrs["next_frame_strain"])
        self.e0 = float(attrs["e0"]) if attrs["e0_set"] else None
        lost = [key for key in self.fields if key not in history]
        if lost:
            raise InputError(f"checkpoint: no history column {', '.join(lost)} (written by an earlier pdem)")
        self.history = {key: list(history[key]) for key in self.fields}
        if "load" in self.history:  # the peak load is not a checkpointed scalar: it is the history's
            for step, load, deflection in zip(*(self.history[key] for key in ("step", "load", "deflection"))):
                self._track_peak_load({"step": step, "load": load, "deflection": deflection})
        self.events = EventBuffer(events)
        self.event_log = log
