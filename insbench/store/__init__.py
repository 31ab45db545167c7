"""The results folder: its layout and result keys, the result record, atomic writes, and the
provenance recorded beside the results. Both the harness (which writes) and the outputs (which
read) use it."""
