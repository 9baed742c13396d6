"""The serial writer on several ranks says so when gathering to rank 0 is not cheap."""

from pdem.io.writer_choice import SERIAL_CHEAP_BLOCKS, serial_gather_warning


def test_warned_only_past_the_cheap_size_on_several_ranks():
    big = SERIAL_CHEAP_BLOCKS + 1
    assert serial_gather_warning("serial", 4, big, "auto").startswith("this h5py is built without MPI: rank 0")
    assert "docs/install.md" in serial_gather_warning("serial", 4, big, "auto")
    assert serial_gather_warning("serial", 4, big, "serial").startswith("output.writer = 'serial'")
    assert serial_gather_warning("serial", 1, big, "auto") == ""
    assert serial_gather_warning("serial", 4, SERIAL_CHEAP_BLOCKS, "auto") == ""
    assert serial_gather_warning("mpio", 4, big, "auto") == ""
