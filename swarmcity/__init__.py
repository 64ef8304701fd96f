"""SwarmCity's swarm intelligence: BB-SvA, pheromone layers, vehicle models, radio, batteries.

This package never imports SUMO, ``city`` or ``bridge``. Its inputs are arrays with their grid
geometry and plain records; its outputs are drone states, decisions, messages and maps.
"""

__version__ = "0.1.0"
