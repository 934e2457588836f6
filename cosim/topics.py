"""The log's topic names: a contract (add topics and fields, do not rename), known to the
scenario format (``[log] topics``) and written by cosim.log.mcap."""

from __future__ import annotations

import re

__all__ = ["TOPIC_NAMES", "topic_known"]

TOPIC_NAMES = ["/armN/joints", "/armN/wrench", "/armN/tracking", "/object/pose",
               "/object/setpoint", "/object/internal_wrench", "/object/tracking",
               "/surface/contact", "/signals/NAME", "/tf", "/scene", "/events"]


def topic_known(name):
    """True for a topic of TOPIC_NAMES (armN matches /arm1, /arm2, ...; NAME a SignalSource
    instance)."""
    name = re.sub(r"^/signals/[A-Za-z_][A-Za-z0-9_]*$", "/signals/NAME", name)
    return re.sub(r"^/arm\d+/", "/armN/", name) in TOPIC_NAMES
