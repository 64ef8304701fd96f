"""The co-simulation and its log, in sub-packages:

- :mod:`bridge.cosim`: clock, scenario, the tick loop, sensors, one run, the live view;
- :mod:`bridge.traffic`: the traffic-source protocol and live SUMO through libsumo (the replay of a
  log is :mod:`bridge.log.replay`);
- :mod:`bridge.log`: the MCAP log (topics and records, writer, reader, replay of its traffic);
- :mod:`bridge.experiments`: sweeps and tuning over many runs;
- :mod:`bridge.cli`: the ``swarmcity`` command.

Only :mod:`bridge.traffic.live` imports libsumo; importing anything else here never loads SUMO.

Layers (no import cycles between them): city -> swarmcity; bridge.traffic, bridge.log -> city,
swarmcity; analysis -> bridge.log, swarmcity; bridge.cosim -> the above; bridge.experiments and
bridge.cli (the composition root: they run and analyse) -> everything.
"""
