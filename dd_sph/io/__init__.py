"""Writers of a run's files (rank 0 or all ranks together)."""
