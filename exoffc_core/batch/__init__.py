"""N simulated legs as an array axis over the same law and supervisor, with compiled kernels (population studies)."""
