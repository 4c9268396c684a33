"""User-facing errors.

Every problem a user can fix (bad case file, impossible value, unstable run) is raised as a
`TaichiCastError` with a message that names the problem and the fix; the CLI prints it and
exits with code 2 instead of showing a traceback.
"""


from pathlib import Path


class TaichiCastError(Exception):
    """An error the user can act on; `str(err)` is the whole explanation."""

    exit_code = 2


class CaseError(TaichiCastError):
    """The case file or case model is invalid."""


class ResourceError(TaichiCastError):
    """The case would not fit this machine (memory, grid size)."""


class InstabilityError(TaichiCastError):
    """The run went unstable; the message diagnoses why and what was kept."""


class RunInterrupted(TaichiCastError):
    """SIGINT / SIGTERM: the run stopped at a frame, checkpointed, its outputs closed; the
    message says how to resume. Exit code 128 + the signal number, as shells expect."""

    def __init__(self, message: str, signum: int):
        super().__init__(message)
        self.exit_code = 128 + signum


def require_file(path, named: str, if_folder: str, if_missing: str, error=None) -> Path:
    """`path` as a Path when it is an existing file; else `error` (CaseError by default) saying
    that `named` is a folder (with `if_folder`, the fix) or does not exist (with `if_missing`)."""
    error = error or CaseError
    p = Path(path)
    if p.is_dir():
        raise error(f"{named} is a folder, not a file: {if_folder}.")
    if not p.is_file():
        raise error(f"{named} does not exist: {if_missing}.")
    return p
