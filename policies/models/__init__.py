"""Car-following models: pure functions of an ``Observation`` and their parameters."""
