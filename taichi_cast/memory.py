"""What a simulation's fields take in device memory, known before any is allocated: the set-up
checks a case against the machine with it (setup/resolve.py), and the neighbour grid allocates
exactly its share (solver/neighbours.py). On the ground floor, so that the set-up need not import
the solver."""

# per particle in 3D: props 20 + state 92 (x in f64, strain) + record 20 (each twice, for
# sorting) + work 100 + grid 8
BYTES_PER_PARTICLE = 374
# with sph.surface_tension: the unit normal and curvature in the state (twice) and the work
# struct (solver/fields.py), 16 bytes each in 3D
SURFACE_TENSION_BYTES = 48


def bytes_per_particle(surface_tension: bool = False) -> int:
    """Device memory a particle's fields take, with the surface tension's members or without."""
    return BYTES_PER_PARTICLE + (SURFACE_TENSION_BYTES if surface_tension else 0)


def neighbour_grid_bytes(num_cells: int, capacity: int, dim: int = 3) -> int:
    """The dense neighbour grid's fields (solver/neighbours.py): 8 four-byte words per cell,
    3 + dim per particle."""
    return 4 * (8 * num_cells + (3 + dim) * capacity)
