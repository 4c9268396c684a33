"""taichi_cast: SPH simulation of metal casting on Taichi.

Importing the package never initialises Taichi; `Simulation(case, arch=...)` does (through
`taichi_cast.runtime`), so scripts choose the backend.
"""
from .version import __version__

from .case import Case, case_from_dict, load_case, quick_case  # noqa: E402
from .errors import CaseError, InstabilityError, ResourceError, TaichiCastError  # noqa: E402


def __getattr__(name):
    # Simulation and run_case import taichi; load them on first use only
    if name == "Simulation":
        from .simulation import Simulation
        return Simulation
    if name == "sweep":
        from .run.sweeps import sweep
        return sweep
    if name == "run_case":
        from .run.runner import run_case
        return run_case
    if name == "case_for_part":
        from .setup.part_case import case_for_part
        return case_for_part
    if name == "RunFolder":
        from .post.folder import RunFolder
        return RunFolder
    raise AttributeError(name)


__all__ = ["Case", "case_from_dict", "load_case", "quick_case", "Simulation", "run_case", "sweep",
           "case_for_part", "RunFolder",
           "TaichiCastError", "CaseError", "InstabilityError", "ResourceError", "__version__"]
