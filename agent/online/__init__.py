"""The online agent (docs/online.md)."""

#: the continuous recognition methods, the agent's own first (docs/online.md compares them)
SPOTTERS = ("segmental", "network", "window")
DEFAULT_SPOTTER = SPOTTERS[0]
