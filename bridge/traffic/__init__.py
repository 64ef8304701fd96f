"""Traffic sources: live SUMO (libsumo) and a replay of a recorded log, behind one protocol."""

from bridge.traffic.protocol import TrafficFrame, TrafficSource

__all__ = ["TrafficFrame", "TrafficSource"]
