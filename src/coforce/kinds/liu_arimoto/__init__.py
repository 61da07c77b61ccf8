"""The single-arm kind (SPEC Part A): one arm on a moving surface, Liu–Arimoto force laws."""
