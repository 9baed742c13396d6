"""Result files: results.h5 (history, events, frames), summary.json, checkpoint.h5, VTU export."""
