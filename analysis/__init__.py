"""Offline analysis of SwarmCity MCAP logs: metrics, maps, plots, comparisons. No SUMO here."""
