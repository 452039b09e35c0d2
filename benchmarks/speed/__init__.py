"""Speed of the environments, the simulation of record and training; two revisions side by side."""
