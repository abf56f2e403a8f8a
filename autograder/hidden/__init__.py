"""The hidden tests: one module per assignment (its `PARTS`), and the helper modules they share."""
