"""A city for SwarmCity: layout, network build (netconvert), rasters, bases, demand, environment.

It reads networks with sumolib and writes SUMO input files; it never steps a simulation.
"""
