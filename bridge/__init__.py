"""The co-simulation and its log, in sub-packages:

- :mod:`bridge.cosim`: clock, scenario, the tick loop, sensors, one run, the live view;
- :mod:`bridge.traffic`: traffic sources (live SUMO through libsumo, a replay of a log), one
  protocol;
- :mod:`bridge.log`: the MCAP log (topics and records, writer, reader);
- :mod:`bridge.experiments`: sweeps and tuning over many runs;
- :mod:`bridge.cli`: the ``swarmcity`` command.

Only :mod:`bridge.traffic.live` imports libsumo; importing anything else here never loads SUMO.
"""
