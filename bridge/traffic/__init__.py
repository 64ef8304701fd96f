"""Traffic sources behind one protocol (:mod:`.protocol`): live SUMO through libsumo (:mod:`.live`);
the replay of a recorded log is :mod:`bridge.log.replay`."""

from bridge.traffic.protocol import TrafficFrame, TrafficSource

__all__ = ["TrafficFrame", "TrafficSource"]
