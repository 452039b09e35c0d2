"""The contact backends and the geometry pipeline scored against the simulation of record."""
