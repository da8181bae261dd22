"""gesture-agent: technical-gesture recognition for a collaborative work cell."""

from pathlib import Path

__version__ = "0.1.0"

#: Gestures as named in the cell (index = label; 0 is "no gesture").
GESTURES = ("none", "G1", "G2", "G3", "G4", "G5")
GESTURE_NAMES = {
    1: "take from right claw",
    2: "take from left claw",
    3: "join",
    4: "screw",
    5: "put in box",
}


def models_dir() -> Path:
    """Directory of the bundled models and default cell config (``models/`` of the checkout)."""
    import os

    env = os.environ.get("GESTURE_AGENT_MODELS")
    if env:
        return Path(env)
    return Path(__file__).resolve().parent.parent / "models"


def default_config_path() -> Path:
    return models_dir() / "cell.yaml"
