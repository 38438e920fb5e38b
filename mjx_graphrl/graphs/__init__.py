"""Graphs: swarm communication topologies (`topologies`) and connectivity helpers."""
