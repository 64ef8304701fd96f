"""The co-simulation: clock, traffic sources, sensors, the tick loop, the MCAP log and the CLI.

Only :mod:`bridge.traffic.live` imports libsumo; importing anything else here never loads SUMO.
"""
