"""Reading a case: TOML files, --set overrides, readable validation errors, the --quick case."""
from __future__ import annotations

import difflib
import sys
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ValidationError

from ..errors import CaseError, require_file
from .models import Case

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def _format_loc(loc) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def _model_at(loc) -> type[BaseModel] | None:
    """The model class that owns the key at `loc` (for 'did you mean'); the names of a table of
    named entries ([materials.NAME]) are stepped over."""
    model: Any = Case
    parts = [p for p in loc[:-1] if not isinstance(p, int)]
    i = 0
    while i < len(parts):
        part = parts[i]
        fld = model.model_fields.get(part) or next(
            (f for f in model.model_fields.values() if f.alias == part), None)
        if fld is None:
            return None
        ann = fld.annotation
        args = getattr(ann, "__args__", ()) or ()
        candidates = [ann, *args]
        for cand in list(candidates):
            candidates.extend(getattr(cand, "__args__", ()) or ())
        nxt = next((c for c in candidates if isinstance(c, type) and issubclass(c, BaseModel)), None)
        if nxt is None:
            return None
        if any(getattr(c, "__origin__", None) is dict for c in [ann, *args]):
            i += 1                                 # the entry's own name
        model = nxt
        i += 1
    return model


def _field_at(loc):
    """The model field at `loc`, or None."""
    model = _model_at(loc) if loc else None
    if model is None or isinstance(loc[-1], int):
        return None
    return model.model_fields.get(loc[-1]) or next(
        (f for f in model.model_fields.values() if f.alias == loc[-1]), None)


def _valid_keys(model: type[BaseModel]) -> list[str]:
    return [f.alias or n for n, f in model.model_fields.items()]


def format_validation_error(err: ValidationError, source: str) -> str:
    lines = [f"{source}: the case is invalid:"]
    for e in err.errors():
        loc = tuple(e["loc"])
        path = _format_loc(loc) or "(top level)"
        if e["type"] == "extra_forbidden":
            model = _model_at(loc)
            valid = _valid_keys(model) if model else []
            near = difflib.get_close_matches(str(loc[-1]), valid, n=1, cutoff=0.5)
            hint = f" Did you mean '{near[0]}'?" if near else ""
            lines.append(f"  - unknown key '{path}'.{hint} Valid keys here: {', '.join(valid)}.")
        elif e["type"] == "missing":
            lines.append(f"  - missing key '{path}': add it to the case.")
        else:
            msg = e["msg"]
            if msg.startswith("Value error, "):
                msg = msg[len("Value error, "):]
            where = f"key '{path}'" if loc else "case"
            val = e.get("input")
            shown = "" if isinstance(val, dict) else f" (got {val!r})"
            fix = ""
            fld = _field_at(loc)
            if fld is not None and not isinstance(val, dict):
                # what the key means, and where to change it
                what = f" ({fld.description})" if fld.description else ""
                fix = (f". Change '{path}'{what} in the case file, or with --set {path}=VALUE; "
                       f"every key: docs/case-reference.md")
            lines.append(f"  - {where}{shown}: {msg}{fix}")
    return "\n".join(lines)


def parse_override(item: str) -> tuple[list[str], Any]:
    """'sph.spacing=0.02' -> (['sph','spacing'], 0.02); values are read as TOML, else as strings."""
    if "=" not in item:
        raise CaseError(f"--set '{item}' is not KEY=VALUE (for example --set sph.spacing=0.02)")
    key, raw = item.split("=", 1)
    key = key.strip()
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return key.split("."), value


def set_key(data: dict, path: list[str], value: Any) -> dict:
    """Set a dotted case key (['inlet', 'temperature'] or ['fluid[0]', 'temperature']) in the raw
    case data, creating tables on the way."""
    node = data
    for part in path[:-1]:
        if "[" in part and part.endswith("]"):
            name, idx = part[:-1].split("[")
            items = node.setdefault(name, [])
            try:
                node = items[int(idx)]
            except (IndexError, ValueError):
                raise CaseError(f"key '{'.'.join(path)}': '{name}' has {len(items)} entries, so "
                                f"[{idx}] does not exist (counting starts at 0)") from None
        else:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise CaseError(f"key '{'.'.join(path)}': '{part}' is a value, not a table")
    node[path[-1]] = value
    return data


def apply_overrides(data: dict, overrides: list[str]) -> dict:
    for item in overrides:
        set_key(data, *parse_override(item))
    return data


def case_from_dict(data: dict, source: str = "case") -> Case:
    try:
        return Case.model_validate(data)
    except ValidationError as err:
        raise CaseError(format_validation_error(err, source)) from None


def read_case_data(path: str | Path) -> dict:
    """The raw (unvalidated) data of a TOML case file, with clear errors for a missing file or
    bad syntax."""
    p = require_file(path, f"case file '{path}'",
                     "give the path of a .toml case file (for a run folder's case, its "
                     "case.resolved.toml)",
                     "give the path of a .toml case (bundled ones are in moulds/)")
    try:
        return tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as err:
        raise CaseError(f"{p}: TOML syntax error: {err}. Fix the file at that line and column.") from None
    except UnicodeDecodeError:
        raise CaseError(f"{p}: not a UTF-8 text file; a case is a TOML text file.") from None


def case_from_file_data(data: dict, path: str | Path) -> Case:
    """Validate the raw data of the case file at `path` (STL paths are relative to it)."""
    p = Path(path)
    case = case_from_dict(data, str(p))
    if case.mould is not None and case.mould.stl is not None and \
            not Path(case.mould.stl).is_absolute():
        # STL paths are relative to the case file; stored absolute so the resolved case works
        # from any folder
        case.mould.stl = str((p.parent / case.mould.stl).resolve())
    return case


def load_case(path: str | Path, overrides: list[str] | None = None) -> Case:
    """Read and validate a TOML case file; `overrides` are 'key.path=value' strings."""
    data = read_case_data(path)
    apply_overrides(data, overrides or [])
    return case_from_file_data(data, path)


def dump_case(case: Case) -> str:
    import tomli_w
    return tomli_w.dumps(case.to_dict())


QUICK_SPACING_FACTOR = 2.0
QUICK_FLOW_TIME = 0.05      # s
QUICK_HEAT_TIME = 2.0       # s, for cases that start in the heat-only stage


def quick_case(case: Case) -> Case:
    """The case as a smoke check (`--quick`): twice the spacing (1/4 or 1/8 of the particles, and
    steps twice as long) and a short end time, with at least three frames; everything is still
    written. Meant for tests and for trying a case out, not for results."""
    from_start = case.thermal.enabled and case.thermal.heat_only == "from_start"
    end = min(case.end_time, QUICK_HEAT_TIME if from_start else QUICK_FLOW_TIME)
    sph = case.sph.model_copy(update={"spacing": case.sph.spacing * QUICK_SPACING_FACTOR})
    output = case.output.model_copy(update={
        "fps": max(case.output.fps, 3.0 / end), "min_frames": 3,
        "heat_frame_interval": min(case.output.heat_frame_interval, end / 3.0)})
    return case.model_copy(update={"sph": sph, "end_time": end, "output": output,
                                   "name": case.name})
