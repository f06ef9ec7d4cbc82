"""Default topic names of a recording (configurable per rig)."""

SCAN = "/scan"
POSE = "/pose"
TRUE_POSE = "/pose/truth"
TF_STATIC = "/tf_static"
EVENTS = "/events"
SONAR_PREFIX = "/sonar/"
GRID_PREFIX = "/grid/"


def sonar_topic(name: str) -> str:
    """``/sonar/<name>``, the channel of one sonar of the ring."""
    return f"{SONAR_PREFIX}{name}"


def grid_topic(name: str) -> str:
    """``/grid/<name>``, a rebuilt grid in a derived recording."""
    return f"{GRID_PREFIX}{name}"
