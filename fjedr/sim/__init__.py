"""Closed-loop simulation in process: :mod:`.loop` (the per-sample oracle, results, CSV) and :mod:`.batch` (many runs at once)."""
