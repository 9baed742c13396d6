"""Result files: results.h5 (history, events, frames), summary.json, VTU export."""
