"""The benchmark suite (``swarm bench``). Performance targets live here, never in tests."""
