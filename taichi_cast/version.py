"""The package's version, read from its installed metadata (pyproject.toml is the one source;
run.json and `taichi-cast --version` print it). On the ground floor: any module may import it
without reaching up into the package's __init__."""
from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("taichi_cast")
except PackageNotFoundError:    # a source tree on sys.path that pip never installed
    __version__ = "0+unknown"
