"""What a simulation's fields take in device memory, known before any is allocated: the set-up
checks a case against the machine with it (setup/resolve.py), and the neighbour grid allocates
exactly its share (solver/neighbours.py). On the ground floor, so that the set-up need not import
the solver."""

# per particle in 3D: props 20 + state 92 (x in f64, strain) + record 20 (each twice, for
# sorting) + work 100 + grid 8
BYTES_PER_PARTICLE = 374


def neighbour_grid_bytes(num_cells: int, capacity: int, dim: int = 3) -> int:
    """The dense neighbour grid's fields (solver/neighbours.py): 8 four-byte words per cell,
    3 + dim per particle."""
    return 4 * (8 * num_cells + (3 + dim) * capacity)
