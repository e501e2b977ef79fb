"""The digital twin of the AGV: pure, synchronous, deterministic, seeded."""
