"""Hypothesis profiles: how many examples a whole-graph property test draws.

Each example of a whole-graph property test is a whole graph run (tens of seconds), so the
default profile draws few of them; ``soak`` draws more. Pick one with Hypothesis's own
``--hypothesis-profile soak`` or with ``HYPOTHESIS_PROFILE=soak`` (the option wins). A
unit property test keeps its own ``@settings(max_examples=...)``: a profile changes only
the whole-graph tests' count, which they take from ``graph_examples()``. The soak tests
that repeat a whole graph in a loop (``test_teardown.py``, ``test_swap.py``) take their
rounds from ``rounds()`` under the same profile.
"""

from __future__ import annotations

import os

from hypothesis import settings

# drawn examples per whole-graph property test, by profile; any other profile (Hypothesis's
# own "ci", say) draws the default's
GRAPH_EXAMPLES = {"default": 3, "soak": 20}


def register() -> None:
    """Register the profiles (tests/conftest.py, before pytest reads --hypothesis-profile)
    and load ``HYPOTHESIS_PROFILE``'s, if set."""
    settings.register_profile("soak")
    if "HYPOTHESIS_PROFILE" in os.environ:
        settings.load_profile(os.environ["HYPOTHESIS_PROFILE"])


def graph_examples() -> int:
    """The active profile's number of drawn examples for a whole-graph property test."""
    return GRAPH_EXAMPLES.get(settings.get_current_profile_name(), GRAPH_EXAMPLES["default"])


def rounds(default: int, soak: int) -> int:
    """How many rounds a soak test repeats its graph: ``soak`` under the soak profile, else
    ``default`` (few, so that ``make test`` stays short; the soak profile is the search)."""
    return soak if settings.get_current_profile_name() == "soak" else default
